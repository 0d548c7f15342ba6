//! The whole tool on a subset of the shipped synthetic corpus with the tiny preset:
//! `train` (both stages), `--resume`, `eval --table1`, `generate`.

use std::path::Path;

use common::s;
use flame::npy::NpyArray;

mod common;
mod studies;

/// [`cli`] with its arguments written as one command line (see [`common::line_args`]).
fn cli_line(line: &str, paths: &[&Path]) -> std::process::Output {
    cli(&common::line_args(line, paths))
}

fn cli(args: &[&str]) -> std::process::Output {
    let o = common::run(args);
    assert!(
        o.status.success(),
        "cli {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// `cli generate` on a clip of `per_clip.json` (its audio, sentence, subject and seed) with
/// `extra` arguments, into `out`; the parameters it wrote.
fn regenerate(run: &Path, clip: &serde_json::Value, extra: &[&str], out: &Path) -> NpyArray {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus");
    let audio = corpus.join(format!("audio/{}.flac", clip["clip"].as_str().unwrap()));
    let seed = clip["seed"].as_u64().unwrap().to_string();
    let text = clip["text"].as_str().unwrap();
    let subject = clip["subject"].as_str().unwrap();
    let mut args = vec![
        "generate",
        "--run",
        s(run),
        "--audio",
        s(&audio),
        "--text",
        text,
    ];
    args.extend(["--subject", subject, "--seed", &seed, "--out", s(out)]);
    args.extend(extra);
    cli(&args);
    NpyArray::read(out.join("params.npy")).unwrap()
}

/// The JSON chunk of a binary glTF, after checking the container.
fn glb_json(path: &Path) -> serde_json::Value {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..4], b"glTF");
    assert_eq!(u32::from_le_bytes(b[4..8].try_into().unwrap()), 2);
    assert_eq!(
        u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
        b.len()
    );
    let len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    assert_eq!(&b[16..20], b"JSON");
    serde_json::from_slice(&b[20..20 + len]).unwrap()
}

