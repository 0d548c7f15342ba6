//! The studies `eval` runs on a trained run beside Table 1 (`--recordings`, `--codes`), checked
//! on the pipeline test's run (`pipeline.rs`), which calls them.

use std::path::Path;

use flame::npy::NpyArray;

use super::common::{s, write_wav};
use super::{cli, cli_line, json};

/// `eval --recordings` on a made-up "recording": a test clip's speech at 8 kHz with 0.8 s of
/// silence before and after it. The jaw it measured is what `generate` gives for the same file,
/// condition and seed, and the silences are found as pauses.
pub fn recordings_follow_generate(run: &Path, clip: &serde_json::Value, dir: &Path) {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus");
    let flac = corpus.join(format!("audio/{}.flac", clip["clip"].as_str().unwrap()));
    let speech = speech::load(&flac, 8000).unwrap().samples;
    let wav = dir.join("take-1.wav");
    let pad = vec![0.0f32; 6400];
    let take: Vec<i16> = (pad.iter().chain(&speech).chain(&pad))
        .map(|x| (x * 32767.0) as i16)
        .collect();
    write_wav(&wav, 8000, 1, &take);
    cli_line("eval --recordings {} --run {} --quiet", &[&wav, run]);
    let rec = json(&run.join("recordings.json"));
    assert!(run.join("recordings.md").is_file() && run.join("recordings.png").is_file());
    let one = &rec["recordings"][0];
    assert_eq!(rec["recordings"].as_array().unwrap().len(), 1);
    let test_clips = rec["corpus_truth"]["sequences"].as_u64().unwrap();
    assert!(test_clips > 0 && rec["corpus_generated"]["sequences"] == test_clips);
    // 0.8 s = 20 frames each side, less 2 frames at each end of each pause.
    let pauses = one["follow"]["pause_frames"].as_u64().unwrap();
    assert!((32..=40).contains(&pauses), "{pauses} pause frames");
    let frames = one["follow"]["frames"].as_u64().unwrap() as usize;
    let seconds = one["seconds"].as_f64().unwrap();
    assert_eq!(frames, (seconds * 25.0).round() as usize);
    let seed = one["seed"].as_u64().unwrap().to_string();
    let (text, subject) = (
        one["text"].as_str().unwrap(),
        one["subject"].as_str().unwrap(),
    );
    let out = dir.join("regen-recording");
    cli(&[
        "generate",
        "--run",
        s(run),
        "--audio",
        s(&wav),
        "--text",
        text,
        "--subject",
        subject,
        "--seed",
        &seed,
        "--out",
        s(&out),
    ]);
    let params = NpyArray::read(out.join("params.npy"))
        .unwrap()
        .to_f32()
        .unwrap();
    let jaw: Vec<f32> = params.chunks_exact(103).map(|f| f[100]).collect();
    // The JSON holds the f32 jaw as f64; serde_json parses it back to within an f64 ulp,
    // which rounds to the same f32.
    let measured: Vec<f32> = (one["jaw"].as_array().unwrap().iter())
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    assert_eq!(jaw, measured, "eval --recordings and generate differ");
}

