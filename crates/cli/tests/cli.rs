//! The `cli` binary end to end: `flame`, `metrics`, and their errors on bad input.

use std::path::Path;
use std::process::Command;

use common::{refused, s};
use flame::npy::NpyArray;

mod common;

/// The synthetic head shipped in data/.
fn synthetic_head() -> flame::FlameModel {
    flame::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_flame_head.npz"))
        .unwrap()
}

/// [`cli`] with its arguments written as one command line (see [`common::line_args`]).
fn cli_line(line: &str, paths: &[&Path]) -> std::process::Output {
    cli(&common::line_args(line, paths))
}

/// [`cli_line`] that must succeed (its stderr is the failure message).
fn cli_ok(line: &str, paths: &[&Path]) -> std::process::Output {
    let o = cli_line(line, paths);
    assert!(
        o.status.success(),
        "{line}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn cli(args: &[&str]) -> std::process::Output {
    common::run(args)
}

/// A binary copied away from its checkout finds the shipped assets through
/// `VQFACE_DATA_DIR`; without them it says where it looked and how to point it elsewhere
/// (it only knew the checkout it was built in, and said to regenerate the head).
#[test]
fn the_shipped_assets_can_live_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data");
    let params = shipped.join("synthetic_flame_head_demo_params.npy");
    let (out, data) = (dir.path().join("v.npy"), dir.path().join("data"));
    let flame = |data: &Path| {
        Command::new(env!("CARGO_BIN_EXE_cli"))
            .args(common::line_args(
                "flame --params {} --out {}",
                &[&params, &out],
            ))
            .env("VQFACE_DATA_DIR", data)
            .output()
            .unwrap()
    };
    let o = flame(&data);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&*data.to_string_lossy()) && err.contains("VQFACE_DATA_DIR"),
        "{err}"
    );
    std::fs::create_dir_all(&data).unwrap();
    let head = "synthetic_flame_head.npz";
    std::fs::copy(shipped.join(head), data.join(head)).unwrap();
    let o = flame(&data);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&*data.to_string_lossy()));
    assert_eq!(NpyArray::read(&out).unwrap().shape[0], 100);
}

#[test]
fn flame_decodes_the_shipped_demo_and_writes_objs() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.npy");
    let mut p = vec![0.0f32; 3 * 103];
    p[103 + 100] = 0.2;
    NpyArray::from_f32(vec![3, 103], p).write(&params).unwrap();
    let out = dir.path().join("v.npy");
    let objs = dir.path().join("obj");
    let o = cli_ok(
        "flame --params {} --out {} --obj-dir {}",
        &[&params, &out, &objs],
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("SYNTHETIC"));
    let v = NpyArray::read(&out).unwrap();
    let model = synthetic_head();
    assert_eq!(v.shape, vec![3, model.n_verts, 3]);
    let v = v.to_f32().unwrap();
    let n = model.n_verts * 3;
    assert!(
        v[..n]
            .iter()
            .zip(&model.v_template)
            .all(|(a, b)| (a - b).abs() < 1e-6)
    );
    assert!(
        v[n..2 * n]
            .iter()
            .zip(&v[..n])
            .any(|(a, b)| (a - b).abs() > 1e-3),
        "jaw frame differs"
    );
    assert_eq!(std::fs::read_dir(&objs).unwrap().count(), 3);
}

