//! The server under abuse and load at once, on loopback only and bounded in count and time:
//! 32 idle WebSockets and 32 slowloris connections beside 8 real clients. The real clients'
//! p95 latency must stay within 2× its unloaded value, and the process's memory under a
//! stated bound. One test in its own binary, so no other test shares its CPU.

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use common::{clip_audio, enc, fixture, http, start};
use futures_util::SinkExt;
use tokio_tungstenite::tungstenite::Message;

mod common;

const REAL_CLIENTS: usize = 8;
const REQUESTS_EACH: usize = 8;
const IDLE_STREAMS: usize = 32;
const SLOWLORIS: usize = 32;
/// Peak resident memory of this whole process (the tiny run, the test harness, the server
/// and every abusive connection): 75 MiB measured on the 2-core AMD EPYC (2026-12-22).
const MAX_RSS_MIB: f64 = 256.0;

/// Every real client's request latencies (all clients at once).
fn real_traffic(addr: SocketAddr, audio: &[u8]) -> Vec<Duration> {
    let q = format!("/v1/generate?text={}", enc("A woman feels happy."));
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..REAL_CLIENTS)
            .map(|_| {
                s.spawn(|| {
                    (0..REQUESTS_EACH)
                        .map(|_| {
                            let t0 = Instant::now();
                            let r = http(addr, "POST", &q, audio);
                            assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
                            t0.elapsed()
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    })
}

fn p95(mut d: Vec<Duration>) -> Duration {
    d.sort();
    d[((d.len() as f64 * 0.95).ceil() as usize).saturating_sub(1)]
}

/// `VmHWM` (peak resident set) of this process in MiB.
fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kb: f64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap();
    kb / 1024.0
}

#[test]
fn real_clients_keep_their_latency_beside_idle_and_slow_ones() {
    let mut c = server::Config::for_run(fixture().run.clone());
    // Limits wide enough that every abusive connection is held for the whole test: the
    // slots apart, not the timeouts, must keep the real clients served.
    c.idle_timeout_s = 120.0;
    c.body_timeout_s = 120.0;
    c.max_streams = 2 * IDLE_STREAMS;
    c.max_uploads = 2 * (SLOWLORIS + REAL_CLIENTS);
    let addr = start(c);
    let audio = std::fs::read(clip_audio()).unwrap();
    real_traffic(addr, &audio); // warm-up
    let unloaded = p95(real_traffic(addr, &audio));

    let rt = tokio::runtime::Runtime::new().unwrap();
    let streams = rt.block_on(async {
        let mut v = Vec::new();
        for _ in 0..IDLE_STREAMS {
            let url = format!("ws://{addr}/v1/stream");
            let (mut w, _) = tokio_tungstenite::connect_async(url).await.unwrap();
            w.send(Message::Text(
                r#"{"text":"calm","sample_rate":16000}"#.into(),
            ))
            .await
            .unwrap();
            v.push(w);
        }
        v
    });
    let q = format!("/v1/generate?text={}", enc("A man."));
    let slow: Vec<TcpStream> = (0..SLOWLORIS)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            write!(
                s,
                "POST {q} HTTP/1.1\r\nHost: x\r\nContent-Length: 100000\r\n\r\n"
            )
            .unwrap();
            s.write_all(&[0u8; 1000]).unwrap();
            s
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let loaded = p95(real_traffic(addr, &audio));
    let rss = peak_rss_mib();
    eprintln!(
        "p95 latency of {REAL_CLIENTS} clients × {REQUESTS_EACH} requests: unloaded {unloaded:?}, \
         beside {IDLE_STREAMS} idle streams and {SLOWLORIS} slowloris {loaded:?}; peak RSS {rss:.0} MiB"
    );
    drop(slow);
    drop(streams);
    assert!(
        loaded <= 2 * unloaded,
        "p95 {loaded:?} under abuse, {unloaded:?} without"
    );
    assert!(rss < MAX_RSS_MIB, "peak RSS {rss:.0} MiB");
}
