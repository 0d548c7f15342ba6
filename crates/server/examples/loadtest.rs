//! Load and latency test for `cli serve`.
//!
//! - `loadtest http --addr A --audio F --clients N --seconds S`: N clients POST
//!   /v1/generate in a loop; throughput, p50/p95/p99 latency, errors by status.
//! - `loadtest stream --addr A --audio F [--clients N]`: each client streams the audio at
//!   real-time pace in 40 ms pieces; the latency of a frame is its arrival time minus the send
//!   time of the piece that completed the audio it was computed from (`audio_samples`), so
//!   the designed look-ahead is excluded.
//! - `loadtest compute --run RUN --audio F`: in-process, the generator's compute per 40 ms
//!   hop of streaming (`vqface::live::Session::push` timings), no network.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Parser;
use futures_util::{SinkExt, StreamExt};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

#[derive(Parser)]
struct Args {
    /// http | stream | compute
    mode: String,
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    #[arg(long)]
    audio: PathBuf,
    #[arg(long, default_value = "A woman feels happy.")]
    text: String,
    #[arg(long, default_value_t = 4)]
    clients: usize,
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// For `compute`: the run; streaming windowing as the server's defaults.
    #[arg(long)]
    run: Option<PathBuf>,
    #[arg(long, default_value_t = 32)]
    stream_window: usize,
    #[arg(long, default_value_t = 8)]
    stream_overlap: usize,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn enc(s: &str) -> String {
    form_urlencoded::byte_serialize(s.as_bytes()).collect()
}

async fn post(addr: SocketAddr, path: &str, body: &[u8]) -> std::io::Result<u16> {
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await?;
    s.write_all(body).await?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).await?;
    Ok(std::str::from_utf8(raw.get(9..12).unwrap_or(b"000"))
        .unwrap_or("0")
        .parse()
        .unwrap_or(0))
}