#[test]
fn flame_rejects_bad_parameters_with_the_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("wrong.npy");
    NpyArray::from_f32(vec![2, 50], vec![0.0; 100])
        .write(&params)
        .unwrap();
    let out = dir.path().join("v.npy");
    let o = cli_line("flame --params {} --out {}", &[&params, &out]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("wrong.npy") && err.contains("103"),
        "{err}"
    );
    let missing = dir.path().join("missing.npy");
    let o = cli_line("flame --params {} --out {}", &[&missing, &out]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("missing.npy"));
    let mut nan = vec![0.0f32; 103];
    nan[7] = f32::NAN;
    NpyArray::from_f32(vec![1, 103], nan)
        .write(&params)
        .unwrap();
    let o = cli_line("flame --params {} --out {}", &[&params, &out]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("non-finite"), "{err}");
    assert!(!out.exists(), "no output on failure");
    // Values whose blend overflows f32 gave all-NaN vertices and exit 0; no frames gave an
    // empty output.
    let mut huge = vec![0.0f32; 2 * 103];
    huge[103 + 4] = 1e30;
    NpyArray::from_f32(vec![2, 103], huge)
        .write(&params)
        .unwrap();
    refused(
        &["flame", "--params", s(&params), "--out", s(&out)],
        &[
            "wrong.npy",
            "1000000000000000000000000000000",
            "row 1, column 4",
        ],
    );
    NpyArray::from_f32(vec![0, 103], vec![])
        .write(&params)
        .unwrap();
    refused(
        &["flame", "--params", s(&params), "--out", s(&out)],
        &["wrong.npy", "no frames"],
    );
    assert!(!out.exists(), "no output on failure");
}

/// `speech --encoder hubert` without weights named `--speech-weights` (train's flag) where
/// its own is `--weights`; `text ""` encoded an empty sentence.
#[test]
fn misnamed_flags_and_empty_sentences_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.npy");
    let audio = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/synthetic_talking_corpus/audio/MS01_front_angry_level1_026.flac");
    let o = cli(&[
        "speech",
        "--encoder",
        "hubert",
        "--audio",
        s(&audio),
        "--out",
        s(&out),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--weights DIR") && !err.contains("--speech-weights"),
        "{err}"
    );
    for text in ["", "   "] {
        refused(
            &[
                "text",
                "--encoder",
                "learned",
                "--out",
                s(&out),
                "A man.",
                text,
            ],
            &["sentence 2", "empty"],
        );
    }
    assert!(!out.exists());
}

/// `retarget`'s numbers are checked before anything is read or written: a NaN or negative
/// smoothness was silently 0, and `--fps 0` left an empty output folder naming another flag.
#[test]
fn retarget_refuses_bad_numbers_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let none = dir.path().join("none.npy");
    for (flag, value) in [
        ("--smooth", "nan"),
        ("--smooth", "-5"),
        ("--fps", "0"),
        ("--fps", "nan"),
    ] {
        refused(
            &[
                "retarget",
                "--verts",
                s(&none),
                "--targets",
                s(&none),
                "--out",
                s(&out),
                &format!("{flag}={value}"),
            ],
            &[flag],
        );
        assert!(!out.exists(), "{flag} {value}");
    }
}

#[test]
fn metrics_prints_json_and_checks_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let w = |name: &str, shape: Vec<usize>, f: &dyn Fn(usize) -> f32| {
        let n = shape.iter().product();
        let p = dir.path().join(name);
        NpyArray::from_f32(shape, (0..n).map(f).collect())
            .write(&p)
            .unwrap();
        p
    };
    let template = w("t.npy", vec![4, 3], &|_| 0.0);
    let gt = w("gt.npy", vec![5, 4, 3], &|i| (i % 7) as f32 * 1e-3);
    let pred = w("pred.npy", vec![3, 5, 4, 3], &|i| (i % 5) as f32 * 1e-3);
    let lip = dir.path().join("lip.txt");
    std::fs::write(&lip, "0\n1\n").unwrap();
    let upper = dir.path().join("upper.txt");
    std::fs::write(&upper, "2\n3\n").unwrap();
    let args = |pred: &Path, lip: &Path| {
        cli_line(
            "metrics --gt {} --pred {} --template {} --lip {} --upper {} --seed 3",
            &[&gt, pred, &template, lip, &upper],
        )
    };
    let o = args(&pred, &lip);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "mve",
        "lve",
        "fdd_sequence",
        "fdd_pooled",
        "mee",
        "ce",
        "diversity",
    ] {
        assert!(j[k].as_f64().unwrap().is_finite(), "{k}");
    }
    assert!(j["mve"].as_f64().unwrap() > 0.0);
    assert_eq!(j["seed"], 3);
    assert_eq!(j["units"]["lve"], "m^2");

    let single = w("one.npy", vec![5, 4, 3], &|i| (i % 5) as f32 * 1e-3);
    let o = args(&single, &lip);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(j.get("mee").is_none() && j["mve"].as_f64().is_some());

    let bad = w("bad.npy", vec![3, 6, 4, 3], &|_| 0.0);
    let o = args(&bad, &lip);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("bad.npy"), "{err}");
    std::fs::write(&lip, "0\n9\n").unwrap();
    let o = args(&pred, &lip);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("lip.txt") && err.contains("vertex 9"),
        "{err}"
    );
}

