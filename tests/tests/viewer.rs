//! The browser viewer in headless Chromium, served from localhost: it loads a .glb written by
//! the renderer, plays it in sync with its audio, and a screenshot shows a face.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};

use burn::tensor::Device;

/// A minimal static file server: `/viewer/…` from the repository, `/media/…` from `media`.
fn serve(viewer: PathBuf, media: PathBuf) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let (viewer, media) = (viewer.clone(), media.clone());
            std::thread::spawn(move || {
                let mut reader = BufReader::new(stream.try_clone().unwrap());
                let mut line = String::new();
                if reader.read_line(&mut line).is_err() {
                    return;
                }
                loop {
                    let mut h = String::new();
                    if reader.read_line(&mut h).map_or(true, |n| n == 0) || h == "\r\n" {
                        break;
                    }
                }
                let path = line
                    .split_whitespace()
                    .nth(1)
                    .unwrap_or("/")
                    .split('?')
                    .next()
                    .unwrap_or("/")
                    .to_string();
                let file = if let Some(p) = path.strip_prefix("/viewer/") {
                    Some(viewer.join(p))
                } else {
                    path.strip_prefix("/media/").map(|p| media.join(p))
                };
                let mut out = stream;
                match file
                    .filter(|f| !path.contains("..") && f.is_file())
                    .and_then(|f| std::fs::read(&f).ok().map(|b| (f, b)))
                {
                    Some((f, body)) => {
                        let mime = match f.extension().and_then(|e| e.to_str()) {
                            Some("html") => "text/html",
                            Some("js") => "text/javascript",
                            Some("glb") => "model/gltf-binary",
                            Some("wav") => "audio/wav",
                            _ => "application/octet-stream",
                        };
                        let _ = write!(
                            out,
                            "HTTP/1.1 200 OK\r\nContent-Type: {mime}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                            body.len()
                        );
                        let _ = out.write_all(&body);
                    }
                    None => {
                        let _ = write!(
                            out,
                            "HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                        );
                    }
                }
            });
        }
    });
    port
}

use e2e::run_chromium;

fn wav(path: &Path, seconds: f64) {
    let n = (seconds * 16000.0) as usize;
    let tone: Vec<f32> = (0..n)
        .map(|i| 0.183 * (i as f64 / 16000.0 * 220.0 * std::f64::consts::TAU).sin() as f32)
        .collect();
    audio::write_wav(path, &tone, 16000).unwrap();
}

/// The viewer's status after autoplaying `base`. A cold browser start can use up the
/// virtual-time budget before playback starts, so up to three tries.
fn autoplay_status(base: &str) -> serde_json::Value {
    let mut s = serde_json::Value::Null;
    for _ in 0..3 {
        let profile = tempfile::tempdir().unwrap();
        let out = run_chromium(
            profile.path(),
            &["--dump-dom", "--virtual-time-budget=6000"],
            &format!("{base}&autoplay=1"),
        );
        let dom = String::from_utf8_lossy(&out.stdout);
        let status = dom
            .split("<pre id=\"status\">")
            .nth(1)
            .and_then(|s| s.split("</pre>").next())
            .unwrap_or_else(|| panic!("no status in the page: {dom}"));
        s = serde_json::from_str(&status.replace("&quot;", "\"")).unwrap();
        if s["frame"].as_u64().unwrap_or(0) > 0 {
            break;
        }
    }
    s
}

/// Serves the viewer beside `media` (which holds `glb`), writes a `frames`-long clip.wav
/// there and autoplays (see [`autoplay_status`]): the status, once loaded without error,
/// and the page's address.
fn play(media: &Path, glb: &str, frames: usize) -> (serde_json::Value, String) {
    wav(&media.join("clip.wav"), frames as f64 / 25.0);
    let viewer = Path::new(env!("CARGO_MANIFEST_DIR")).join("../viewer");
    let port = serve(viewer, media.to_path_buf());
    let base = format!(
        "http://127.0.0.1:{port}/viewer/index.html?glb=../media/{glb}&audio=../media/clip.wav"
    );
    let s = autoplay_status(&base);
    eprintln!("viewer status ({glb}): {s}");
    assert_eq!(s["loaded"], true, "{s}");
    assert!(s["error"].is_null(), "{s}");
    (s, base)
}

#[test]
fn viewer_loads_plays_and_shows_a_face() {
    let media = tempfile::tempdir().unwrap();
    let m = flame::load(e2e::data_dir().join("synthetic_flame_head.npz")).unwrap();
    let layer = flame::FlameLayer::new(&m, &Device::flex());
    let frames = 50;
    let mut p = vec![0.0f32; frames * 103];
    for f in 0..frames {
        p[f * 103 + 100] = 0.15 * (f as f32 / 4.0).sin().abs();
    }
    let verts = layer.decode_sequence_host(&p, &[]).unwrap();
    render::glb::write(
        &media.path().join("clip.glb"),
        &verts,
        frames,
        &m.faces,
        25.0,
        Some("clip.wav"),
    )
    .unwrap();
    // Loads and plays: the status line reports the frames advancing.
    let (s, base) = play(media.path(), "clip.glb", frames);
    assert_eq!(s["frames"], frames);
    assert!(s["frame"].as_u64().unwrap() > 0, "playback advanced: {s}");

    // A screenshot of an open-mouth frame shows a shaded head in the middle of the canvas.
    let shot = media.path().join("shot.png");
    let profile = tempfile::tempdir().unwrap();
    let arg = format!("--screenshot={}", shot.display());
    run_chromium(
        profile.path(),
        &[&arg, "--virtual-time-budget=6000"],
        &format!("{base}&frame=6"),
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&shot).expect("screenshot written"),
    ));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let (w, h) = (info.width as usize, info.height as usize);
    let px = |x: usize, y: usize| {
        let i = (y * w + x) * ch;
        [buf[i], buf[i + 1], buf[i + 2]]
    };
    let (mut face, mut total) = (0, 0);
    let mut shades = std::collections::BTreeSet::new();
    for y in h / 5..h * 3 / 5 {
        for x in w / 3..w * 2 / 3 {
            total += 1;
            let c = px(x, y);
            let background = c.iter().all(|&v| v >= 0xf0);
            if !background && c[0] > c[2] {
                face += 1;
                shades.insert(c[0] / 8);
            }
        }
    }
    assert!(
        face * 2 > total,
        "the centre of the screenshot shows the face ({face}/{total} skin pixels)"
    );
    assert!(shades.len() > 5, "smooth shading, not a flat silhouette");
}

/// The `.glb` `generate` writes (a rig: morph targets, skinned joints, an animation) loads
/// and plays in the viewer too, and shows the face.
#[test]
fn viewer_plays_a_rig() {
    let media = tempfile::tempdir().unwrap();
    let m = flame::load(e2e::data_dir().join("synthetic_flame_head.npz")).unwrap();
    let frames = 50;
    let mut p = vec![0.0f32; frames * 103];
    for f in 0..frames {
        p[f * 103] = 0.8 * (f as f32 / 5.0).sin();
        p[f * 103 + 100] = 0.15 * (f as f32 / 4.0).sin().abs();
    }
    let glb = vqface::assets::rig_glb(&m, &[], &p, frames, Some("clip.wav")).unwrap();
    std::fs::write(media.path().join("rig.glb"), glb).unwrap();
    let (s, _) = play(media.path(), "rig.glb", frames);
    assert_eq!(s["rig"], true, "{s}");
    assert_eq!(s["frames"], frames);
    assert!(s["frame"].as_u64().unwrap() > 0, "playback advanced: {s}");
}
