//! The renderer on the synthetic head: silhouettes, the jaw, MP4 output, glTF export.

use burn::tensor::Device;
use render::{Camera, Image, MeshRenderer, colormap, glb, video};

fn head() -> flame::FlameModel {
    flame::synthetic::generate(0).model
}

fn is_bg(p: [u8; 3]) -> bool {
    p == [255, 255, 255]
}

/// A square camera of `size` pixels centred on `template`, otherwise the default.
fn square_camera(size: usize, template: &[f32]) -> Camera {
    Camera {
        width: size,
        height: size,
        ..Camera::default()
    }
    .centred_on(template)
}

#[test]
fn silhouette_matches_the_projected_vertices() {
    let m = head();
    let r = MeshRenderer::new(&m.faces, m.n_verts).unwrap();
    for yaw in [0.0f32, 0.8] {
        let cam = Camera {
            width: 200,
            height: 200,
            yaw,
            ..Camera::default()
        }
        .centred_on(&m.v_template);
        let img = r.render(&m.v_template, None, &cam).unwrap();
        let mut near = vec![false; 200 * 200];
        for p in m.v_template.chunks_exact(3) {
            let [x, y] = cam.project([p[0], p[1], p[2]]);
            assert!(
                x > 0.0 && y > 0.0 && x < 200.0 && y < 200.0,
                "head fits the frame"
            );
            let (xi, yi) = (x as i64, y as i64);
            let mut hit = false;
            for dy in -3..=3i64 {
                for dx in -3..=3i64 {
                    let (u, v) = (xi + dx, yi + dy);
                    if (0..200).contains(&u) && (0..200).contains(&v) {
                        near[(v * 200 + u) as usize] = true;
                        if dx.abs() <= 1 && dy.abs() <= 1 && !is_bg(img.get(u as usize, v as usize))
                        {
                            hit = true;
                        }
                    }
                }
            }
            assert!(
                hit,
                "a vertex projects onto background at ({x}, {y}), yaw {yaw}"
            );
        }
        let stray = (0..200 * 200)
            .filter(|&i| !near[i] && !is_bg(img.get(i % 200, i / 200)))
            .count();
        assert_eq!(stray, 0, "shaded pixels away from every vertex");
        let covered = (0..200 * 200)
            .filter(|&i| !is_bg(img.get(i % 200, i / 200)))
            .count();
        assert!(covered > 200 * 200 / 10);
    }
}