#[test]
fn render_writes_frames_side_by_side_and_glb_and_checks_input() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.npy");
    let mut p = vec![0.0f32; 4 * 103];
    for f in 0..4 {
        p[f * 103 + 100] = 0.05 * f as f32;
    }
    NpyArray::from_f32(vec![4, 103], p).write(&params).unwrap();
    let verts = dir.path().join("v.npy");
    assert!(
        cli_line("flame --params {} --out {}", &[&params, &verts])
            .status
            .success()
    );
    let frames = dir.path().join("frames");
    let glb = dir.path().join("v.glb");
    cli_ok(
        "render --verts {} --frames-dir {} --size 64 --glb {}",
        &[&verts, &frames, &glb],
    );
    assert_eq!(std::fs::read_dir(&frames).unwrap().count(), 4);
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
    let sbs = dir.path().join("sbs.png");
    let o = cli(&[
        "render",
        "--verts",
        s(&verts),
        "--compare",
        s(&verts),
        "--labels",
        "GT,A",
        "--size",
        "64",
        "--out",
        s(&sbs),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(&sbs).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert_eq!(width, 128, "two 64-pixel panels");
    // --difference: the two, then a third panel and the colour bar; the still names its frame.
    let diff = dir.path().join("diff.png");
    let flat = dir.path().join("flat.npy");
    let mut p = vec![0.0f32; 4 * 103];
    p.iter_mut().skip(100).step_by(103).for_each(|x| *x = 0.05);
    NpyArray::from_f32(vec![4, 103], p).write(&params).unwrap();
    cli_ok("flame --params {} --out {}", &[&params, &flat]);
    cli_ok(
        "render --verts {} --compare {} --difference --heatmap-frame largest --size 64 --out {}",
        &[&verts, &flat, &diff],
    );
    let png = std::fs::read(&diff).unwrap();
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert_eq!(
        width,
        3 * 64 + 144,
        "two panels, their difference and the colour bar"
    );
    let mp4 = dir.path().join("v.mp4");
    cli_ok("render --verts {} --size 64 --out {}", &[&verts, &mp4]);
    assert!(std::fs::metadata(&mp4).unwrap().len() > 0);

    let short = dir.path().join("short.npy");
    NpyArray::from_f32(vec![1, 5, 3], vec![0.0; 15])
        .write(&short)
        .unwrap();
    let o = cli_line("render --verts {} --out {}", &[&short, &mp4]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("short.npy"), "{err}");
    let o = cli_line(
        "render --verts {} --out {}",
        &[&verts, &dir.path().join("x.gif")],
    );
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(".mp4 or .png"));
}

