//! The server under slow, idle, oversized and malformed clients: each case of the probe pass
//! that found it (issue "A server that cannot be starved"), against a tiny real run.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use common::{clip_audio, enc, fixture, http, start};
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

mod common;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn ws(addr: SocketAddr) -> Ws {
    let url = format!("ws://{addr}/v1/stream");
    tokio_tungstenite::connect_async(url).await.unwrap().0
}

/// The JSON error and the close code a stream ends with (within `within`).
async fn ending(ws: &mut Ws, within: Duration) -> (String, Option<u16>) {
    let mut error = String::new();
    let r = tokio::time::timeout(within, async {
        while let Some(m) = ws.next().await {
            match m {
                Ok(Message::Text(t)) => {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if let Some(e) = v["error"].as_str() {
                        error = e.to_string();
                    }
                }
                Ok(Message::Close(c)) => return c.map(|c| u16::from(c.code)),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        None
    })
    .await;
    (error, r.expect("the stream did not end in time"))
}

fn quick_limits() -> server::Config {
    let mut c = server::Config::for_run(fixture().run.clone());
    c.idle_timeout_s = 1.0;
    c.body_timeout_s = 1.0;
    c
}

/// Nine streams that send only their start message held every slot (POSTs got 503 for
/// over a minute, new streams closed with 1005 and no reason): streams now have slots of
/// their own, an idle stream is closed after --idle-timeout-s with a reason, and a stream
/// beyond --max-streams is closed with 1013 and a JSON error.
#[test]
fn idle_streams_neither_starve_requests_nor_stay_open() {
    let mut c = quick_limits();
    c.max_streams = 9;
    let addr = start(c);
    let audio = std::fs::read(clip_audio()).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let start = r#"{"text":"calm","sample_rate":16000}"#;
        let mut idle = Vec::new();
        for _ in 0..9 {
            let mut w = ws(addr).await;
            w.send(Message::Text(start.into())).await.unwrap();
            idle.push(w);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let q = format!("/v1/generate?text={}", enc("A man feels calm."));
        let r = tokio::task::spawn_blocking(move || http(addr, "POST", &q, &audio))
            .await
            .unwrap();
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        let mut tenth = ws(addr).await;
        let (e, code) = ending(&mut tenth, Duration::from_secs(5)).await;
        assert!(e.contains("--max-streams"), "{e}");
        assert_eq!(code, Some(1013));
        let t0 = Instant::now();
        for w in &mut idle {
            let (e, code) = ending(w, Duration::from_secs(5)).await;
            assert!(e.contains("--idle-timeout-s"), "{e}");
            assert_eq!(code, Some(1008));
        }
        assert!(t0.elapsed() < Duration::from_secs(3), "{:?}", t0.elapsed());
        // A stream that sends nothing at all is closed alike (once the closed ones' slots
        // are free: the server waits up to 1 s for each client's close reply).
        drop(idle);
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let mut silent = ws(addr).await;
        let (e, _) = ending(&mut silent, Duration::from_secs(5)).await;
        assert!(e.contains("--idle-timeout-s"), "{e}");
    });
}

/// Connections that send a part of their request and stop (slowloris) held every slot for
/// over a minute: a body that does not arrive within --body-timeout-s is answered 408, and
/// headers that do not are cut off; neither holds the model's slots meanwhile.
#[test]
fn slow_clients_are_cut_off_and_do_not_hold_the_model() {
    let mut c = quick_limits();
    c.queue = 1;
    c.workers = 1;
    let addr = start(c);
    let q = format!("/v1/generate?text={}", enc("A man feels calm."));
    let mut slow = Vec::new();
    for _ in 0..9 {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(
            s,
            "POST {q} HTTP/1.1\r\nHost: x\r\nContent-Length: 100000\r\n\r\n"
        )
        .unwrap();
        s.write_all(&[0u8; 1000]).unwrap();
        slow.push(s);
    }
    let mut trickle = TcpStream::connect(addr).unwrap();
    trickle.write_all(b"POST /v1/gen").unwrap();
    std::thread::sleep(Duration::from_millis(200));
    // The model's two slots are free: a real request is served at once.
    let audio = std::fs::read(clip_audio()).unwrap();
    assert_eq!(http(addr, "POST", &q, &audio).status, 200);
    for mut s in slow {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut raw = Vec::new();
        let _ = s.read_to_end(&mut raw);
        let text = String::from_utf8_lossy(&raw);
        assert!(text.starts_with("HTTP/1.1 408"), "{text}");
        assert!(text.contains("--body-timeout-s"), "{text}");
    }
    trickle
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let t0 = Instant::now();
    let mut buf = [0u8; 64];
    let n = trickle.read(&mut buf).unwrap_or(0);
    assert!(n == 0 || buf.starts_with(b"HTTP/1.1 408"), "{n}");
    assert!(
        t0.elapsed() < Duration::from_secs(4),
        "headers held for {:?}",
        t0.elapsed()
    );
}

/// Refused requests whose bodies are still arriving read the answer, not a broken pipe
/// (20 concurrent 1.9 MB bodies: two saw a reset).
#[test]
fn concurrent_large_bodies_all_get_an_answer() {
    let mut c = quick_limits();
    c.queue = 1;
    c.workers = 1;
    c.max_uploads = 3;
    let addr = start(c);
    let mut body = b"RIFF".to_vec();
    body.resize(1_900_000, 7);
    let q = format!("/v1/generate?text={}", enc("A man."));
    let statuses: Vec<u16> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..20)
            .map(|_| s.spawn(|| http(addr, "POST", &q, &body)))
            .collect();
        hs.into_iter()
            .map(|h| {
                let r = h.join().expect("a client saw a broken connection");
                assert!(r.json()["error"].is_string());
                r.status
            })
            .collect()
    });
    assert!(
        statuses.iter().all(|s| [400, 503].contains(s)),
        "{statuses:?}"
    );
    assert!(statuses.contains(&503), "{statuses:?}");
}

