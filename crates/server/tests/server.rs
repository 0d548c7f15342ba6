//! The server against a real (tiny, log-mel) run trained on the shipped synthetic corpus:
//! the same numbers as `cli generate`, every format, a JSON error for every bad input, a full
//! queue answered with 503, and streaming that matches offline generation.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use common::{Fixture, Reply, clip_audio, data, enc, fixture, generate, http, start};
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

mod common;

/// The server's default streaming windowing (`--stream-window 32 --stream-overlap 8`).
const STREAM_WINDOWING: vqface::service::Windowing = vqface::service::Windowing {
    window: 32,
    overlap: 8,
};

/// `cli generate` of the fixture clip's audio, two samples (with `--baseline` if given): its
/// `params.npy`.
fn cli_generate(
    f: &Fixture,
    text: &str,
    subject: &str,
    seed: u64,
    baseline: Option<vqface::baselines::BaselineKind>,
) -> formats::npy::NpyArray {
    let out = tempfile::tempdir().unwrap();
    let g = vqface::generate::GenerateRequest {
        subject: Some(subject.into()),
        samples: 2,
        seed,
        run: vqface::run::RunChoice::of(f.run.clone()),
        baseline,
        ..request(text, out.path())
    };
    vqface::generate::generate(&g).unwrap();
    formats::npy::NpyArray::read(out.path().join("params.npy")).unwrap()
}

/// `generate --audio CLIP --text TEXT --out OUT` with the defaults for the rest.
fn request(text: &str, out: &Path) -> vqface::generate::GenerateRequest {
    vqface::generate::GenerateRequest::new(clip_audio(), vec![text.into()], out.to_path_buf())
}

fn npy_f32(bytes: &[u8]) -> (Vec<usize>, Vec<f32>) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.npy");
    std::fs::write(&p, bytes).unwrap();
    let a = formats::npy::NpyArray::read(&p).unwrap();
    (a.shape.clone(), a.to_f32().unwrap())
}

#[test]
fn generate_matches_the_cli_and_every_bad_input_gets_a_json_error() {
    let f = fixture();
    let addr = start(server::Config::for_run(f.run.clone()));
    let h = http(addr, "GET", "/v1/health", b"");
    assert_eq!((h.status, h.json()["status"].as_str()), (200, Some("ok")));
    let info = http(addr, "GET", "/v1/info", b"").json();
    assert_eq!(info["speech"], "logmel");
    assert_eq!(info["fps"], 25);
    let subject = info["subjects"][0].as_str().unwrap().to_string();

    // The same numbers as `cli generate` for the same audio, sentence, subject and seed.
    let audio = std::fs::read(clip_audio()).unwrap();
    let text = "A woman feels furious.";
    let cli = cli_generate(f, text, &subject, 4, None);
    let q = format!("text={}&subject={subject}&samples=2&seed=4", enc(text));
    let r = generate(addr, &format!("{q}&format=npy"), &audio);
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let (shape, served) = npy_f32(&r.body);
    assert_eq!(shape, cli.shape, "(samples, T, 103)");
    assert_eq!(
        served,
        cli.to_f32().unwrap(),
        "bit-identical to cli generate"
    );
    let frames = shape[1];

    // JSON with vertices, and the .glb rig.
    let j = generate(addr, &format!("{q}&format=json&verts=1"), &audio);
    assert_eq!(j.status, 200);
    let j = j.json();
    assert_eq!(
        j["params"][1][frames - 1][102].as_f64().unwrap() as f32,
        served[served.len() - 1]
    );
    assert_eq!(j["verts"].as_array().unwrap().len(), frames);
    let glb = generate(addr, &format!("{q}&format=glb"), &audio);
    assert_eq!(&glb.body[..4], b"glTF");
    assert!(glb.headers.contains("model/gltf-binary"));

    // Keyed sentences are accepted; out-of-order keys are not.
    let keyed = format!(
        "/v1/generate?text={}&text={}",
        enc("A man feels calm.@0"),
        enc("A man feels furious.@1.5")
    );
    assert_eq!(http(addr, "POST", &keyed, &audio).status, 200);

    // Every bad input: a JSON error naming the problem.
    let bad = |addr: SocketAddr, path: &str, body: &[u8], status: u16, words: &str| {
        let r = http(addr, "POST", path, body);
        let msg = r.json()["error"].as_str().unwrap_or_default().to_string();
        assert_eq!(r.status, status, "{path}: {msg}");
        assert!(msg.contains(words), "{path}: {msg:?} lacks {words:?}");
    };
    let t = enc(text);
    let g = |query: &str| format!("/v1/generate?text={t}{query}");
    bad(
        addr,
        &g(""),
        b"RIFF this is not audio",
        400,
        "uploaded audio",
    );
    bad(addr, &g(""), b"", 400, "body is empty");
    for (path, words) in [
        (g("&subject=NOBODY"), "unknown subject"),
        ("/v1/generate?text=%20".into(), "empty"),
        ("/v1/generate".into(), "no emotion sentence"),
        (g("&format=obj"), "npy, glb or json"),
        (g("&samples=0"), "samples=0"),
        (g("&samples=x"), "not a whole number"),
        (g("&colour=red"), "unknown parameter"),
        (g("&verts=1"), "format=json"),
        (
            format!("/v1/generate?text={}&text={}", enc("a@2"), enc("b@1")),
            "must increase",
        ),
        // A key after the audio's end would never apply (it was taken and not used).
        (
            format!("/v1/generate?text={}&text={}", enc("a@0"), enc("b@99")),
            "after the audio's end",
        ),
    ] {
        bad(addr, &path, &audio, 400, words);
    }
    let r = http(addr, "GET", "/v1/nothing", b"");
    assert_eq!(r.status, 404);
    assert!(r.json()["error"].to_string().contains("no such route"));

    // Limits: body size and audio length.
    let mut small = server::Config::for_run(f.run.clone());
    small.max_body = 1000;
    small.max_audio_s = 0.5;
    bad(start(small), &g(""), &audio, 413, "exceeds 1000 bytes");
    let mut short = server::Config::for_run(f.run.clone());
    short.max_audio_s = 0.5;
    bad(start(short), &g(""), &audio, 413, "at most 0.5 s");
}