/// `render` options that would draw a wrong picture, or that nothing would read, are refused
/// by name: a heatmap scale of NaN, zero or infinity drew a picture, labels that do not
/// match the panels were dropped or left panels unlabelled, and a scale without a heatmap or
/// audio without an MP4 or .glb were taken and not used.
#[test]
fn render_refuses_options_it_would_misdraw_or_not_use() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = synthetic_head();
    let seq = d.join("seq.npy");
    NpyArray::from_f32(vec![2, model.n_verts, 3], model.v_template.repeat(2))
        .write(&seq)
        .unwrap();
    let (v, png) = (s(&seq), d.join("f.png"));
    let png = s(&png);
    for (extra, want) in [
        (
            vec!["--heatmap-gt", v, "--heatmap-max-mm=nan"],
            "--heatmap-max-mm",
        ),
        (
            vec!["--heatmap-gt", v, "--heatmap-max-mm", "0"],
            "--heatmap-max-mm",
        ),
        (
            vec!["--heatmap-gt", v, "--heatmap-max-mm=-5"],
            "--heatmap-max-mm",
        ),
        (
            vec!["--heatmap-gt", v, "--heatmap-max-mm", "inf"],
            "--heatmap-max-mm",
        ),
        (vec!["--heatmap-max-mm", "5"], "--heatmap-gt"),
        (vec!["--difference"], "exactly one --compare"),
        (
            vec!["--difference", "--compare", v, "--heatmap-gt", v],
            "exactly one --compare",
        ),
        (vec!["--heatmap-frame", "largest"], "--heatmap-frame"),
        (
            vec!["--compare", v, "--compare", v, "--labels", "a,b"],
            "2 labels for 3 panels",
        ),
        (
            vec!["--compare", v, "--labels", "a,b,c"],
            "3 labels for 2 panels",
        ),
        (vec!["--audio", v], "--audio"),
        (vec!["--distance=nan"], "--distance"),
        (vec!["--distance", "0"], "--distance"),
        (vec!["--yaw=nan"], "--yaw"),
        (vec!["--yaw", "1e300"], "--yaw"),
    ] {
        let mut args = vec!["render", "--verts", v, "--out", png];
        args.extend(&extra);
        refused(&args, &[want]);
    }
    assert!(!d.join("f.png").exists());
}

/// An error is printed as one line, each cause once: a missing file's "No such file or
/// directory" was printed twice (in the message, then again under "Caused by"), and a
/// context's cause was on lines of its own.
#[test]
fn an_error_is_one_line_with_each_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.npy");
    for line in [
        "flame --params {} --out {}",
        "metrics --gt {} --pred {} --template {} --lip {} --upper {}",
    ] {
        let n = line.matches("{}").count();
        let o = cli_line(line, &vec![missing.as_path(); n]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
        assert!(!err.contains("Caused by"), "{err}");
        // The error is the last line, whole (a note such as "model: …" may come before it).
        let last = err.trim_end().lines().last().unwrap_or_default();
        assert!(
            last.starts_with("Error: ") && last.contains("missing.npy: No such file"),
            "{err}"
        );
    }
}

