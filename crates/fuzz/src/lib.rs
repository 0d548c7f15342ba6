//! A seeded mutation fuzzer over every parser a user's file reaches: `.npy`/`.npz`, FLAME
//! `.pkl`/`.npz`, safetensors and Hugging Face `config.json` (HuBERT), CTranslate2 `model.bin`
//! (Whisper), HDF5 through the 3DMEAD preparer, burnpack checkpoints, `state.json` and the
//! model/recipe configurations, every audio decoder through `speech::load_16k`, the corpus
//! index and clips, and both tokenizers.
//!
//! Written here rather than with cargo-fuzz/libFuzzer, which need nightly Rust, or bolero,
//! which needs them for coverage guidance: this runs on stable in `cargo test`. Each target
//! starts from real seed files (the repository's fixtures), applies 1–4 seeded mutations (bit
//! flips, interesting bytes, 32-bit integers set to extremes, truncation, chunk duplication
//! and deletion, random insertions), writes the result where the parser expects its file
//! and calls the parser. A panic is a finding; a call over [`HANG_LIMIT`] is a finding (the
//! run stops); an abort (stack overflow, allocation failure) ends the process, which fails
//! the run as well. Findings are written to the output folder with their seed.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Longest a single parser call may take before it counts as a hang.
pub const HANG_LIMIT: Duration = Duration::from_secs(20);

/// The repository root (this crate lives in `crates/fuzz`).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A parser under test: `Err` is the expected outcome for most mutated input.
pub type Parser = std::sync::Arc<dyn Fn(&[u8]) -> Result<(), String> + Send + Sync>;

/// One parser and its seed inputs.
pub struct Target {
    pub name: &'static str,
    /// Seed inputs (whole files).
    pub seeds: Vec<Vec<u8>>,
    /// Runs the parser on `bytes`; `Err` is the expected outcome for most mutated input.
    pub run: Parser,
}

/// What one target's run found.
#[derive(Debug, Clone, Default)]
pub struct TargetReport {
    pub name: &'static str,
    pub inputs: u64,
    /// Inputs the parser accepted (the rest were refused with an error, as they should be).
    pub accepted: u64,
    pub panics: Vec<PathBuf>,
    pub hang: Option<PathBuf>,
}

/// Applies 1–4 random mutations to `seed`.
pub fn mutate(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    let n = rng.gen_range(1..=4);
    for _ in 0..n {
        if v.is_empty() {
            v.push(rng.r#gen());
            continue;
        }
        let len = v.len();
        match rng.gen_range(0..9) {
            0 => {
                let i = rng.gen_range(0..len);
                v[i] ^= 1 << rng.gen_range(0..8);
            }
            1 => {
                let i = rng.gen_range(0..len);
                v[i] = [0u8, 0xff, 0x7f, 0x80, 0x01, b'{', b'"', b'\\'][rng.gen_range(0..8)];
            }
            2 if len >= 4 => {
                let i = rng.gen_range(0..=len - 4);
                let x: u32 =
                    [0, u32::MAX, i32::MAX as u32, 0x8000_0000, 0x0100_0000][rng.gen_range(0..5)];
                v[i..i + 4].copy_from_slice(&x.to_le_bytes());
            }
            8 if len >= 8 => {
                // 64-bit lengths and counts (pickle's ...8 opcodes, safetensors' header and
                // offsets, HDF5 addresses) set to extremes.
                let i = rng.gen_range(0..=len - 8);
                let x: u64 =
                    [u64::MAX, i64::MAX as u64, 1 << 32, 1 << 40, 1 << 62][rng.gen_range(0..5)];
                v[i..i + 8].copy_from_slice(&x.to_le_bytes());
            }
            3 => {
                let cut = rng.gen_range(0..len);
                v.truncate(cut);
            }
            4 => {
                let a = rng.gen_range(0..len);
                let b = (a + rng.gen_range(1..=64)).min(len);
                let chunk = v[a..b].to_vec();
                let at = rng.gen_range(0..=v.len());
                v.splice(at..at, chunk);
            }
            5 => {
                let a = rng.gen_range(0..len);
                let b = (a + rng.gen_range(1..=64)).min(len);
                v.drain(a..b);
            }
            6 => {
                let at = rng.gen_range(0..=len);
                let k = rng.gen_range(1..=16);
                let bytes: Vec<u8> = (0..k).map(|_| rng.r#gen()).collect();
                v.splice(at..at, bytes);
            }
            _ => {
                // A random window of bytes scrambled.
                let a = rng.gen_range(0..len);
                let b = (a + rng.gen_range(1..=8)).min(len);
                for x in &mut v[a..b] {
                    *x = rng.r#gen();
                }
            }
        }
    }
    v
}

/// Runs `target` for `budget`, starting from `seed`; findings go to `findings`.
pub fn run_target(target: &Target, budget: Duration, seed: u64, findings: &Path) -> TargetReport {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut report = TargetReport {
        name: target.name,
        ..Default::default()
    };
    let started = Instant::now();
    // The unmutated seeds first: they must parse.
    let mut queue: Vec<Vec<u8>> = target.seeds.clone();
    while started.elapsed() < budget || !queue.is_empty() {
        let input = match queue.pop() {
            Some(s) => s,
            None => {
                let s = &target.seeds[rng.gen_range(0..target.seeds.len())];
                mutate(s, &mut rng)
            }
        };
        report.inputs += 1;
        let (tx, rx) = mpsc::channel();
        let data = input.clone();
        let run = target.run.clone();
        // A detached thread, so a hang can be reported (and left behind) instead of waited on.
        std::thread::spawn(move || {
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| run(&data)));
            let _ = tx.send(r);
        });
        let outcome = rx.recv_timeout(HANG_LIMIT);
        match outcome {
            Ok(Ok(Ok(()))) => report.accepted += 1,
            Ok(Ok(Err(_))) => {}
            Ok(Err(_)) => {
                let path = save(findings, target.name, report.inputs, &input);
                report.panics.push(path);
            }
            Err(_) => {
                // The thread cannot be stopped; record the input and stop this target.
                report.hang = Some(save(findings, target.name, report.inputs, &input));
                return report;
            }
        }
    }
    report
}

fn save(dir: &Path, name: &str, n: u64, bytes: &[u8]) -> PathBuf {
    let _ = std::fs::create_dir_all(dir);
    let path = dir.join(format!("{name}-{n}.bin"));
    let _ = std::fs::write(&path, bytes);
    path
}

/// Runs every target with an equal share of `total`; returns the reports in order.
pub fn run_all(total: Duration, seed: u64, findings: &Path) -> anyhow::Result<Vec<TargetReport>> {
    let targets = crate::targets::all()?;
    let share = total / targets.len().max(1) as u32;
    Ok(targets
        .iter()
        .enumerate()
        .map(|(i, t)| run_target(t, share, seed.wrapping_add(i as u64), findings))
        .collect())
}

pub mod targets;
