//! The studio in headless Chromium against the real server (a tiny log-mel run trained on the
//! shipped corpus): an uploaded WAV is generated, rendered and played; live mode streams
//! Chromium's fake microphone (fed from a WAV) through /v1/stream and receives frames at
//! the speech's 25 fps.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

#[path = "../../crates/server/tests/common/tiny.rs"]
mod tiny;

fn train(runs: &Path) -> PathBuf {
    vqface::train::train(&tiny::tiny_run(runs)).unwrap()
}

fn start(run: PathBuf) -> SocketAddr {
    let mut config = server::Config::for_run(run);
    config.addr = "127.0.0.1:0".parse().unwrap();
    server::spawn(config).unwrap()
}

fn pre(dom: &str, id: &str) -> serde_json::Value {
    let s = dom
        .split(&format!("<pre id=\"{id}\">"))
        .nth(1)
        .and_then(|s| s.split("</pre>").next())
        .unwrap_or_else(|| panic!("no #{id} in the page: {dom}"));
    serde_json::from_str(&s.replace("&quot;", "\"").replace("&amp;", "&")).unwrap()
}

/// A WAV of a corpus clip (speech), 16 kHz mono.
fn speech_wav(dir: &Path) -> PathBuf {
    let clip =
        e2e::data_dir().join("synthetic_talking_corpus/audio/MS01_front_angry_level1_026.flac");
    let a = speech::load_16k(&clip).unwrap();
    let p = dir.join("speech.wav");
    speech::audio::write_wav(&p, &a.samples, 16000).unwrap();
    p
}

/// Serves `wav` at `/speech.wav` from another origin, with the CORS header the page needs.
fn serve_wav(wav: PathBuf) -> SocketAddr {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async move {
            let body = std::fs::read(&wav).unwrap();
            let app = axum::Router::new().route(
                "/speech.wav",
                axum::routing::get(move || async move {
                    (
                        [
                            ("content-type", "audio/wav"),
                            ("access-control-allow-origin", "*"),
                        ],
                        body.clone(),
                    )
                }),
            );
            let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            tx.send(l.local_addr().unwrap()).unwrap();
            axum::serve(l, app).await.unwrap();
        });
    });
    rx.recv().unwrap()
}

#[test]
fn the_studio_generates_from_an_upload_and_streams_the_microphone() {
    let dir = tempfile::tempdir().unwrap();
    let run = train(&dir.path().join("runs"));
    let addr = start(run);
    let wav = speech_wav(dir.path());

    // Upload: the page fetches the WAV, POSTs it, loads the .glb and plays it with the audio.
    let media = serve_wav(wav.clone());
    let url = format!(
        "http://{addr}/?generate=1&text=A%20woman%20feels%20furious.&audio=http://{media}/speech.wav"
    );
    let mut last = serde_json::Value::Null;
    for _ in 0..3 {
        let profile = tempfile::tempdir().unwrap();
        let out = e2e::run_chromium(
            profile.path(),
            &["--dump-dom", "--virtual-time-budget=15000"],
            &url,
        );
        let dom = String::from_utf8_lossy(&out.stdout).to_string();
        let (studio, viewer) = (pre(&dom, "studio-status"), pre(&dom, "status"));
        last = serde_json::json!({"studio": studio, "viewer": viewer});
        if studio["generated"] == true && viewer["frame"].as_u64().unwrap_or(0) > 0 {
            break;
        }
    }
    eprintln!("studio after upload: {last}");
    assert!(last["studio"]["error"].is_null(), "{last}");
    assert_eq!(last["studio"]["generated"], true, "{last}");
    let frames = vqface::service::Service::frames_of(speech::load_16k(&wav).unwrap().samples.len());
    assert_eq!(last["studio"]["frames"].as_u64().unwrap() as usize, frames);
    assert_eq!(last["viewer"]["loaded"], true);
    assert_eq!(last["viewer"]["rig"], true);
    assert!(
        last["viewer"]["frame"].as_u64().unwrap() > 0,
        "playing: {last}"
    );

    // Live: Chromium's fake microphone plays the WAV; the page streams 3 s of it, counted on
    // the audio clock (a page timer ran on virtual time and had stopped runs after 0–0.5 s),
    // and keeps a request in flight meanwhile so that the virtual-time budget waits for the
    // real-time microphone (without it the DOM was dumped while the microphone was still
    // opening in about half the runs). A run that did not finish is tried again, up to three
    // times; the assertions below need one that finished.
    let mut studio = serde_json::Value::Null;
    for _ in 0..3 {
        let profile = tempfile::tempdir().unwrap();
        let fake = format!("--use-file-for-fake-audio-capture={}", wav.display());
        let out = e2e::run_chromium(
            profile.path(),
            &[
                "--dump-dom",
                "--virtual-time-budget=60000",
                "--use-fake-ui-for-media-stream",
                "--use-fake-device-for-media-stream",
                &fake,
            ],
            &format!("http://{addr}/?live=1&seconds=3"),
        );
        let dom = String::from_utf8_lossy(&out.stdout).to_string();
        studio = pre(&dom, "studio-status");
        eprintln!("studio live: {studio}");
        if studio["live"]["done"] == true {
            break;
        }
    }
    let live = &studio["live"];
    assert!(live["error"].is_null(), "{studio}");
    assert_eq!(live["done"], true, "{studio}");
    let sent = live["sent_s"].as_f64().unwrap();
    let received = live["frames_received"].as_f64().unwrap();
    // Every 40 ms of streamed speech came back as a frame: exactly the frames of the audio
    // sent, and all of them arrived. (Under the virtual-time budget arrival times are not
    // wall-clock times; the wall-clock latency of streamed frames is measured by
    // `crates/server/examples/loadtest.rs stream`.) The page counts only audio it sent before `end`:
    // counting a capture chunk that came after it once left 11 frames for "0.512 s".
    assert!(sent >= 3.0, "the page streams 3 s of audio: {studio}");
    let samples = (sent * 16_000.0).round() as usize;
    let expected = vqface::service::Service::frames_of(samples);
    assert_eq!(
        received as usize, expected,
        "{received} frames for {sent} s: {studio}"
    );
    assert_eq!(live["server_frames"].as_f64(), Some(received), "{studio}");
}