#[test]
fn text_writes_embeddings_for_every_encoder() {
    let dir = tempfile::tempdir().unwrap();
    let clip_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../text/tests/fixtures/clip_tiny");
    for (enc, extra, dim) in [
        ("clip", Some(clip_dir.to_str().unwrap()), 16),
        ("minilm", None, 384),
        ("learned", None, 64),
    ] {
        let out = dir.path().join(format!("{enc}.npy"));
        let mut args = vec!["text", "--encoder", enc, "--out", s(&out)];
        if let Some(w) = extra {
            args.extend(["--weights", w]);
        }
        args.extend(["A woman feels furious.", "An impassive man."]);
        let o = cli(&args);
        assert!(
            o.status.success(),
            "{enc}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(NpyArray::read(&out).unwrap().shape, vec![2, dim], "{enc}");
    }
    let o = cli_line(
        "text --encoder clip --out {} hi",
        &[&dir.path().join("x.npy")],
    );
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--weights"));
    // A pretrained encoder has its own width: `--dim` was taken and the 384-wide MiniLM
    // embeddings written.
    refused(
        &common::line_args(
            "text --encoder minilm --dim 32 --out {} hi",
            &[&dir.path().join("m.npy")],
        ),
        &["--dim", "learned"],
    );
    assert!(!dir.path().join("m.npy").exists());
}

#[test]
fn sizes_and_counts_out_of_range_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Zero-frame sequences for `metrics` (once a chunk size of 0).
    let model = synthetic_head();
    let v = model.n_verts;
    let empty = d.join("empty.npy");
    NpyArray::from_f32(vec![0, v, 3], vec![])
        .write(&empty)
        .unwrap();
    let template = d.join("template.npy");
    NpyArray::from_f32(vec![v, 3], model.v_template.clone())
        .write(&template)
        .unwrap();
    let stem = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_flame_head");
    let lips = format!("{}_lips.txt", stem.display());
    let upper = format!("{}_upper_face.txt", stem.display());
    refused(
        &[
            "metrics",
            "--gt",
            s(&empty),
            "--pred",
            s(&empty),
            "--template",
            s(&template),
            "--lip",
            &lips,
            "--upper",
            &upper,
        ],
        &["empty.npy", "no frames"],
    );
    // `render --size 0` (once a panic) and `--size 200000` (once terabytes), `--fps 0`.
    let seq = d.join("seq.npy");
    NpyArray::from_f32(vec![1, v, 3], model.v_template.clone())
        .write(&seq)
        .unwrap();
    let png = d.join("f.png");
    for size in ["0", "200000"] {
        refused(
            &[
                "render",
                "--verts",
                s(&seq),
                "--out",
                s(&png),
                "--size",
                size,
            ],
            &["--size", "4096"],
        );
    }
    refused(
        &[
            "render",
            "--verts",
            s(&seq),
            "--glb",
            s(&d.join("x.glb")),
            "--fps",
            "0",
        ],
        &["--fps", "240"],
    );
    // `text --encoder learned --dim 0` (once a burn shape panic).
    refused(
        &[
            "text",
            "--encoder",
            "learned",
            "--dim",
            "0",
            "--out",
            s(&d.join("t.npy")),
            "a b",
        ],
        &["--dim 0"],
    );
    // `speech --fps 0` (once a (0, 320) array) and `--fps 4000000000` (once terabytes).
    let wav = d.join("a.wav");
    speech::audio::write_wav(&wav, &vec![0.1; 16_000], 16_000).unwrap();
    for fps in ["0", "4000000000"] {
        refused(
            &[
                "speech",
                "--encoder",
                "logmel",
                "--audio",
                s(&wav),
                "--out",
                s(&d.join("f.npy")),
                "--fps",
                fps,
            ],
            &["--fps", "1000"],
        );
    }
    // A NaN or oversized shape for `flame` names the file.
    let params = d.join("p.npy");
    NpyArray::from_f32(vec![2, 103], vec![0.0; 206])
        .write(&params)
        .unwrap();
    for (name, shape, want) in [
        ("nan_shape.npy", vec![0.0, f32::NAN, 0.0], "non-finite"),
        ("big_shape.npy", vec![0.0; 5000], "5000 shape components"),
    ] {
        let path = d.join(name);
        NpyArray::from_f32(vec![shape.len()], shape)
            .write(&path)
            .unwrap();
        refused(
            &[
                "flame",
                "--params",
                s(&params),
                "--shape",
                s(&path),
                "--out",
                s(&d.join("v.npy")),
            ],
            &[name, want],
        );
    }
}

#[test]
fn misnamed_baselines_and_representations_are_refused_before_any_data_is_loaded() {
    let runs = tempfile::tempdir().unwrap();
    common::refused_usage(
        &[
            "train",
            "--model",
            "talkshow",
            "--runs",
            s(runs.path()),
            "--quiet",
        ],
        &["vqface, faceformer, codetalker"],
    );
    // FaceFormer needs a vqface run to train beside.
    refused(
        &[
            "train",
            "--model",
            "faceformer",
            "--runs",
            s(runs.path()),
            "--quiet",
        ],
        &[s(runs.path())],
    );
    common::refused_usage(
        &[
            "train",
            "--model",
            "faceformer",
            "--space",
            "mesh",
            "--beside",
            s(runs.path()),
        ],
        &["--space", "vertices", "params"],
    );
    // So are a stage, a variant and a representation set that do not exist.
    for (flag, value, want) in [
        ("--stage", "3", "1, 2 or both"),
        ("--variant", "no-text", "full, no-st, no-qtop or no-st-qtop"),
    ] {
        common::refused_usage(
            &["train", "--runs", s(runs.path()), flag, value],
            &[flag, want],
        );
    }
    common::refused_usage(
        &[
            "eval",
            "--table1",
            "--baselines",
            "--baseline-space",
            "mesh",
        ],
        &[
            "--baseline-space",
            "reference (alias vertices), params or both",
        ],
    );
    // ProbTalk3D works on parameters; params53 is only its.
    for (model, space, want) in [
        ("probtalk3d", "vertices", "FLAME parameters"),
        ("codetalker", "params53", "ProbTalk3D's representation"),
    ] {
        refused(
            &[
                "train",
                "--model",
                model,
                "--space",
                space,
                "--beside",
                s(runs.path()),
            ],
            &[want],
        );
    }
}