/// `eval --codes`: both levels against the three labels, and its intact reconstruction is
/// Table 1's stage-1 reconstruction row, to the digit.
pub fn codes_measure_the_stage1_reconstruction(run: &Path, rows: &[serde_json::Value]) {
    cli_line("eval --codes --run {} --quiet", &[run]);
    let c = json(&run.join("codes.json"));
    let levels = c["levels"].as_array().unwrap();
    let names: Vec<&str> = levels
        .iter()
        .map(|l| l["level"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["top", "bottom"]);
    for l in levels {
        let labels: Vec<&str> = (l["carried"].as_array().unwrap().iter())
            .map(|x| x["label"].as_str().unwrap())
            .collect();
        assert_eq!(labels, ["emotion", "intensity", "subject"]);
        for x in l["carried"].as_array().unwrap() {
            let u = x["uncertainty"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&u), "{x}");
        }
        assert!(l["without"]["mve"].as_f64().unwrap() > 0.0);
    }
    let rec = rows
        .iter()
        .find(|r| r["model"] == "stage-1 reconstruction")
        .unwrap();
    let (a, b) = (
        c["intact"]["mve"].as_f64().unwrap(),
        rec["mve"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 1e-12 * b, "intact {a}, Table 1 {b}");
}

/// `eval --table1 --seeds 2` with two baselines: vqface's stage 2 from seed 7 (Table 2's seed
/// run, reused as it is), each baseline trained anew from seed 7 in its own folder; each
/// seed's row, and the mean ± sample std of the two, checked by hand on every part.
pub fn table1_over_seeds(run: &Path) {
    let seeded = run.with_file_name(format!(
        "{}-s2seed7",
        run.file_name().unwrap().to_str().unwrap()
    ));
    let stage2 = std::fs::read(seeded.join("stage2/last.bpk")).expect("Table 2's seed-7 run");
    cli_line(
        "eval --table1 --baselines --baseline-preset tiny --baseline-models faceformer,facediffuser --seeds 2 --run {} --samples 2 --max-clips 2 --no-control --quiet",
        &[run],
    );
    assert_eq!(
        std::fs::read(seeded.join("stage2/last.bpk")).unwrap(),
        stage2,
        "the seed run is reused, not retrained"
    );
    let rows = json(&run.join("table1.json"));
    let rows = rows.as_array().unwrap();
    let row = |m: &str| {
        rows.iter()
            .find(|r| r["model"] == m)
            .unwrap_or_else(|| panic!("no row {m}"))
    };
    let models = [
        (
            "vqface, full",
            ", stage-2 seed 7",
            ", mean of 2 stage-2 seeds",
        ),
        ("FaceFormer, vertex space", ", seed 7", ", mean of 2 seeds"),
        (
            "FaceDiffuser, vertex space",
            ", seed 7",
            ", mean of 2 seeds",
        ),
    ];
    for (model, seed, mean) in models {
        for part in ["", ", unseen voice"] {
            let own = row(&format!("{model}{part}"));
            let other = row(&format!("{model}{seed}{part}"));
            let m = row(&format!("{model}{mean}{part}"));
            let sampled = model != "FaceFormer, vertex space";
            for k in ["mve", "lve", "mee"] {
                if k == "mee" && !sampled {
                    assert!(m[k].is_null() && m["spread"][k].is_null(), "{model}: {m}");
                    continue;
                }
                let (a, b) = (own[k].as_f64().unwrap(), other[k].as_f64().unwrap());
                assert!(a != b, "{model}{part} {k}: seed 7 trained another model");
                let (mu, sd) = (m[k].as_f64().unwrap(), m["spread"][k].as_f64().unwrap());
                assert!(
                    (mu - (a + b) / 2.0).abs() <= 1e-12 * mu,
                    "{model}{part} {k}"
                );
                let want = (a - b).abs() / 2f64.sqrt();
                assert!(
                    (sd - want).abs() <= 1e-9 * want,
                    "{model}{part} {k}: {sd} {want}"
                );
            }
            let own_seed = if model.starts_with("vqface") {
                json(&run.join("run.json"))["train2"]["seed"].clone()
            } else {
                serde_json::json!(42)
            };
            assert_eq!(
                m["spread"]["seeds"],
                serde_json::json!([own_seed, 7]),
                "{m}"
            );
        }
    }
    for name in ["faceformer", "facediffuser"] {
        let d = run.join(format!("baselines/{name}-vertices-seed7"));
        assert_eq!(json(&d.join("timing.json"))["seed"], 7, "{name}");
        assert!(d.join("last.bpk").is_file());
    }
    let md = std::fs::read_to_string(run.join("table1.md")).unwrap();
    assert!(md.contains("FaceFormer, vertex space, mean of 2 seeds |") && md.contains(" ± "));
}

/// `eval --baseline-budget`: a baseline trained under a time budget stops when one more epoch
/// would not fit (its cap far off), records the budget, and a folder trained by its recipe's
/// epochs is not taken for a budgeted one.
pub fn baselines_under_a_budget(run: &Path) {
    let line = "eval --table1 --baselines --baseline-preset tiny --baseline-models faceformer --baseline-budget 0.1 --run {} --samples 2 --max-clips 1 --no-control --quiet";
    super::common::refused(
        &super::common::line_args(line, &[run]),
        &[
            "faceformer-vertices",
            "budget of its recipe's epochs, not 6 s",
        ],
    );
    let copy = run.with_file_name("t-budget");
    std::fs::create_dir_all(&copy).unwrap();
    for f in ["run.json", "text_cache.json", "timing.json"] {
        if run.join(f).is_file() {
            std::fs::copy(run.join(f), copy.join(f)).unwrap();
        }
    }
    for stage in ["stage1", "stage2"] {
        std::fs::create_dir_all(copy.join(stage)).unwrap();
        for e in std::fs::read_dir(run.join(stage)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), copy.join(stage).join(e.file_name())).unwrap();
        }
    }
    cli_line(line, &[&copy]);
    let d = copy.join("baselines/faceformer-vertices");
    let timing = json(&d.join("timing.json"));
    assert_eq!(timing["budget_seconds"], 6.0);
    let state = json(&d.join("state.json"));
    let epochs = state["epoch"].as_u64().unwrap();
    assert!(state["out_of_time"] == true && epochs < 100, "{state}");
    // The whole call (the clips' motion decoded first, then one stage): the budget, one more
    // epoch at most, and the preparation (the trainer's own test bounds the loop tightly).
    let took = timing["train_seconds"].as_f64().unwrap();
    assert!(took < 30.0, "{took} s under a 6 s budget");
    let rows = json(&copy.join("table1.json"));
    let ff = (rows.as_array().unwrap().iter())
        .find(|r| r["model"] == "FaceFormer, vertex space")
        .unwrap();
    assert!(
        ff["note"]
            .as_str()
            .unwrap()
            .contains("a time budget of 0.1 min"),
        "{ff}"
    );
}