async fn http_mode(a: &Args) {
    let body = std::fs::read(&a.audio).expect("audio");
    let path = format!("/v1/generate?text={}&format=npy", enc(&a.text));
    let until = Instant::now() + Duration::from_secs_f64(a.seconds);
    let started = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..a.clients {
        let (body, path, addr) = (body.clone(), path.clone(), a.addr);
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut errors = std::collections::BTreeMap::<u16, usize>::new();
            while Instant::now() < until {
                let t = Instant::now();
                match post(addr, &path, &body).await {
                    Ok(200) => lat.push(t.elapsed().as_secs_f64()),
                    Ok(s) => *errors.entry(s).or_default() += 1,
                    Err(_) => *errors.entry(0).or_default() += 1,
                }
            }
            (lat, errors)
        }));
    }
    let mut lat = Vec::new();
    let mut errors = std::collections::BTreeMap::<u16, usize>::new();
    for t in tasks {
        let (l, e) = t.await.expect("client");
        lat.extend(l);
        for (k, v) in e {
            *errors.entry(k).or_default() += v;
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let n = lat.len();
    println!(
        "{{\"mode\": \"http\", \"clients\": {}, \"seconds\": {wall:.1}, \"ok\": {n}, \"throughput_rps\": {:.3}, \"p50_s\": {:.3}, \"p95_s\": {:.3}, \"p99_s\": {:.3}, \"errors\": {:?}}}",
        a.clients,
        n as f64 / wall,
        pct(&mut lat, 0.5),
        pct(&mut lat, 0.95),
        pct(&mut lat, 0.99),
        errors
    );
}

async fn stream_one(addr: SocketAddr, text: String, samples: Vec<f32>) -> (Vec<f64>, usize, f64) {
    let (ws, _) =
        tokio_tungstenite::connect_async_with_config(format!("ws://{addr}/v1/stream"), None, true)
            .await
            .expect("connect");
    let (mut tx, mut rx) = ws.split();
    let start = serde_json::json!({"text": text, "sample_rate": 16000});
    tx.send(Message::Text(start.to_string().into()))
        .await
        .expect("start");
    let t0 = Instant::now();
    // The sender: 40 ms pieces at real-time pace; piece k ends at sample 640 (k + 1).
    let sender = tokio::spawn(async move {
        let mut sent_at = Vec::new();
        for (k, piece) in samples.chunks(640).enumerate() {
            let due = t0 + Duration::from_millis(40 * k as u64);
            tokio::time::sleep_until(due.into()).await;
            let pcm: Vec<u8> = piece
                .iter()
                .flat_map(|&x| audio::to_i16(x).to_le_bytes())
                .collect();
            tx.send(Message::Binary(pcm.into())).await.expect("send");
            sent_at.push(t0.elapsed().as_secs_f64());
        }
        tx.send(Message::Text(r#"{"end": true}"#.into()))
            .await
            .expect("end");
        sent_at
    });
    let mut arrivals = Vec::new();
    while let Some(Ok(m)) = rx.next().await {
        if let Message::Text(t) = m {
            let v: serde_json::Value = serde_json::from_str(&t).expect("json");
            if v.get("frame").is_some() {
                arrivals.push((
                    t0.elapsed().as_secs_f64(),
                    v["audio_samples"].as_u64().unwrap_or(0) as usize,
                ));
            }
            if v.get("done").is_some() || v.get("error").is_some() {
                if let Some(e) = v.get("error") {
                    eprintln!("stream error: {e}");
                }
                break;
            }
        }
    }
    let sent_at = sender.await.expect("sender");
    let n = sent_at.len();
    let mut lat = Vec::new();
    for (at, samples) in &arrivals {
        // The piece that completed `samples` (the last piece for the end of the stream).
        let k = samples.div_ceil(640).saturating_sub(1).min(n - 1);
        lat.push(at - sent_at[k]);
    }
    if std::env::var_os("LOADTEST_VERBOSE").is_some() {
        for ((at, s), l) in arrivals.iter().zip(&lat) {
            eprintln!(
                "arrival {at:.3} s, audio_samples {s}, latency {:.1} ms",
                1e3 * l
            );
        }
    }
    let span = arrivals.last().map_or(0.0, |a| a.0) - arrivals.first().map_or(0.0, |a| a.0);
    (lat, arrivals.len(), span)
}

async fn stream_mode(a: &Args) {
    let samples = speech::load_16k(&a.audio).expect("audio").samples;
    let mut tasks = Vec::new();
    for _ in 0..a.clients {
        tasks.push(tokio::spawn(stream_one(
            a.addr,
            a.text.clone(),
            samples.clone(),
        )));
    }
    let mut lat = Vec::new();
    let mut frames = 0;
    for t in tasks {
        let (l, f, _) = t.await.expect("client");
        lat.extend(l);
        frames += f;
    }
    println!(
        "{{\"mode\": \"stream\", \"clients\": {}, \"audio_s\": {:.2}, \"frames\": {frames}, \"latency_p50_ms\": {:.1}, \"latency_p95_ms\": {:.1}, \"latency_p99_ms\": {:.1}, \"latency_max_ms\": {:.1}}}",
        a.clients,
        samples.len() as f64 / 16000.0,
        1e3 * pct(&mut lat, 0.5),
        1e3 * pct(&mut lat, 0.95),
        1e3 * pct(&mut lat, 0.99),
        1e3 * pct(&mut lat, 1.0),
    );
}

fn compute_mode(a: &Args) {
    let run = a.run.clone().expect("--run");
    let service = vqface::service::Service::load(
        &run,
        vqface::service::Windowing {
            window: a.stream_window,
            overlap: a.stream_overlap,
        },
    )
    .expect("run");
    let samples = speech::load_16k(&a.audio).expect("audio").samples;
    let cond = service
        .condition(&[vqface::service::KeyedText::parse(&a.text).expect("text")])
        .expect("text");
    let ids = service.identity(None, false).expect("identity");
    let mut times = Vec::new();
    let mut idle = Vec::new();
    for rep in 0..3 {
        let mut s = vqface::live::Session::new(&service, &ids, &cond, 0, usize::MAX).expect("s");
        let n = samples.len().div_ceil(640);
        for (k, piece) in samples.chunks(640).enumerate() {
            let t = Instant::now();
            let f = s.push(&service, piece, k + 1 == n).expect("push");
            let dt = t.elapsed().as_secs_f64();
            if rep > 0 {
                if f.params.is_empty() {
                    idle.push(dt);
                } else {
                    times.push((dt, f.params.len() / 103));
                }
            }
        }
    }
    // Streamed against offline generation with the same windowing (whole-clip features).
    let mut s = vqface::live::Session::new(&service, &ids, &cond, 0, usize::MAX).expect("s");
    let streamed = s.push(&service, &samples, true).expect("push").params;
    let frames = vqface::service::Service::frames_of(samples.len());
    let feats = service
        .features(speech::Samples::Memory(&samples), frames, false)
        .expect("features");
    let offline = service
        .generate_features(&feats, frames, &ids, &cond, 1, 0)
        .expect("offline")
        .remove(0);
    let rms = |a: &[f32], b: &[f32]| {
        (a.iter()
            .zip(b)
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt()
    };
    let scale = rms(&offline, &vec![0.0; offline.len()]);
    let diff = rms(&streamed, &offline) / scale;
    // The scale of sampling itself: another seed's offline sample.
    let other = service
        .generate_features(&feats, frames, &ids, &cond, 1, 1)
        .expect("offline")
        .remove(0);
    let seeds = rms(&other, &offline) / scale;
    let total: f64 = times.iter().map(|t| t.0).sum::<f64>() + idle.iter().sum::<f64>();
    let hops = 2.0 * (samples.len() as f64 / 640.0);
    let mut win: Vec<f64> = times.iter().map(|t| t.0).collect();
    println!(
        "{{\"mode\": \"compute\", \"speech\": {:?}, \"window\": {}, \"overlap\": {}, \"windows\": {}, \"window_compute_ms_p50\": {:.1}, \"window_compute_ms_p95\": {:.1}, \"compute_per_40ms_hop_ms\": {:.2}, \"streamed_vs_offline_rms_relative\": {:.4}, \"seed1_vs_seed0_rms_relative\": {:.4}}}",
        service.cfg.speech,
        a.stream_window,
        a.stream_overlap,
        times.len(),
        1e3 * pct(&mut win, 0.5),
        1e3 * pct(&mut win, 0.95),
        1e3 * total / hops,
        diff,
        seeds,
    );
}

fn main() {
    let a = Args::parse();
    match a.mode.as_str() {
        "compute" => compute_mode(&a),
        m => {
            let rt = tokio::runtime::Runtime::new().expect("runtime");
            match m {
                "http" => rt.block_on(http_mode(&a)),
                "stream" => rt.block_on(stream_mode(&a)),
                _ => eprintln!("mode: http, stream or compute"),
            }
        }
    }
}