/// A flag that the chosen way of training does not read is refused, naming it, before
/// anything is trained or written: each was taken and silently ignored (a baseline trains
/// its preset's recipe on the run's data; a resumed run and a `--config` run keep their
/// recorded configuration; `--beside` and `--space` are a baseline's).
#[test]
fn flags_a_training_mode_does_not_read_are_refused_not_ignored() {
    let runs = tempfile::tempdir().unwrap();
    let r = s(runs.path());
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_run.json");
    let c = s(&cfg);
    for (line, want) in [
        (vec!["--model", "faceformer", "--epochs", "3"], "--epochs"),
        (vec!["--model", "codetalker", "--stage", "1"], "--stage"),
        (
            vec!["--model", "probtalk3d", "--speech", "logmel"],
            "--speech",
        ),
        (vec!["--model", "facediffuser", "--corpus", r], "--corpus"),
        (vec!["--beside", r], "--beside"),
        (vec!["--space", "params"], "--space"),
        (vec!["--resume", r, "--preset", "paper"], "--preset"),
        (vec!["--resume", r, "--variant", "no-st"], "--variant"),
        (vec!["--resume", r, "--config", c], "--config"),
        (vec!["--config", c, "--text", "hashed"], "--text"),
        (vec!["--config", c, "--window", "64"], "--window"),
    ] {
        let mut args = vec!["train", "--runs", r, "--quiet"];
        args.extend(&line);
        refused(&args, &[want, "not read"]);
    }
    // An unknown model is named before its flags are.
    let line = "train --runs {} --model talkshow --epochs 3";
    common::refused_usage(
        &common::line_args(line, &[runs.path()]),
        &["--model", "\"talkshow\": one of vqface, faceformer"],
    );
    // Weights that an encoder choice would not load: logmel and hashed have none, and
    // `auto` given a folder without the model fell back to them.
    let empty = tempfile::tempdir().unwrap();
    let e = s(empty.path());
    for (line, want) in [
        (
            vec!["--speech", "logmel", "--speech-weights", e],
            "not read",
        ),
        (vec!["--text", "hashed", "--text-weights", e], "not read"),
        (vec!["--speech-weights", e], "no Whisper model"),
        (vec!["--text-weights", e], "no MiniLM model"),
    ] {
        let mut args = vec!["train", "--runs", r, "--quiet"];
        args.extend(&line);
        refused(&args, &[want, e]);
    }
    let wav = empty.path().join("a.wav");
    speech::audio::write_wav(&wav, &vec![0.1; 16_000], 16_000).unwrap();
    let out = empty.path().join("f.npy");
    let line = "speech --encoder logmel --weights {} --audio {} --out {}";
    refused(
        &common::line_args(line, &[empty.path(), &wav, &out]),
        &["--weights", "not read"],
    );
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(runs.path()).unwrap().count(), 0);
}

#[test]
fn training_runs_are_confined_locked_and_never_resumed_backwards() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    for name in ["../../x", "a/b", ".hidden", ""] {
        refused(
            &[
                "train",
                "--runs",
                s(&runs),
                "--name",
                name,
                "--preset",
                "tiny",
                "--quiet",
            ],
            &["--name", "one folder under --runs"],
        );
    }
    assert!(!dir.path().join("x").exists());
    refused(
        &["train", "--runs", s(&runs), "--epochs", "0", "--quiet"],
        &["--epochs", "at least one epoch"],
    );
    // A run directory held by a live process is refused, naming the pid …
    let run = runs.join("held");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("lock"), format!("{}\n", std::process::id())).unwrap();
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_run.json");
    std::fs::copy(&cfg, run.join("run.json")).unwrap();
    refused(
        &["train", "--resume", s(&run), "--quiet"],
        &[
            "in use by another training process",
            &std::process::id().to_string(),
        ],
    );
    // … and resuming with fewer epochs than a stage has done is refused, not ignored.
    let done = runs.join("done");
    std::fs::create_dir_all(done.join("stage1")).unwrap();
    std::fs::write(done.join("stage1/state.json"), r#"{"epoch": 30}"#).unwrap();
    std::fs::copy(&cfg, done.join("run.json")).unwrap();
    refused(
        &["train", "--resume", s(&done), "--epochs", "5", "--quiet"],
        &["already trained 30 epochs", "--epochs 5"],
    );
}