/// The samples `eval --save-samples` wrote for clip `name` under `RUN/eval_samples/MODEL/`.
fn eval_sample(run: &Path, model: &str, name: &str) -> NpyArray {
    let path = run
        .join("eval_samples")
        .join(model)
        .join(format!("{name}.npy"));
    NpyArray::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn train_resume_eval_generate_on_the_synthetic_corpus() {
    let runs = tempfile::tempdir().unwrap();
    let r = runs.path();
    cli_line(
        "train --preset tiny --max-clips 40 --epochs 1 --text-variants 3 --runs {} --name t --quiet",
        &[r],
    );
    let run = r.join("t");
    let cfg = json(&run.join("run.json"));
    assert_eq!(cfg["synthetic"], true);
    assert_eq!(cfg["preset"], "tiny");
    assert_eq!(cfg["text_variants"], 3);
    // Three sentences drawn per clip were embedded (once each, in the run's cache).
    let cache = json(&run.join("text_cache.json"));
    assert!(
        cache["entries"].as_object().unwrap().len() > 40,
        "one sentence per clip only"
    );
    for f in [
        "stage1/best.bpk",
        "stage1/last.bpk",
        "stage1/state.json",
        "stage1/log.csv",
        "stage1/loss.png",
        "stage2/last.bpk",
        "stage2/state.json",
        "stage2/loss.png",
    ] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    assert_eq!(json(&run.join("stage1/state.json"))["epoch"], 1);

    // --resume continues the same run for one more epoch of each stage.
    cli_line("train --resume {} --epochs 2 --quiet", &[&run]);
    assert_eq!(json(&run.join("stage1/state.json"))["epoch"], 2);
    assert_eq!(json(&run.join("stage2/state.json"))["epoch"], 2);
    let log = std::fs::read_to_string(run.join("stage2/log.csv")).unwrap();
    assert_eq!(log.lines().filter(|l| l.starts_with("epoch,")).count(), 2);

    let o = cli_line(
        "eval --table1 --run {} --samples 3 --save-samples --quiet",
        &[&run],
    );
    let table = String::from_utf8_lossy(&o.stdout);
    for col in ["MVE", "LVE", "FDD", "MEE", "CE", "Diversity"] {
        assert!(table.contains(col), "{table}");
    }
    let rows = json(&run.join("table1.json"));
    let rows = rows.as_array().unwrap();
    let ours = rows
        .iter()
        .find(|r| r["model"] == "vqface, full")
        .expect("measured row");
    assert!(ours["source"].as_str().unwrap().contains("SYNTHETIC"));
    for k in ["mve", "lve", "fdd", "mee", "ce", "diversity"] {
        let v = ours[k].as_f64().unwrap_or_else(|| panic!("{k} missing"));
        assert!(v.is_finite() && v >= 0.0, "{k} = {v}");
    }
    assert!(
        ours["diversity"].as_f64().unwrap() > 0.0,
        "sampled codes give diverse outputs"
    );
    // Every measured row names the split, what is held out, the clip and sample counts.
    let source = ours["source"].as_str().unwrap();
    assert!(
        source.contains("sentence split") && source.contains("unseen sentences"),
        "{source}"
    );
    assert!(source.contains("3 samples each"), "{source}");

    // per_clip.json: one entry per evaluated clip; the table's row is what they add up to.
    let per_clip = json(&run.join("per_clip.json"));
    let per_clip = per_clip.as_array().unwrap();
    let test: Vec<&serde_json::Value> = per_clip.iter().filter(|c| c["part"] == "test").collect();
    assert!(!test.is_empty());
    assert!(
        source.contains(&format!("({} clips,", test.len())),
        "{source}"
    );
    let f = |c: &serde_json::Value, k: &str| c[k].as_f64().unwrap_or_else(|| panic!("{k}: {c}"));
    let frames: f64 = test.iter().map(|c| f(c, "frames")).sum();
    let by_frames = |k: &str| test.iter().map(|c| f(c, k) * f(c, "frames")).sum::<f64>() / frames;
    let by_clip = |k: &str| test.iter().map(|c| f(c, k)).sum::<f64>() / test.len() as f64;
    for (k, v) in [
        ("mve", by_frames("mve")),
        ("lve", by_frames("lve")),
        ("mee", by_frames("mee")),
        ("ce", by_clip("ce")),
        ("diversity", by_clip("diversity")),
        ("fdd_sequence", by_clip("fdd_sequence")),
    ] {
        let row = f(ours, k);
        assert!(
            (row - v).abs() <= 1e-9 * row.abs(),
            "{k}: row {row}, per clip {v}"
        );
    }
    for c in per_clip {
        for k in [
            "clip", "subject", "emotion", "level", "sentence", "text", "seed", "samples",
        ] {
            assert!(!c[k].is_null(), "{k} missing in {c}");
        }
        assert_eq!(c["samples"], 3);
    }
    // The unseen voice (MS04, in this 40-clip subset too) is measured apart, with its own rows.
    assert!(
        per_clip
            .iter()
            .any(|c| c["part"] == "unseen" && c["subject"] == "MS04")
    );
    assert!(
        rows.iter()
            .any(|r| r["model"] == "vqface, full, unseen voice")
    );
    assert!(rows.iter().any(|r| r["model"] == "mean face, unseen voice"));

    // What eval measured is what generate writes for the same audio, text, subject and seed,
    // bit for bit, for a seen and an unseen subject.
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus");
    let mut checked = 0;
    for part in ["test", "unseen"] {
        let Some(c) = per_clip.iter().find(|c| c["part"] == part) else {
            continue;
        };
        let name = c["clip"].as_str().unwrap();
        let out = r.join(format!("regen-{name}"));
        let generated = regenerate(&run, c, &["--samples", "3"], &out);
        let measured =
            NpyArray::read(run.join("eval_samples").join(format!("{name}.npy"))).unwrap();
        assert_eq!(generated.shape, measured.shape, "{name}");
        let (g, m) = (generated.to_f32().unwrap(), measured.to_f32().unwrap());
        assert!(
            g.iter().zip(&m).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{name}: generate and eval differ"
        );
        checked += 1;
    }
    assert_eq!(checked, 2);
    assert!(rows.iter().any(|r| r["model"] == "mean face"));
    assert!(rows.iter().any(|r| r["model"] == "stage-1 reconstruction"));
    assert!(
        rows.iter()
            .any(|r| r["model"] == "paper, full" && r["source"] == "published on 3DMEAD")
    );
    assert!(run.join("table1.md").is_file());
    for f in ["fig3_motion_mean.png", "fig3_motion_std.png"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    studies::recordings_follow_generate(&run, &per_clip[0], r);
    studies::codes_measure_the_stage1_reconstruction(&run, rows);

    // Table 2 trains the three missing variants beside the run (same recipe) and measures all four.
    cli_line(
        "eval --table2 --run {} --samples 2 --max-clips 2 --quiet",
        &[&run],
    );
    let rows = json(&run.join("table2.json"));
    let rows = rows.as_array().unwrap();
    for m in [
        "vqface, full",
        "vqface, without s,t",
        "vqface, without Q_top",
        "vqface, without s,t,Q_top",
    ] {
        let row = rows
            .iter()
            .find(|r| r["model"] == m)
            .unwrap_or_else(|| panic!("no row {m}"));
        assert!(row["lve"].as_f64().unwrap().is_finite(), "{m}");
    }
    assert_eq!(
        rows.iter()
            .filter(|r| r["source"] == "published on 3DMEAD")
            .count(),
        4
    );
    assert!(r.join("t-no-st-qtop/stage2/last.bpk").is_file());

    // With one more stage-2 seed: every variant's stage 2 retrained from seed 7 on a copy of
    // its own stage 1, each seed's row, and the means the order is checked on.
    cli_line(
        "eval --table2 --run {} --samples 2 --max-clips 2 --stage2-seeds 7 --quiet",
        &[&run],
    );
    let own_seed = json(&run.join("run.json"))["train2"]["seed"]
        .as_u64()
        .unwrap();
    assert_ne!(own_seed, 7);
    let rows = json(&run.join("table2.json"));
    let rows = rows.as_array().unwrap();
    let mve = |m: &str| {
        rows.iter()
            .find(|r| r["model"] == m)
            .unwrap_or_else(|| panic!("no row {m}"))["mve"]
            .as_f64()
            .unwrap()
    };
    for (variant, dir) in [
        ("full", "t"),
        ("without s,t", "t-no-st"),
        ("without Q_top", "t-no-qtop"),
        ("without s,t,Q_top", "t-no-st-qtop"),
    ] {
        let own = mve(&format!("vqface, {variant}"));
        let other = mve(&format!("vqface, {variant}, stage-2 seed 7"));
        let mean = mve(&format!("vqface, {variant}, mean of 2 stage-2 seeds"));
        assert!(other != own, "{variant}: seed 7 trained another stage 2");
        assert!(
            (mean - (own + other) / 2.0).abs() <= 1e-12 * mean,
            "{variant}"
        );
        let seeded = r.join(format!("{dir}-s2seed7"));
        assert_eq!(json(&seeded.join("run.json"))["train2"]["seed"], 7);
        assert_eq!(
            std::fs::read(seeded.join("stage1/best.bpk")).unwrap(),
            std::fs::read(r.join(dir).join("stage1/best.bpk")).unwrap(),
            "{variant}: stage 2 retrained on the variant's own stage 1"
        );
    }
    let md = std::fs::read_to_string(run.join("table2.md")).unwrap();
    assert!(
        md.contains(&format!("## Over 2 stage-2 seeds [{own_seed}, 7]")),
        "{md}"
    );
    // Seed by seed, the full model's MVE against the other three variants'.
    let variants = ["full", "without s,t", "without Q_top", "without s,t,Q_top"];
    let lowest = |suffix: &str| {
        let full = mve(&format!("vqface, full{suffix}"));
        variants[1..]
            .iter()
            .all(|v| mve(&format!("vqface, {v}{suffix}")) > full)
    };
    let wins = usize::from(lowest("")) + usize::from(lowest(", stage-2 seed 7"));
    assert!(
        md.contains(&format!(
            "- full model lowest on MVE under {wins} of 2 seeds"
        )),
        "{md}"
    );

    // generate: 3.3 s of a corpus clip's audio, written as WAV at 44.1 kHz stereo to
    // exercise decoding and resampling.
    let out = r.join("gen");
    let wav = r.join("speech.wav");
    let stereo: Vec<i16> = (0..(3.3 * 44_100.0) as usize)
        .map(|i| ((i as f32 * 0.05).sin() * 8000.0 * ((i / 4000) % 2) as f32) as i16)
        .flat_map(|v| [v, v])
        .collect();
    common::write_wav(&wav, 44_100, 2, &stereo);
    let o = cli(&[
        "generate",
        "--run",
        s(&run),
        "--audio",
        s(&wav),
        "--text",
        "A woman feels furious.",
        "--subject",
        "WS01",
        "--samples",
        "2",
        "--out",
        s(&out),
        "--obj",
        "--verts",
        "--window",
        "32",
        "--overlap",
        "8",
    ]);
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(report.contains("real-time factor"), "{report}");
    let frames = 83; // round(3.3 s × 25)
    let params = NpyArray::read(out.join("params.npy")).unwrap();
    assert_eq!(params.shape, vec![2, frames, 103]);
    assert!(params.to_f32().unwrap().iter().all(|v| v.is_finite()));
    let verts = NpyArray::read(out.join("verts.npy")).unwrap();
    assert_eq!(verts.shape, vec![2, frames, 4843, 3]);
    assert_eq!(std::fs::read_dir(out.join("obj")).unwrap().count(), frames);
    // The streamed vertices are the layer's decoding of the written parameters.
    let layer = flame::FlameLayer::new(
        &flame::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_flame_head.npz"),
        )
        .unwrap(),
        &burn::tensor::Device::flex(),
    );
    let p = params.to_f32().unwrap();
    let v = verts.to_f32().unwrap();
    let second = layer.decode_sequence_host(&p[frames * 103..], &[]).unwrap();
    assert_eq!(&v[frames * 4843 * 3..], &second[..], "sample 1's vertices");
    // The .glb is a rig: 100 expression + 9 jaw-corrective morph targets and a skinned jaw,
    // animated with 109 weights and one rotation per frame (not a morph target per frame).
    let g = glb_json(&out.join("face.glb"));
    assert_eq!(g["extras"]["vqface"]["rig"], true);
    let prim = &g["meshes"][0]["primitives"][0];
    assert_eq!(prim["targets"].as_array().unwrap().len(), 109);
    let pos = prim["attributes"]["POSITION"].as_u64().unwrap() as usize;
    assert_eq!(g["accessors"][pos]["count"], 4843);
    assert_eq!(g["skins"][0]["joints"].as_array().unwrap().len(), 5);
    let sampler = &g["animations"][0]["samplers"][0];
    let input = sampler["input"].as_u64().unwrap() as usize;
    assert_eq!(
        g["accessors"][input]["count"].as_u64().unwrap() as usize,
        frames + 1
    );
    let output = sampler["output"].as_u64().unwrap() as usize;
    assert_eq!(
        g["accessors"][output]["count"].as_u64().unwrap() as usize,
        (frames + 1) * 109
    );
    assert_eq!(
        g["animations"][0]["channels"][1]["target"]["path"],
        "rotation"
    );
    assert_eq!(
        g["animations"][0]["channels"][0]["target"]["path"],
        "weights"
    );
    // The animation lasts exactly as long as the audio (frames × 40 ms).
    let duration = g["accessors"][input]["max"][0].as_f64().unwrap();
    assert!((duration - frames as f64 / 25.0).abs() < 1e-4, "{duration}");

    // Table 1 with the baselines: all four of the published table are trained beside the run
    // (once) and measured on the same clips — FaceFormer and CodeTalker deterministic (one
    // generation, no MEE/CE/Diversity), the benchmark's emotion-less B-FaceDiffuser and
    // ProbTalk3D sampled like vqface — and every model row has its speed.
    let eval_baselines = || {
        cli_line(
            "eval --table1 --baselines --baseline-preset tiny --baseline-space both --run {} --samples 2 --save-samples --no-control --quiet",
            &[&run],
        )
    };
    eval_baselines();
    // Each representation in its own folder: vertex-space models predict every coordinate of
    // the head, the ports the 103 parameters, ProbTalk3D its 53 scaled ones; the two-stage
    // models keep their motion prior in stage1/.
    let dirs = [
        (
            "faceformer",
            "vertices",
            "FaceFormer, vertex space",
            4843 * 3,
        ),
        ("faceformer", "params", "FaceFormer, 103-param port", 103),
        (
            "codetalker",
            "vertices",
            "CodeTalker, vertex space",
            4843 * 3,
        ),
        ("codetalker", "params", "CodeTalker, 103-param port", 103),
        (
            "b-facediffuser",
            "vertices",
            "B-FaceDiffuser, vertex space",
            4843 * 3,
        ),
        (
            "b-facediffuser",
            "params",
            "B-FaceDiffuser, 103-param port",
            103,
        ),
        ("probtalk3d", "params53", "ProbTalk3D, 53 params", 53),
        ("probtalk3d", "params", "ProbTalk3D, 103-param port", 103),
    ];
    let dir = |name: &str, space: &str| run.join(format!("baselines/{name}-{space}"));
    for (name, space, _, width) in dirs {
        for f in [
            "last.bpk",
            "config.json",
            "log.csv",
            "timing.json",
            "loss.png",
        ] {
            assert!(
                dir(name, space).join(f).is_file(),
                "missing {name}-{space}/{f}"
            );
        }
        let c = json(&dir(name, space).join("config.json"));
        let md = match name {
            "faceformer" => c[name]["motion_dim"].as_u64(),
            // Both FaceDiffusers are one model class.
            "b-facediffuser" => c["facediffuser"]["motion_dim"].as_u64(),
            _ => c[name]["prior"]["motion_dim"].as_u64(),
        };
        assert_eq!(md, Some(width as u64), "{name}-{space}");
        if name == "b-facediffuser" {
            // The benchmark's: the identity one-hot alone, on the GRU output.
            let fd = &c["facediffuser"];
            let ids = json(&run.join("run.json"))["stage1"]["n_ids"].clone();
            assert_eq!(
                (&fd["style_placement"], &fd["style_dim"]),
                (&"gru_output".into(), &ids)
            );
        }
        if ["codetalker", "probtalk3d"].contains(&name) {
            assert!(dir(name, space).join("stage1/last.bpk").is_file());
        }
    }
    let trained_s = |name: &str, space: &str| {
        json(&dir(name, space).join("timing.json"))["train_seconds"]
            .as_f64()
            .unwrap()
    };
    let all_trained =
        || -> Vec<f64> { dirs.iter().map(|(n, sp, _, _)| trained_s(n, sp)).collect() };
    let before = all_trained();
    assert!(before.iter().all(|&t| t > 0.0));
    let rows = json(&run.join("table1.json"));
    let rows = rows.as_array().unwrap();
    for (name, space, label, _) in dirs {
        let says = match space {
            "vertices" => "vertex space",
            "params" => "parameter-space port",
            _ => "ψ[0:50] ‖ θ_jaw",
        };
        let sampled = ["b-facediffuser", "probtalk3d"].contains(&name);
        for model in [label.to_string(), format!("{label}, unseen voice")] {
            let r = rows
                .iter()
                .find(|r| r["model"] == model.as_str())
                .unwrap_or_else(|| panic!("no row {model}"));
            assert!(r["lve"].as_f64().unwrap() > 0.0 && r["mve"].as_f64().unwrap() > 0.0);
            for k in ["mee", "ce", "diversity"] {
                assert_eq!(r[k].is_null(), !sampled, "{model}: {k}");
            }
            let each = if sampled {
                "2 samples each"
            } else {
                "1 sample each"
            };
            assert!(r["source"].as_str().unwrap().contains(each), "{r}");
            assert!(r["note"].as_str().unwrap().contains(says), "{r}");
        }
        let sp = &rows.iter().find(|r| r["model"] == label).unwrap()["speed"];
        let (rtf, with) = (
            sp["rtf"].as_f64().unwrap(),
            sp["rtf_with_speech"].as_f64().unwrap(),
        );
        assert!(rtf > 0.0 && with > rtf, "{label}: {sp}");
        let m = sp["train_minutes"].as_f64().unwrap();
        assert!(
            (m - trained_s(name, space) / 60.0).abs() < 1e-9,
            "{label}: {sp}"
        );
    }
    // CodeTalker-ND samples CodeTalker's model (no folder of its own): MEE/CE/Diversity, and
    // not CodeTalker's row.
    assert!(!run.join("baselines/codetalker-nd-vertices").exists());
    for space in ["vertex space", "103-param port"] {
        let find = |m: &str| rows.iter().find(|r| r["model"] == m).unwrap();
        let nd = find(&format!("CodeTalker-ND, {space}"));
        let ct = find(&format!("CodeTalker, {space}"));
        assert!(nd["mee"].as_f64().unwrap() > 0.0 && nd["diversity"].as_f64().unwrap() > 0.0);
        assert!(
            nd["note"].as_str().unwrap().contains("at inference only"),
            "{nd}"
        );
        assert_ne!(nd["lve"], ct["lve"]);
    }
    // ProbTalk3D's own model is also scored on the 50 ψ it predicts; the synthetic corpus's
    // faces move ψ[0:20] only, so here the two rows agree.
    for part in ["", ", unseen voice"] {
        let find = |m: String| rows.iter().find(|r| r["model"] == m.as_str()).cloned();
        let all = find(format!("ProbTalk3D, 53 params{part}")).unwrap();
        let own = find(format!("ProbTalk3D, 53 params, own ψ{part}"))
            .unwrap_or_else(|| panic!("no own-ψ row{part}"));
        assert!(
            own["note"].as_str().unwrap().contains("ψ[50:100] set to 0"),
            "{own}"
        );
        for k in ["mve", "lve", "mee", "ce"] {
            assert_eq!(own[k], all[k], "{k}{part}");
        }
    }
    let sp = &rows.iter().find(|r| r["model"] == "vqface, full").unwrap()["speed"];
    assert!(sp["rtf"].as_f64().unwrap() > 0.0, "{sp}");
    // A second evaluation measures the trained baselines again without retraining them.
    eval_baselines();
    assert_eq!(all_trained(), before);
    studies::table1_over_seeds(&run);
    studies::baselines_under_a_budget(&run);

    // `generate --baseline faceformer` writes what eval measured for the clip, bit for bit
    // (the 103-parameter port; deterministic, so one sample, and the sentence is not used).
    let c = per_clip.iter().find(|c| c["part"] == "test").unwrap();
    let name = c["clip"].as_str().unwrap();
    let audio = corpus.join("audio").join(format!("{name}.flac"));
    let out = r.join("regen-faceformer");
    let generate_ff = |text: &str, out: &Path| {
        cli(&[
            "generate",
            "--run",
            s(&run),
            "--baseline",
            "faceformer",
            "--audio",
            s(&audio),
            "--text",
            text,
            "--subject",
            c["subject"].as_str().unwrap(),
            "--out",
            s(out),
        ])
    };
    generate_ff(c["text"].as_str().unwrap(), &out);
    let generated = NpyArray::read(out.join("params.npy")).unwrap();
    let measured = eval_sample(&run, "faceformer-params", name);
    assert_eq!(generated.shape, measured.shape);
    assert_eq!(
        generated.to_f32().unwrap(),
        measured.to_f32().unwrap(),
        "generate and eval differ"
    );
    assert!(out.join("face.glb").is_file());
    let other = r.join("regen-faceformer-2");
    generate_ff("A man feels furious.", &other);
    assert_eq!(
        NpyArray::read(other.join("params.npy"))
            .unwrap()
            .to_f32()
            .unwrap(),
        generated.to_f32().unwrap(),
        "FaceFormer has no emotion input"
    );
    // A sampling baseline too: ProbTalk3D (its 53 parameters) with the clip's labels, seed
    // and sample count writes exactly eval's samples.
    let out_pt = r.join("regen-probtalk3d");
    let label = format!(
        "{}:{}",
        c["emotion"].as_str().unwrap(),
        c["level"].as_u64().unwrap()
    );
    let extra = [
        "--baseline",
        "probtalk3d",
        "--emotion",
        &label,
        "--samples",
        "2",
    ];
    let generated = regenerate(&run, c, &extra, &out_pt);
    let measured = eval_sample(&run, "probtalk3d-params53", name);
    assert_eq!(generated.shape, measured.shape);
    assert!(
        generated.to_f32().unwrap() == measured.to_f32().unwrap(),
        "ProbTalk3D: generate and eval differ"
    );
    let with = |extra: Vec<&'static str>| {
        let mut args = vec![
            "generate",
            "--run",
            s(&run),
            "--audio",
            s(&audio),
            "--text",
            "A man.",
            "--out",
            s(&other),
        ];
        args.extend(extra);
        args
    };
    for (extra, want) in [
        (
            vec!["--baseline", "faceformer", "--samples", "2"],
            "one sample",
        ),
        (vec!["--baseline", "probtalk3d"], "name an emotion word"),
    ] {
        common::refused(&with(extra), &[want]);
    }
    // A baseline that does not exist is a usage error of the command line.
    common::refused_usage(
        &with(vec!["--baseline", "nosuch"]),
        &[
            "--baseline",
            "one of faceformer, codetalker, codetalker-nd, b-facediffuser, facediffuser, probtalk3d",
        ],
    );
    // Sentences keyed over time: a key after the audio's end would never apply, and a
    // baseline takes one sentence (both were taken and not used).
    for (extra, want) in [
        (vec![], "after the audio's end"),
        (vec!["--baseline", "probtalk3d"], "one sentence"),
    ] {
        let mut args = vec!["generate", "--run", s(&run), "--audio", s(&audio)];
        args.extend([
            "--text",
            "A man feels calm.@0",
            "--text",
            "A man feels sad.@0.5",
        ]);
        if extra.is_empty() {
            args.extend(["--text", "A man feels happy.@600"]);
        }
        args.extend(["--out", s(&other)]);
        args.extend(extra);
        common::refused(&args, &[want]);
    }
    stale_outputs_are_removed(&run, &audio, &r.join("stale"));
    nan_weights_are_refused(&run, &audio, &r.join("nan-run"));
}

