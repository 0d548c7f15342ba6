//! Commands that must fail clearly without a run: what is missing or not read is named
//! before any run is looked for.

use std::path::Path;

use common::s;

mod common;

#[test]
fn generate_and_eval_fail_clearly_without_a_run() {
    let runs = tempfile::tempdir().unwrap();
    let o = common::run(&["eval", "--table1", "--runs", s(runs.path())]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no run directory") || err.contains("no runs"),
        "{err}"
    );
    // --recordings: a missing file, and a folder without audio, by name (before any run).
    let empty = runs.path().join("no-audio");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), "not audio").unwrap();
    for (arg, want) in [
        (
            Path::new("/nonexistent-take.wav"),
            "/nonexistent-take.wav: no such file or folder",
        ),
        (empty.as_path(), "the folder has no audio files"),
    ] {
        let line = "eval --recordings {} --runs {}";
        common::refused(&common::line_args(line, &[arg, runs.path()]), &[want]);
    }
    let line = "generate --run {} --audio /nonexistent.wav --text A --out {}";
    common::refused(
        &common::line_args(line, &[runs.path(), runs.path()]),
        &["run.json"],
    );
    // An emotion label is a baseline's input; vqface reads the sentence. It was taken and
    // not used (as the server refuses `emotion=` without `baseline=`).
    let line = "generate --run {} --audio /nonexistent.wav --text A --emotion angry --out {}";
    common::refused(
        &common::line_args(line, &[runs.path(), runs.path()]),
        &["--emotion", "--baseline"],
    );
    // Options the chosen tables do not read are refused before any run is looked for (each
    // was taken and ignored).
    for (line, want) in [
        (
            "eval --table1 --baseline-models faceformer --runs {}",
            "--baseline-models",
        ),
        (
            "eval --table1 --baseline-space params --runs {}",
            "--baseline-space",
        ),
        (
            "eval --table1 --baseline-preset paper --runs {}",
            "--baseline-preset",
        ),
        ("eval --table2 --baselines --runs {}", "--baselines"),
        ("eval --table2 --no-control --runs {}", "--no-control"),
        ("eval --table2 --seeds 2 --runs {}", "--seeds"),
        (
            "eval --table1 --variant-runs {} --runs {}",
            "--variant-runs",
        ),
    ] {
        let n = line.matches("{}").count();
        let paths = vec![runs.path(); n];
        common::refused(&common::line_args(line, &paths), &[want, "not read"]);
    }
    // Extra stage-2 seeds belong to Table 2: refused before any run is looked for.
    let line = "eval --table1 --stage2-seeds 7 --runs {}";
    common::refused(
        &common::line_args(line, &[runs.path()]),
        &["--stage2-seeds", "--table2"],
    );
    for n in ["0", "11"] {
        let line = format!("eval --table1 --seeds {n} --runs {{}}");
        let want = format!("--seeds {n}: 1 to 10");
        common::refused(&common::line_args(&line, &[runs.path()]), &[&want]);
    }
}