/// A message over --max-body dropped the connection without a close frame: now a JSON error
/// and close code 1009. Keys after the audio's end are refused in a stream as over HTTP.
#[test]
fn oversized_messages_and_late_keys_end_a_stream_with_a_reason() {
    let mut c = quick_limits();
    c.max_body = 1 << 20;
    let addr = start(c);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut w = ws(addr).await;
        let big = "x".repeat(3 << 20);
        let (mut tx, mut rx) = w.split();
        let sender = tokio::spawn(async move {
            let _ = tx.send(Message::Text(big.into())).await;
            tx
        });
        let mut error = String::new();
        let mut code = None;
        while let Ok(Some(m)) = tokio::time::timeout(Duration::from_secs(5), rx.next()).await {
            match m {
                Ok(Message::Text(t)) => {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    error = v["error"].as_str().unwrap_or_default().to_string();
                }
                Ok(Message::Close(c)) => {
                    code = c.map(|c| c.code);
                    break;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        sender.abort();
        assert!(error.contains("--max-body"), "{error:?}");
        assert_eq!(code, Some(CloseCode::Size));

        let samples = speech::load_16k(&clip_audio()).unwrap().samples;
        let seconds = samples.len() as f64 / 16_000.0;
        w = ws(addr).await;
        let start = serde_json::json!({"text": ["A man feels calm.@0", "A man feels angry.@60"]});
        w.send(Message::Text(start.to_string().into()))
            .await
            .unwrap();
        let pcm = common::pcm16(&samples);
        w.send(Message::Binary(pcm.into())).await.unwrap();
        w.send(Message::Text(r#"{"end": true}"#.into()))
            .await
            .unwrap();
        let (e, code) = ending(&mut w, Duration::from_secs(10)).await;
        assert!(e.contains("after the audio's end"), "{seconds} s: {e}");
        assert_eq!(code, Some(1008));
    });
}

/// Wrong methods got 405 with an empty body, a repeated parameter took the last, invalid
/// escapes and control characters were accepted; an answer larger than --max-response-mib
/// (110 s with verts=1 was 836 MB) is refused before it is made.
#[test]
fn malformed_queries_wrong_methods_and_huge_answers_get_json_errors() {
    let mut c = quick_limits();
    c.max_response_mib = 1;
    let addr = start(c);
    let audio = std::fs::read(clip_audio()).unwrap();
    for (method, path) in [("GET", "/v1/generate"), ("POST", "/v1/health")] {
        let r = http(addr, method, path, b"");
        assert_eq!(r.status, 405, "{method} {path}");
        assert!(r.json()["error"].as_str().unwrap().contains("method"));
    }
    let r = http(addr, "GET", "/v1/stream", b"");
    assert!(r.json()["error"].as_str().unwrap().contains("WebSocket"));
    let t = enc("A man feels calm.");
    for (query, want) in [
        (
            format!("text={t}&samples=1&samples=5"),
            "samples= given twice",
        ),
        ("text=A%ZZman".to_string(), "two hex digits"),
        ("text=A%2".to_string(), "two hex digits"),
        ("text=%00%00".to_string(), "control character"),
        ("text=%FF%FE".to_string(), "not UTF-8"),
        (
            format!("text={t}&format=json&verts=1"),
            "--max-response-mib",
        ),
    ] {
        let r = http(addr, "POST", &format!("/v1/generate?{query}"), &audio);
        let e = r.json()["error"].as_str().unwrap_or_default().to_string();
        let status = if want.contains("response") { 413 } else { 400 };
        assert_eq!(r.status, status, "{query}: {e}");
        assert!(e.contains(want), "{query}: {want:?} not in {e:?}");
    }
    // The parameters alone fit, and are still served.
    let r = http(
        addr,
        "POST",
        &format!("/v1/generate?text={t}&format=json"),
        &audio,
    );
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
}

/// A run whose checkpoint holds NaN weights answered 200 with `null`s: now 500 naming it.
#[test]
fn a_model_that_gives_nan_is_an_error_not_an_answer() {
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("nan-run");
    testkit::copy_dir(&fixture().run, &copy);
    for name in ["best.bpk", "last.bpk"] {
        let p = copy.join("stage2").join(name);
        if let Ok(mut b) = std::fs::read(&p) {
            let half = b.len() / 2;
            b[half..].fill(0xFF); // NaN at any alignment
            std::fs::write(&p, b).unwrap();
        }
    }
    let addr = start(server::Config::for_run(copy));
    let audio = std::fs::read(clip_audio()).unwrap();
    for format in ["npy", "json"] {
        let q = format!("/v1/generate?text={}&format={format}", enc("A man."));
        let r = http(addr, "POST", &q, &audio);
        assert_eq!(r.status, 500, "{format}");
        assert!(r.json()["error"].as_str().unwrap().contains("non-finite"));
    }
}
