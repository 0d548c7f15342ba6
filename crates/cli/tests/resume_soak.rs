//! Kill-and-resume soak: a tiny run is killed with SIGKILL at random moments while other
//! `cli train` processes work on the same feature and text caches, resumed with `train
//! --resume`, and compared with an uninterrupted run (weights, state, loss log). Three kills
//! by default (CI); `VQFACE_SOAK_KILLS=50 tools/resume_soak.sh` runs the long soak.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

mod common;

fn train(cache: &Path, runs: &Path, name: &str) -> Command {
    let mut c = common::tiny_training(cache, runs, name, 4);
    c.stdout(Stdio::null()).stderr(Stdio::null());
    c
}

/// Trains runs on the same caches until `stop`, as other users of the machine would.
fn busy(cache: PathBuf, runs: PathBuf, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut i = 0;
        while !stop.load(Ordering::Relaxed) {
            let _ = train(&cache, &runs, &format!("b{i}")).status();
            let _ = std::fs::remove_dir_all(runs.join(format!("b{i}")));
            i += 1;
        }
    })
}

/// Starts a run and kills it after `delay`; `None` when it was killed before its run.json.
fn killed(mut child: Child, delay: Duration, run: &Path) -> Option<()> {
    std::thread::sleep(delay);
    let _ = child.kill();
    let _ = child.wait();
    run.join("run.json").is_file().then_some(())
}

#[test]
fn runs_killed_at_random_moments_resume_to_the_uninterrupted_result() {
    let kills: usize = std::env::var("VQFACE_SOAK_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let seed: u64 = std::env::var("VQFACE_SOAK_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let dir = tempfile::tempdir().unwrap();
    let (cache, runs) = (dir.path().join("cache"), dir.path().join("runs"));
    let t0 = Instant::now();
    assert!(
        train(&cache, &runs, "reference")
            .status()
            .unwrap()
            .success()
    );
    let span = t0.elapsed();
    let want = common::run_digest(&runs.join("reference"));
    let stop = Arc::new(AtomicBool::new(false));
    let other = busy(cache.clone(), dir.path().join("busy"), stop.clone());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut failed, mut early) = (Vec::new(), 0);
    for k in 0..kills {
        let name = format!("k{k}");
        let run = runs.join(&name);
        // Kills fall anywhere in 1.5× an unloaded run (the busy process slows it down).
        let delay = loop {
            let _ = std::fs::remove_dir_all(&run);
            let d = span.mul_f64(rng.gen_range(0.02..1.5));
            let child = train(&cache, &runs, &name).spawn().unwrap();
            if killed(child, d, &run).is_some() {
                break d;
            }
            early += 1;
        };
        let o = common::run(&["train", "--resume", common::s(&run), "--quiet"]);
        let outcome = if !o.status.success() {
            Some(format!(
                "resume failed: {}",
                String::from_utf8_lossy(&o.stderr)
            ))
        } else {
            common::first_difference(&want, &common::run_digest(&run))
        };
        eprintln!(
            "kill {k} at {delay:?}: {}",
            outcome.as_deref().unwrap_or("identical")
        );
        if let Some(o) = outcome {
            failed.push(format!("kill {k} at {delay:?}: {o}"));
        }
        let _ = std::fs::remove_dir_all(&run);
    }
    stop.store(true, Ordering::Relaxed);
    other.join().unwrap();
    eprintln!(
        "{} passed, {} failed ({early} kills before run.json were retried)",
        kills - failed.len(),
        failed.len()
    );
    assert!(failed.is_empty(), "{failed:#?}");
}