/// A finished run is never trained over without `--overwrite` (it was retrained from scratch
/// and replaced), a symbolic link under --runs is not written through, and a run that fails
/// before training (`--max-clips 0`, a configuration whose corpus is missing) leaves no folder.
#[test]
fn runs_are_never_overwritten_written_through_links_or_left_half_made() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_run.json");
    let done = runs.join("trav");
    std::fs::create_dir_all(&done).unwrap();
    std::fs::copy(&cfg, done.join("run.json")).unwrap();
    let before = std::fs::read(done.join("run.json")).unwrap();
    let tiny = [
        "--preset", "tiny", "--speech", "logmel", "--text", "hashed", "--quiet",
    ];
    let train = |name: &str, extra: &[&str]| {
        let mut a = vec!["train", "--runs", s(&runs), "--name", name];
        a.extend_from_slice(&tiny);
        a.extend_from_slice(extra);
        a.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    };
    let args = train("trav", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(&args, &["trav", "already a run", "--resume", "--overwrite"]);
    assert_eq!(std::fs::read(done.join("run.json")).unwrap(), before);
    // A link to a folder elsewhere is refused, and nothing is written there.
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::os::unix::fs::symlink(&elsewhere, runs.join("link")).unwrap();
    let args = train("link", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(&args, &["link", "symbolic link"]);
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);
    // Failing before training leaves no run folder behind.
    let args = train("empty", &["--max-clips", "0"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = cli(&args);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!runs.join("empty").exists());
    let o = cli(&[
        "train",
        "--config",
        s(&cfg),
        "--runs",
        s(&runs),
        "--name",
        "badcfg",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("does-not-exist"), "{err}");
    assert!(!runs.join("badcfg").exists());
}

/// A kill between an epoch's weights and its state.json (the checkpoint's commit point) is
/// resumed exactly: the weights of the uncommitted epoch were written in place before, so
/// the resumed run trained that epoch twice and every checkpoint differed from an
/// uninterrupted run's (one kill-and-resume run in nine). Both sides of the commit are tried.
#[test]
fn a_kill_inside_a_checkpoint_is_resumed_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    let train = |name: &str, failpoint: Option<&str>| {
        let mut c = common::tiny_training(&dir.path().join("cache"), &runs, name, 3);
        if let Some(f) = failpoint {
            c.env("VQFACE_FAILPOINT", f);
        }
        c.output().unwrap()
    };
    let whole = train("whole", None);
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    let want = common::run_digest(&runs.join("whole"));
    for (name, point) in [
        ("before", "checkpoint-before-commit@2"),
        ("after", "checkpoint-after-commit@2"),
    ] {
        let killed = train(name, Some(point));
        assert_eq!(killed.status.code(), Some(86), "{point}");
        let run = runs.join(name);
        let o = cli(&["train", "--resume", s(&run), "--quiet"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let diff = common::first_difference(&want, &common::run_digest(&run));
        assert_eq!(diff, None, "{point}: differs from the uninterrupted run");
        let left: Vec<_> = std::fs::read_dir(run.join("stage1"))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".e"))
            .collect();
        assert!(left.is_empty(), "{point}: pending files left: {left:?}");
    }
}

/// `corpus stats` opens every clip's arrays (a missing one is reported, not counted), and
/// `train` refuses a clip whose audio does not match its face frames, naming it.
#[test]
fn corpus_faults_are_reported_by_stats_and_refused_by_train() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus");
    let dir = tempfile::tempdir().unwrap();
    let c = dir.path().join("c");
    testkit::copy_dir(&data, &c);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(c.join("index.json")).unwrap()).unwrap();
    let clips = index["clips"].as_array().unwrap();
    let name = |i: usize| clips[i]["name"].as_str().unwrap().to_string();
    let frames = |i: usize| clips[i]["frames"].as_u64().unwrap();
    // A clip's face arrays gone.
    let gone = name(3);
    std::fs::remove_file(c.join("clips").join(format!("{gone}.npz"))).unwrap();
    let o = cli_line("corpus stats {}", &[&c]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains("unreadable face") && out.contains(&gone),
        "{out}"
    );
    let line = out.lines().find(|l| l.contains("unreadable face")).unwrap();
    assert_eq!(
        line.matches(&format!("{gone}.npz")).count(),
        1,
        "the path is printed once: {line}"
    );
    assert!(
        out.contains(&format!("faces: {}/{}", clips.len() - 1, clips.len())),
        "{out}"
    );
    // Restore it, then give clip 0 the (longer) audio of another clip.
    std::fs::copy(
        data.join("clips").join(format!("{gone}.npz")),
        c.join("clips").join(format!("{gone}.npz")),
    )
    .unwrap();
    let longer = (1..clips.len())
        .find(|&i| frames(i) >= frames(0) + 25)
        .expect("a clip 1 s longer");
    std::fs::copy(
        c.join("audio").join(format!("{}.flac", name(longer))),
        c.join("audio").join(format!("{}.flac", name(0))),
    )
    .unwrap();
    let runs = dir.path().join("runs");
    let o = Command::new(env!("CARGO_BIN_EXE_cli"))
        .args([
            "train",
            "--corpus",
            s(&c),
            "--preset",
            "tiny",
            "--speech",
            "logmel",
            "--text",
            "hashed",
            "--runs",
            s(&runs),
            "--quiet",
        ])
        .env("VQFACE_CACHE_DIR", dir.path().join("features"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("{}.flac", name(0))) && err.contains("samples per frame"),
        "{err}"
    );
    // The refused run left no folder behind.
    assert!(
        !runs.exists() || std::fs::read_dir(&runs).unwrap().count() == 0,
        "a failed run left a folder"
    );
}