/// Limits that would make every request fail, or exhaust memory at start, are refused by
/// name before any run is loaded: `--timeout-s nan` became a 1 ms timeout (every request
/// 504), `--workers 0` was silently one worker, `--workers 100000` began loading 100,000
/// copies of the run, and `--max-body 0` answered 413 to every request.
#[test]
fn limits_that_could_serve_nothing_are_refused_at_start() {
    type Set = fn(&mut server::Config);
    let cases: [(&str, Set); 7] = [
        ("--timeout-s", |c| c.timeout_s = f64::NAN),
        ("--timeout-s", |c| c.timeout_s = 0.0),
        ("--timeout-s", |c| c.timeout_s = f64::INFINITY),
        ("--workers", |c| c.workers = 0),
        ("--workers", |c| c.workers = 100_000),
        ("--max-body", |c| c.max_body = 0),
        ("--max-audio-s", |c| c.max_audio_s = f64::NAN),
    ];
    for (flag, set) in cases {
        let mut c = server::Config::for_run(PathBuf::from("/nonexistent-run"));
        set(&mut c);
        let e = server::build(c).err().expect("refused").to_string();
        assert!(
            e.contains(flag) && !e.contains("nonexistent-run"),
            "{flag}: {e}"
        );
    }
}

#[test]
fn a_full_queue_answers_503_with_retry_after_and_the_server_stays_up() {
    let f = fixture();
    let mut c = server::Config::for_run(f.run.clone());
    c.workers = 1;
    c.queue = 1;
    let addr = start(c);
    let audio = std::fs::read(clip_audio()).unwrap();
    let path = format!("/v1/generate?text={}&samples=20", enc("A woman feels sad."));
    let replies: Vec<Reply> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..8)
            .map(|_| s.spawn(|| http(addr, "POST", &path, &audio)))
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let ok = replies.iter().filter(|r| r.status == 200).count();
    let busy: Vec<&Reply> = replies.iter().filter(|r| r.status == 503).collect();
    assert_eq!(ok + busy.len(), 8, "only 200 or 503");
    assert!(ok >= 1 && !busy.is_empty(), "{ok} ok, {} busy", busy.len());
    for b in busy {
        assert!(
            b.headers.to_ascii_lowercase().contains("retry-after: 1"),
            "{}",
            b.headers
        );
        assert!(
            b.json()["error"]
                .as_str()
                .unwrap()
                .contains("queue is full")
        );
    }
    assert_eq!(http(addr, "GET", "/v1/health", b"").status, 200);
}