#[test]
fn jaw_open_changes_only_the_mouth_region() {
    let m = head();
    let layer = flame::FlameLayer::new(&m, &Device::flex());
    let mut p = vec![0.0f32; 2 * 103];
    p[103 + 100] = 0.25;
    let v = layer.decode_sequence_host(&p, &[]).unwrap();
    let n = m.n_verts * 3;
    let r = MeshRenderer::new(&m.faces, m.n_verts).unwrap();
    let cam = square_camera(240, &m.v_template);
    let closed = r.render(&v[..n], None, &cam).unwrap();
    let open = r.render(&v[n..], None, &cam).unwrap();
    if let Ok(dir) = std::env::var("VQFACE_RENDER_DEBUG") {
        Image::side_by_side(&[closed.clone(), open.clone()], &["closed", "open"])
            .save_png(&std::path::Path::new(&dir).join("jaw.png"))
            .unwrap();
    }
    // The region the jaw can reach: vertices that move, and their neighbours (whose normals
    // change), projected open and closed.
    let moved: Vec<bool> = (0..m.n_verts)
        .map(|i| (0..3).any(|k| (v[i * 3 + k] - v[n + i * 3 + k]).abs() > 1e-5))
        .collect();
    let mut reach = moved.clone();
    for f in &m.faces {
        if f.iter().any(|&i| moved[i as usize]) {
            for &i in f {
                reach[i as usize] = true;
            }
        }
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for i in 0..m.n_verts {
        if reach[i] {
            for frame in [&v[..n], &v[n..]] {
                let [x, y] = cam.project([frame[i * 3], frame[i * 3 + 1], frame[i * 3 + 2]]);
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    let mouth = cam.project([0.0, -0.045, 0.1]);
    let mut changed = 0;
    let mut changed_near_mouth = 0;
    for y in 0..240 {
        for x in 0..240 {
            let (a, b) = (closed.get(x, y), open.get(x, y));
            let diff: i32 = (0..3).map(|k| (a[k] as i32 - b[k] as i32).abs()).sum();
            // Sub-micrometre motion far away may flip a colour level; look for visible change.
            if diff > 6 {
                changed += 1;
                let (xf, yf) = (x as f32, y as f32);
                assert!(
                    xf >= x0 - 4.0 && xf <= x1 + 4.0 && yf >= y0 - 4.0 && yf <= y1 + 4.0,
                    "pixel ({x}, {y}) changed outside the jaw's reach"
                );
                if (xf - mouth[0]).abs() < 20.0 && (yf - mouth[1]).abs() < 20.0 {
                    changed_near_mouth += 1;
                }
            }
        }
    }
    assert!(
        changed_near_mouth > 100,
        "the mouth opens ({changed_near_mouth} pixels)"
    );
    assert!(changed > changed_near_mouth);
}

fn wav(path: &std::path::Path, seconds: f64) {
    let n = (seconds * 16000.0) as usize;
    let tone: Vec<f32> = (0..n)
        .map(|i| 0.183 * (i as f64 / 16000.0 * 220.0 * std::f64::consts::TAU).sin() as f32)
        .collect();
    audio::write_wav(path, &tone, 16000).unwrap();
}

fn ffprobe(path: &std::path::Path, stream: &str, entries: &str) -> String {
    let o = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            stream,
            "-count_frames",
            "-show_entries",
            entries,
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .output()
        .expect("ffprobe (installed with ffmpeg by tools/setup.sh)");
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

#[test]
fn mp4_has_every_frame_and_the_audio() {
    assert!(
        video::ffmpeg_available(),
        "ffmpeg is required (tools/setup.sh installs it)"
    );
    let dir = tempfile::tempdir().unwrap();
    let audio = dir.path().join("a.wav");
    wav(&audio, 1.2);
    let out = dir.path().join("v.mp4");
    let m = head();
    let r = MeshRenderer::new(&m.faces, m.n_verts).unwrap();
    let cam = square_camera(96, &m.v_template);
    let frame = r.render(&m.v_template, None, &cam).unwrap();
    let mut w = video::VideoWriter::create(&out, 96, 96, 25.0, 30, Some(&audio)).unwrap();
    for _ in 0..30 {
        w.push(&frame).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(ffprobe(&out, "v:0", "stream=nb_read_frames"), "30");
    let dur: f64 = ffprobe(&out, "a:0", "stream=duration").parse().unwrap();
    assert!((dur - 1.2).abs() < 0.06, "audio lasts {dur} s");
    // Odd sizes are refused before ffmpeg starts.
    let e = video::VideoWriter::create(&out, 95, 96, 25.0, 1, None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("even"), "{e}");
}

#[test]
fn write_video_pads_odd_frames_and_writes_every_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("odd.mp4");
    // 37 frames: two full chunks of 16 and one of 5, each 17 × 9 (padded to 18 × 10).
    let asked = std::cell::RefCell::new(Vec::new());
    let draw = |r: std::ops::Range<usize>| -> Result<Vec<render::Image>, render::RenderError> {
        asked.borrow_mut().push(r.clone());
        Ok(r.map(|f| render::Image::new(17, 9, [f as u8 * 6, 0, 0]))
            .collect())
    };
    let mut written = 0;
    video::write_video(&out, 25.0, 37, None, &draw, &mut || written += 1).unwrap();
    assert_eq!(written, 37);
    assert_eq!(*asked.borrow(), vec![0..16, 16..32, 32..37]);
    assert_eq!(ffprobe(&out, "v:0", "stream=nb_read_frames"), "37");
    assert_eq!(ffprobe(&out, "v:0", "stream=width,height"), "18,10");
    let none = video::write_video(
        &dir.path().join("none.mp4"),
        25.0,
        0,
        None,
        &draw,
        &mut || (),
    );
    assert!(none.unwrap_err().to_string().contains("no frames"));
}

#[test]
fn glb_is_valid_gltf_with_one_morph_target_per_frame() {
    let m = head();
    let frames = 3;
    let mut verts = Vec::new();
    for f in 0..frames {
        verts.extend(
            m.v_template
                .iter()
                .enumerate()
                .map(|(i, x)| if i % 3 == 1 { x + f as f32 * 0.001 } else { *x }),
        );
    }
    let b = glb::encode(&verts, frames, &m.faces, 25.0, Some("a.wav")).unwrap();
    assert_eq!(&b[..4], b"glTF");
    assert_eq!(
        u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
        b.len()
    );
    let jl = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    assert_eq!(&b[16..20], b"JSON");
    let j: serde_json::Value = serde_json::from_slice(&b[20..20 + jl]).unwrap();
    let prim = &j["meshes"][0]["primitives"][0];
    assert_eq!(prim["targets"].as_array().unwrap().len(), frames);
    assert_eq!(j["accessors"][0]["count"], m.n_verts);
    assert_eq!(j["accessors"][1]["count"], m.faces.len() * 3);
    assert_eq!(j["extras"]["vqface"]["fps"], 25.0);
    // Frame 2's delta is +2 mm in y everywhere.
    let acc = &j["accessors"][4];
    assert!((acc["max"][1].as_f64().unwrap() - 0.002).abs() < 1e-6);
    let bin_len = u32::from_le_bytes(b[20 + jl..24 + jl].try_into().unwrap()) as usize;
    assert_eq!(&b[24 + jl..28 + jl], b"BIN\0");
    assert_eq!(
        bin_len,
        j["buffers"][0]["byteLength"].as_u64().unwrap() as usize
    );
}

#[test]
fn heatmap_colours_and_colour_bar() {
    let low = colormap::heat(0.0);
    let high = colormap::heat(1.0);
    assert!(
        low[2] > low[0] && high[0] > high[2],
        "blue for small errors, red for large"
    );
    let e = colormap::vertex_errors(
        &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
        &[0.0, 0.0, 0.003, 1.0, 1.0, 1.0],
    );
    assert!((e[0] - 0.003).abs() < 1e-7 && e[1] == 0.0);
    let img = Image::new(64, 100, [255, 255, 255]);
    let bar = colormap::with_colorbar(&img, 0.004);
    assert_eq!((bar.width, bar.height), (184, 100));
    assert_ne!(bar.get(64 + 20, 35), [255, 255, 255]);
}