/// An MP4 render whose audio ffmpeg cannot read names the audio and says what ffmpeg said
/// (it used to say only "ffmpeg stopped reading frames: Broken pipe").
#[test]
fn a_video_with_unreadable_audio_names_the_audio() {
    let dir = tempfile::tempdir().unwrap();
    let m = synthetic_head();
    let frames = 200;
    let verts: Vec<f32> = m
        .v_template
        .iter()
        .copied()
        .cycle()
        .take(frames * m.v_template.len())
        .collect();
    let vpath = dir.path().join("v.npy");
    NpyArray::from_f32(vec![frames, m.n_verts, 3], verts)
        .write(&vpath)
        .unwrap();
    let bad = dir.path().join("speech.wav");
    std::fs::write(&bad, b"this is not audio at all").unwrap();
    let out = dir.path().join("x.mp4");
    let o = cli_line(
        "render --verts {} --audio {} --out {}",
        &[&vpath, &bad, &out],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("speech.wav"), "{err}");
    assert!(!out.exists());
}

/// An MP4 whose `esds` atom lacks its ES descriptor makes symphonia 0.5 unwrap a `None`
/// (found by `crates/fuzz`). `audio::load` catches that panic and names the file; the
/// default panic hook still printed "thread … panicked at …esds.rs" and a backtrace first,
/// which reads as a crash. The message must be the error alone.
#[test]
fn a_decoder_panic_is_reported_as_an_error_without_a_panic_message() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../speech/tests/fixtures/tone.m4a");
    let mut bytes = std::fs::read(fixture).unwrap();
    let at = bytes.windows(4).position(|w| w == b"esds").unwrap();
    // version and flags (4 bytes), then the ES descriptor's tag 0x03: made an unknown tag,
    // which symphonia skips, leaving no descriptor.
    assert_eq!(bytes[at + 8], 0x03);
    bytes[at + 8] = 0x7f;
    let d = tempfile::tempdir().unwrap();
    let bad = d.path().join("no_descriptor.m4a");
    std::fs::write(&bad, &bytes).unwrap();
    let out = d.path().join("f.npy");
    refused(
        &[
            "speech",
            "--encoder",
            "logmel",
            "--audio",
            s(&bad),
            "--out",
            s(&out),
        ],
        &["no_descriptor.m4a", "malformed file"],
    );
}