/// Streams `samples` as PCM16 in pieces of varying size; returns the frames and messages.
async fn stream_clip(
    addr: SocketAddr,
    start: serde_json::Value,
    samples: &[f32],
    pieces: &[usize],
) -> (Vec<f32>, Vec<serde_json::Value>) {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/v1/stream"))
        .await
        .unwrap();
    ws.send(Message::Text(start.to_string().into()))
        .await
        .unwrap();
    let pcm = common::pcm16(samples);
    let mut at = 0;
    let mut k = 0;
    while at < pcm.len() {
        let n = pieces[k % pieces.len()].min(pcm.len() - at);
        ws.send(Message::Binary(pcm[at..at + n].to_vec().into()))
            .await
            .unwrap();
        at += n;
        k += 1;
    }
    ws.send(Message::Text(r#"{"end": true}"#.into()))
        .await
        .unwrap();
    let mut params = Vec::new();
    let mut msgs = Vec::new();
    while let Some(Ok(m)) = ws.next().await {
        if let Message::Text(t) = m {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if let Some(p) = v["params"].as_array() {
                assert_eq!(v["frame"].as_u64().unwrap() as usize, params.len() / 103);
                params.extend(p.iter().map(|x| x.as_f64().unwrap() as f32));
            }
            let done = v["done"] == true || v.get("error").is_some();
            msgs.push(v);
            if done {
                break;
            }
        }
    }
    (params, msgs)
}

async fn stream_error(addr: SocketAddr, first: Message, second: Option<Message>) -> String {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/v1/stream"))
        .await
        .unwrap();
    ws.send(first).await.unwrap();
    if let Some(m) = second {
        ws.send(m).await.unwrap();
    }
    while let Some(Ok(m)) = ws.next().await {
        if let Message::Text(t) = m {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if let Some(e) = v["error"].as_str() {
                return e.to_string();
            }
        }
    }
    panic!("no error message")
}

/// Blendshape targets from the synthetic head: the neutral and two expression components.
fn targets(dir: &Path) {
    let m = flame::load(data().join("synthetic_flame_head.npz")).unwrap();
    flame::mesh::write_obj(&dir.join("neutral.obj"), &m.v_template, &m.faces).unwrap();
    let layer = flame::FlameLayer::new(&m, &burn::tensor::Device::flex());
    for (i, name) in ["JawOpen", "MouthSmileLeft"].iter().enumerate() {
        let mut p = vec![0.0f32; 103];
        p[i] = 2.0;
        let v = layer.decode_sequence_host(&p, &[]).unwrap();
        flame::mesh::write_obj(&dir.join(format!("{name}.obj")), &v, &m.faces).unwrap();
    }
}

#[test]
fn streaming_matches_offline_generation_and_refuses_malformed_messages() {
    let f = fixture();
    let tdir = tempfile::tempdir().unwrap();
    targets(tdir.path());
    let mut c = server::Config::for_run(f.run.clone());
    c.targets = Some(tdir.path().to_path_buf());
    let addr = start(c);
    // With targets, JSON answers carry the rig's weights.
    let audio = std::fs::read(clip_audio()).unwrap();
    let j = http(
        addr,
        "POST",
        &format!("/v1/generate?text={}&format=json", enc("A man.")),
        &audio,
    )
    .json();
    assert_eq!(
        j["blendshapes"]["names"],
        serde_json::json!(["JawOpen", "MouthSmileLeft"])
    );
    let w = j["blendshapes"]["weights"].as_array().unwrap();
    assert_eq!(w.len(), j["frames"].as_u64().unwrap() as usize);
    assert!(
        w.iter()
            .flat_map(|r| r.as_array().unwrap())
            .all(|x| (0.0..=1.0).contains(&x.as_f64().unwrap()))
    );
    let samples = speech::load_16k(&clip_audio()).unwrap().samples;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let start = serde_json::json!({"text": "A woman feels furious.", "sample_rate": 16000, "seed": 4, "rig": true});
    let (streamed, msgs) = rt.block_on(stream_clip(
        addr,
        start.clone(),
        &samples,
        &[640, 3000, 1282, 9000],
    ));
    // However the audio is cut into messages, the frames are the same.
    let (again, _) = rt.block_on(stream_clip(addr, start.clone(), &samples, &[50_000]));
    assert_eq!(again, streamed, "frames depend on how the audio was cut");
    let (small, _) = rt.block_on(stream_clip(addr, start, &samples, &[2]));
    assert_eq!(small, streamed, "frames depend on how the audio was cut");
    let last = msgs.last().unwrap();
    assert_eq!(last["done"], true, "{last}");
    let frames = vqface::service::Service::frames_of(samples.len());
    assert_eq!(last["frames"].as_u64().unwrap() as usize, frames);
    assert_eq!(streamed.len(), frames * 103);
    assert_eq!(msgs[0]["start"]["window"], 32);
    let with_rig = msgs.iter().find(|m| m.get("weights").is_some()).unwrap();
    assert_eq!(with_rig["weights"].as_array().unwrap().len(), 109);
    assert_eq!(with_rig["jaw"].as_array().unwrap().len(), 4);
    assert_eq!(with_rig["blendshapes"].as_array().unwrap().len(), 2);

    // Offline with the streaming windowing: the same frames up to the features (computed on
    // the audio around each window instead of the whole clip).
    let service = vqface::service::Service::load(&f.run, STREAM_WINDOWING).unwrap();
    let cond = service
        .condition(&[vqface::service::KeyedText::parse("A woman feels furious.").unwrap()])
        .unwrap();
    let ids = service.identity(None, true).unwrap();
    let feats = service
        .features(speech::Samples::Memory(&samples), frames, false)
        .unwrap();
    let offline = service
        .generate_features(&feats, frames, &ids, &cond, 1, 4)
        .unwrap()
        .remove(0);
    let rms = |a: &[f32], b: &[f32]| {
        (a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>() / a.len() as f32).sqrt()
    };
    let motion = rms(&offline, &vec![0.0; offline.len()]);
    let diff = rms(&streamed, &offline);
    eprintln!("streamed vs offline: rms difference {diff:.3e} (parameters' rms {motion:.3e})");
    // The generator is bit-exact given the same features (vqvae2's stream test); each window's
    // log-mel is computed on its own segment, which on this clip gives the whole clip's
    // features (the per-clip floor is not reached). A segment's features stretched to another
    // frame count, or segments that follow the message timing, fail this by ~1 %.
    assert!(
        diff <= 1e-3 * motion,
        "streamed differs by {diff} (rms of params {motion})"
    );

    // Malformed messages: each a JSON error naming the problem.
    let e = rt.block_on(stream_error(
        addr,
        Message::Binary(vec![0u8; 64].into()),
        None,
    ));
    assert!(e.contains("first message must be the JSON start"), "{e}");
    let e = rt.block_on(stream_error(
        addr,
        Message::Text("{\"txt\": 1}".into()),
        None,
    ));
    assert!(e.contains("start message"), "{e}");
    let e = rt.block_on(stream_error(
        addr,
        Message::Text(r#"{"text": "A man.", "sample_rate": 44100}"#.into()),
        None,
    ));
    assert!(e.contains("16000"), "{e}");
    let e = rt.block_on(stream_error(
        addr,
        Message::Text(r#"{"text": "A man.", "subject": "NOBODY"}"#.into()),
        None,
    ));
    assert!(e.contains("unknown subject"), "{e}");
    let e = rt.block_on(stream_error(
        addr,
        Message::Text(r#"{"text": "A man."}"#.into()),
        Some(Message::Binary(vec![0u8; 3].into())),
    ));
    assert!(e.contains("even number"), "{e}");
    let e = rt.block_on(stream_error(
        addr,
        Message::Text(r#"{"text": "A man."}"#.into()),
        Some(Message::Text("hello".into())),
    ));
    assert!(e.contains("end"), "{e}");
    assert_eq!(http(addr, "GET", "/v1/health", b"").status, 200);
}

/// The streaming session itself, without the network: however the audio is cut (one sample
/// at a time, odd sizes, all at once), the frames are the same.
#[test]
fn a_stream_session_gives_the_same_frames_however_the_audio_is_cut() {
    let f = fixture();
    let service = vqface::service::Service::load(&f.run, STREAM_WINDOWING).unwrap();
    let cond = service
        .condition(&[vqface::service::KeyedText::parse("A woman feels sad.").unwrap()])
        .unwrap();
    let ids = service.identity(None, true).unwrap();
    let samples = speech::load_16k(&clip_audio()).unwrap().samples;
    let run = |piece: usize| -> Vec<f32> {
        let mut s = vqface::live::Session::new(&service, &ids, &cond, 2, usize::MAX).unwrap();
        let mut out = Vec::new();
        let chunks: Vec<&[f32]> = samples.chunks(piece).collect();
        for (i, c) in chunks.iter().enumerate() {
            out.extend(s.push(&service, c, i + 1 == chunks.len()).unwrap().params);
        }
        assert!(s.is_finished());
        out
    };
    let whole = run(samples.len());
    assert_eq!(
        whole.len(),
        vqface::service::Service::frames_of(samples.len()) * 103
    );
    for piece in [1usize, 77, 319, 641, 5000] {
        assert_eq!(run(piece), whole, "pieces of {piece} samples");
    }
}

#[test]
fn a_baseline_is_served_as_cli_generate_writes_it() {
    let f = fixture();
    // A tiny ProbTalk3D beside the run (its own 53 parameters, emotion-conditioned, sampled).
    let t = vqface::train::TrainRequest {
        model: vqface::train::ModelChoice::Baseline(vqface::baselines::BaselineKind::ProbTalk3D),
        preset: vqvae2::Preset::Tiny,
        beside: Some(f.run.clone()),
        quiet: true,
        ..Default::default()
    };
    vqface::train::train(&t).unwrap();
    let addr = start(server::Config::for_run(f.run.clone()));
    let subject = http(addr, "GET", "/v1/info", b"").json()["subjects"][0]
        .as_str()
        .unwrap()
        .to_string();
    let audio = std::fs::read(clip_audio()).unwrap();
    let cli = cli_generate(
        f,
        "A man is in a rage.",
        &subject,
        9,
        Some(vqface::baselines::BaselineKind::ProbTalk3D),
    );
    let q = format!(
        "text={}&subject={subject}&samples=2&seed=9&baseline=probtalk3d",
        enc("A man is in a rage.")
    );
    let r = http(addr, "POST", &format!("/v1/generate?{q}"), &audio);
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let (shape, served) = npy_f32(&r.body);
    assert_eq!(shape, cli.shape);
    assert!(
        served == cli.to_f32().unwrap(),
        "bit-identical to cli generate"
    );
    // The label given explicitly ("rage" is angry at level 3) gives the same; another differs.
    let same = generate(addr, &format!("{q}&emotion=angry:3"), &audio);
    assert!(npy_f32(&same.body).1 == served);
    let other = generate(addr, &format!("{q}&emotion=happy:1"), &audio);
    assert_eq!(other.status, 200);
    assert!(
        npy_f32(&other.body).1 != served,
        "the emotion label is an input"
    );
    for (query, want) in [
        ("text=A%20man.&baseline=probtalk3d", "emotion word"),
        ("text=A%20man.&baseline=nosuch", "one of faceformer"),
        ("text=A%20man.&baseline=codetalker", "not trained"),
        (
            "text=A%20man.&baseline=faceformer&samples=2",
            "deterministic",
        ),
        (
            "text=A%20man.&emotion=happy",
            "emotion-conditioned baseline",
        ),
        (
            "text=A%20man.&baseline=probtalk3d&emotion=glad",
            "one of neutral",
        ),
        // A baseline takes one sentence: the keys after the first were not used.
        (
            "text=A%20man%20feels%20calm.%400&text=A%20man%20feels%20sad.%401&baseline=probtalk3d",
            "one sentence",
        ),
    ] {
        let r = http(addr, "POST", &format!("/v1/generate?{query}"), &audio);
        let msg = r.json()["error"].as_str().unwrap_or_default().to_string();
        assert_eq!(r.status, 400, "{query}: {msg}");
        assert!(msg.contains(want), "{query}: {want:?} not in {msg:?}");
    }
}

/// A Live Link Face packet decoded by hand from docs/livelink.md: (frame, fps, values).
fn live_link_packet(b: &[u8]) -> (u32, u32, Vec<f32>) {
    assert_eq!(b[0], 6, "version");
    let mut i = 1;
    for _ in 0..2 {
        let n = i32::from_be_bytes(b[i..i + 4].try_into().unwrap()) as usize;
        i += 4 + n;
    }
    let be = |i: usize| u32::from_be_bytes(b[i..i + 4].try_into().unwrap());
    let (frame, fps) = (be(i), be(i + 8));
    assert_eq!(be(i + 12), 1, "rate denominator");
    assert_eq!(b[i + 16], 61);
    let values = b[i + 17..]
        .chunks_exact(4)
        .map(|c| f32::from_be_bytes(c.try_into().unwrap()))
        .collect();
    (frame, fps, values)
}

/// Every packet until none arrives for a second.
fn live_link_received(socket: &std::net::UdpSocket) -> Vec<(u32, u32, Vec<f32>)> {
    socket
        .set_read_timeout(Some(std::time::Duration::from_secs(1)))
        .unwrap();
    let mut buf = [0u8; 2048];
    let mut out = Vec::new();
    while let Ok(n) = socket.recv(&mut buf) {
        out.push(live_link_packet(&buf[..n]));
    }
    out
}

/// `generate --livelink` sends the frames of its own `weights_livelink.csv` (60 fps), in order
/// and at consecutive frame numbers; `serve --livelink` sends a stream's weights as the same
/// resampling of them offline would.
#[test]
fn live_link_carries_the_csv_of_generate_and_the_weights_of_a_stream() {
    let f = fixture();
    let tdir = tempfile::tempdir().unwrap();
    targets(tdir.path());
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = udp.local_addr().unwrap().to_string();
    let out = tempfile::tempdir().unwrap();
    let g = vqface::generate::GenerateRequest {
        run: vqface::run::RunChoice::of(f.run.clone()),
        targets: Some(tdir.path().to_path_buf()),
        livelink: Some(to.clone()),
        ..request("A man feels happy.", out.path())
    };
    vqface::generate::generate(&g).unwrap();
    let got = live_link_received(&udp);
    let csv = std::fs::read_to_string(out.path().join("weights_livelink.csv")).unwrap();
    let rows: Vec<Vec<f32>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').skip(2).map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(got.len(), rows.len(), "one packet per CSV row");
    for (k, (frame, fps, values)) in got.iter().enumerate() {
        assert_eq!((*frame, *fps), (got[0].0 + k as u32, 60));
        assert_eq!(values, &rows[k], "frame {k}");
    }
    // Unread Live Link flags are refused; so is a rig without ARKit names.
    let e = vqface::generate::generate(&vqface::generate::GenerateRequest {
        run: vqface::run::RunChoice::of(f.run.clone()),
        livelink_fps: 30,
        ..vqface::generate::GenerateRequest::new("a.wav".into(), vec!["t".into()], "o".into())
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--livelink-fps") && e.contains("without --livelink"),
        "{e}"
    );

    // The server: a stream's blendshapes, resampled to 60 fps offline, are what it sent.
    let mut c = server::Config::for_run(f.run.clone());
    c.targets = Some(tdir.path().to_path_buf());
    c.livelink = Some(to.clone());
    let addr = start(c);
    let samples = speech::load_16k(&clip_audio()).unwrap().samples;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let st = serde_json::json!({"text": "A woman feels furious.", "sample_rate": 16000});
    let (_, msgs) = rt.block_on(stream_clip(addr, st, &samples, &[3000]));
    let weights: Vec<Vec<f32>> = msgs
        .iter()
        .filter_map(|m| m["blendshapes"].as_array())
        .map(|b| b.iter().map(|x| x.as_f64().unwrap() as f32).collect())
        .collect();
    let solved = retarget::Solved {
        names: vec!["JawOpen".into(), "MouthSmileLeft".into()],
        fps: 25.0,
        frames: weights.len(),
        weights,
        rms_error: 0.0,
        max_frame_error: 0.0,
    };
    let want = solved.resampled(60.0).live_link_values().unwrap();
    let got = live_link_received(&udp);
    assert_eq!(got.len(), want.len());
    for (k, (frame, _, values)) in got.iter().enumerate() {
        assert_eq!(*frame, got[0].0 + k as u32);
        assert_eq!(values[..], want[k][..], "frame {k}");
    }
}