/// A generation into the folder of an earlier one leaves only its own outputs: the earlier
/// `verts.npy` and OBJ sequence were left beside the new `params.npy`.
fn stale_outputs_are_removed(run: &Path, audio: &Path, out: &Path) {
    let base = ["generate", "--run", s(run), "--audio", s(audio), "--text"];
    let mut first = base.to_vec();
    first.extend(["A man feels calm.", "--out", s(out), "--verts", "--obj"]);
    cli(&first);
    std::fs::write(out.join("mine.txt"), "the user's own file").unwrap();
    assert!(out.join("verts.npy").is_file() && out.join("obj/00000.obj").is_file());
    let mut second = base.to_vec();
    second.extend(["A man feels sad.", "--out", s(out)]);
    let o = cli(&second);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("outputs of an earlier generation"), "{err}");
    assert!(
        !out.join("verts.npy").exists(),
        "a stale verts.npy was left"
    );
    assert!(!out.join("obj").exists(), "stale OBJ files were left");
    assert!(out.join("params.npy").is_file() && out.join("face.glb").is_file());
    assert!(
        out.join("mine.txt").is_file(),
        "a file generate never writes was removed"
    );
}

/// A run whose stage-2 checkpoint holds NaN weights: `generate` exited 0 with all-NaN
/// parameters (and a `.glb`); now it fails naming the run, and writes nothing.
fn nan_weights_are_refused(run: &Path, audio: &Path, copy: &Path) {
    testkit::copy_dir(run, copy);
    let mut corrupted = 0;
    for name in ["best.bpk", "last.bpk"] {
        let p = copy.join("stage2").join(name);
        if let Ok(mut b) = std::fs::read(&p) {
            // 0xFF bytes are NaN at any alignment; the header at the start is kept.
            let half = b.len() / 2;
            b[half..].fill(0xFF);
            std::fs::write(&p, b).unwrap();
            corrupted += 1;
        }
    }
    assert!(corrupted > 0);
    let out = copy.join("gen");
    let args = [
        "generate",
        "--run",
        s(copy),
        "--audio",
        s(audio),
        "--text",
        "A man feels calm.",
        "--out",
        s(&out),
    ];
    common::refused(&args, &["non-finite", s(copy)]);
    assert!(!out.join("params.npy").exists() && !out.join("face.glb").exists());
}
