//! A baseline folder holds one recipe: `eval --baselines --baseline-preset P` uses a finished
//! baseline only when it was trained with P, and refuses one trained with another preset
//! (it once took a `quick` baseline as the `paper` row).

use vqface::baselines::{BaselineKind, Plan, Space, dir, is_trained};
use vqvae2::Preset;

/// A baseline folder as `train` leaves it: config.json's epochs, state.json's completed
/// epochs and timing.json's preset (absent when `None`, as in runs from before it).
fn folder(run: &std::path::Path, epochs: u64, done: u64, preset: Option<&str>) {
    let d = dir(run, BaselineKind::FaceFormer, Space::Vertices);
    std::fs::create_dir_all(&d).unwrap();
    let cfg = serde_json::json!({"train": {"epochs": epochs}});
    std::fs::write(d.join("config.json"), cfg.to_string()).unwrap();
    let state = vqvae2::train::RunState {
        epoch: done as usize,
        step: 10 * done,
        ..Default::default()
    };
    std::fs::write(d.join("state.json"), serde_json::to_vec(&state).unwrap()).unwrap();
    if let Some(p) = preset {
        let t = serde_json::json!({"train_seconds": 1.0, "preset": p, "space": "vertices",
            "budget_seconds": null});
        std::fs::write(d.join("timing.json"), t.to_string()).unwrap();
    }
}

#[test]
fn a_baseline_counts_as_trained_only_for_its_own_preset() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path();
    let (kind, space) = (BaselineKind::FaceFormer, Space::Vertices);
    folder(run, 3, 3, Some("quick"));
    assert!(is_trained(run, kind, space, &Plan::of(Preset::Quick)).unwrap());
    // Another training seed is another folder: not trained yet.
    assert!(
        !is_trained(
            run,
            kind,
            space,
            &Plan {
                seed: Some(7),
                ..Plan::of(Preset::Quick)
            }
        )
        .unwrap()
    );
    let e = is_trained(run, kind, space, &Plan::of(Preset::Paper))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("faceformer-vertices")
            && e.contains("trained with the quick preset, not paper")
            && e.contains("--baseline-preset quick"),
        "{e}"
    );
    // Asked under a time budget, a folder trained by its recipe's epochs is refused.
    let budget = Plan {
        budget_s: Some(300.0),
        ..Plan::of(Preset::Quick)
    };
    let e = is_trained(run, kind, space, &budget)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("budget of its recipe's epochs, not 300 s"),
        "{e}"
    );
    // Unfinished: not trained (eval resumes it, and the resume refuses another recipe).
    folder(run, 3, 2, Some("quick"));
    assert!(!is_trained(run, kind, space, &Plan::of(Preset::Quick)).unwrap());
    // A folder from before timing.json recorded the preset: judged by its epochs alone.
    let old = tempfile::tempdir().unwrap();
    folder(old.path(), 3, 3, None);
    // Its state.json is from before early stopping, too.
    let state =
        r#"{"epoch": 3, "step": 30, "best_val": null, "best_epoch": null, "last_val": null}"#;
    std::fs::write(dir(old.path(), kind, space).join("state.json"), state).unwrap();
    assert!(is_trained(old.path(), kind, space, &Plan::of(Preset::Paper)).unwrap());
    // Nothing there: not trained.
    let none = tempfile::tempdir().unwrap();
    assert!(!is_trained(none.path(), kind, space, &Plan::of(Preset::Quick)).unwrap());
}
