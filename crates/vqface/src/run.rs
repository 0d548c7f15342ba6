//! A run: its resolved configuration (`run.json`), the training presets, where its
//! checkpoints are, and the generator its two stages make.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Device;
use corpus::batch::Augment;
use corpus::{Identity, SplitKind};
use serde::{Deserialize, Serialize};
use vqvae2::train::TrainConfig;
use vqvae2::{Generator, Preset, Stage1Config, Stage2Config};

use crate::bail;
use crate::error::{Context, Result};

/// Everything a run was made with; written as `run.json` (the `--config` format).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub corpus: PathBuf,
    /// Copied from the corpus index: numbers measured on a synthetic corpus are labelled so.
    #[serde(default)]
    pub synthetic: bool,
    pub preset: Preset,
    pub split: SplitKind,
    pub split_seed: u64,
    /// Use only the first N clips (sorted by name); for tests and smoke runs.
    #[serde(default)]
    pub max_clips: Option<usize>,
    pub speech: crate::encoders::SpeechKind,
    #[serde(default)]
    pub speech_weights: Option<PathBuf>,
    pub text: crate::encoders::TextKind,
    #[serde(default)]
    pub text_weights: Option<PathBuf>,
    pub text_seed: u64,
    /// Sentences drawn per clip for training (1: one fixed sentence; more: each training item
    /// takes one of them at random, as the reference draws a fresh sentence per epoch).
    #[serde(default = "one")]
    pub text_variants: usize,
    pub backend: vqvae2::Backend,
    /// Training crop length in frames.
    pub window: usize,
    /// Training subjects (identity one-hot order).
    #[serde(default)]
    pub subjects: Vec<String>,
    pub stage1: Stage1Config,
    pub stage2: Stage2Config,
    pub train1: TrainConfig,
    pub train2: TrainConfig,
    /// Training augmentation of stage 1 (off in runs written before it existed).
    #[serde(default)]
    pub augment1: Augment,
    /// Training augmentation of stage 2.
    #[serde(default)]
    pub augment2: Augment,
    /// Stage 2's training items with pauses of silence or noise around their speech (off in
    /// runs written before it existed).
    #[serde(default)]
    pub pauses: corpus::pauses::Pauses,
    /// Stage 2's training items on degraded copies of their speech (room, noise, band,
    /// level; off in runs written before it existed).
    #[serde(default)]
    pub degrade: corpus::degrade::Degrade,
    /// The FLAME model and lip vertex list stage 1's lip-vertex term was computed from
    /// (`train --flame --lips`; `None`: the synthetic head's), so that runs made from this
    /// file (`--config`, Table 2's variants) use the same.
    #[serde(default)]
    pub flame: Option<PathBuf>,
    #[serde(default)]
    pub lips: Option<PathBuf>,
}

impl RunConfig {
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let is_toml = path.extension().and_then(|e| e.to_str()) == Some("toml");
        let cfg: Self = if is_toml {
            toml::from_str(&text)
                .with_context(|| format!("{}: not a run configuration", path.display()))?
        } else {
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not a run configuration", path.display()))?
        };
        cfg.validate()
            .map_err(|e| crate::Error::msg(format!("{}: {e}", path.display())))?;
        Ok(cfg)
    }

    /// The ranges serde cannot check: each stage's augmentation, and stage 2's sampling
    /// settings against stage 1 (guidance without text dropout, for one).
    pub fn validate(&self) -> std::result::Result<(), String> {
        for (stage, a) in [(1, &self.augment1), (2, &self.augment2)] {
            a.validate().map_err(|e| format!("stage {stage}: {e}"))?;
        }
        self.pauses.validate()?;
        self.degrade.validate()?;
        for (stage, t) in [(1, &self.train1), (2, &self.train2)] {
            if !(0.0..1.0).contains(&t.cooldown) {
                return Err(format!(
                    "train{stage}.cooldown must be a share in [0, 1), not {}",
                    t.cooldown
                ));
            }
        }
        // A hand-edited run.json (n_heads 7, or 0) would otherwise reach burn's shape checks
        // and panic in `generate`, `eval` and every request of `serve`.
        self.stage1
            .validate()
            .map_err(|e| format!("stage 1: {e}"))?;
        self.stage2
            .validate(&self.stage1)
            .map_err(|e| format!("stage 2: {e}"))
    }
}

fn one() -> usize {
    1
}

/// Training recipes per preset: (stage-1 epochs, stage-2 epochs, batch, warmup).
pub fn train_configs(preset: Preset) -> (TrainConfig, TrainConfig) {
    let (e1, e2, batch, warmup) = match preset {
        Preset::Paper => (800, 200, 64, 5000),
        // Stage 2's validation loss is flat after ~20 epochs (main job, 2026-12-16: 2.6126e-2
        // at 20, 2.6043e-2 at 40), so the main job spends its 12 minutes on stage 1, with
        // augmentation and a cool-down over the last 30 % of each stage's steps. Main jobs on
        // the 2-core Zen 4 (2026-12-19; stage-1 reconstruction MVE / LVE against the mean
        // face's, emotion swaps): 75 + 20 epochs without cool-down 0.54× / 0.30×, 80 %;
        // 115 + 30 without 0.52× / 0.28×; 115 + 30 with 0.50× / 0.26×, 80 % in 7.1 min;
        // 150 + 25 with 0.50× / 0.25×, 82 % (9.4 min, beside a compile).
        Preset::Quick => (135, 25, 16, 200),
        Preset::Tiny => (1, 1, 4, 10),
    };
    // `paper` is the reference recipe exactly. `quick` starts its codebooks by k-means on
    // the encoder's outputs (its EMA codebooks restart dead codes every step) and uses a
    // lower learning-rate factor (0.3: the Noam peak at d = 128 and warmup 200 is then
    // 1.9e-3; with 1.0 the codebooks collapse within two epochs, see README "Codebook
    // learning"); `tiny` resets dead codes per epoch.
    let t1 = TrainConfig {
        epochs: e1,
        batch_size: batch,
        warmup,
        log_every: 1,
        code_reset: preset == Preset::Tiny,
        kmeans_init: preset == Preset::Quick,
        lr_init: if preset == Preset::Quick { 0.3 } else { 1.0 },
        cooldown: if preset == Preset::Quick { 0.3 } else { 0.0 },
        ..TrainConfig::default()
    };
    let t2 = TrainConfig {
        epochs: e2,
        batch_size: if preset == Preset::Paper { 16 } else { batch },
        // `quick`'s stage 2 at 1.0 rather than 0.5 (2026-12-20, three stage-2 seeds each on
        // one stage 1: jaw correlation on unseen sentences 0.773 / 0.765 / 0.759 against
        // 0.714 / 0.726 / 0.777, model MVE 4.00e-4 against 4.07e-4 on average; 0.25, 1.5 and
        // 2.0 measured lower, README "Stage 2's learning rate").
        lr_init: match preset {
            Preset::Paper => 0.1,
            Preset::Quick => 1.0,
            Preset::Tiny => 0.5,
        },
        warmup: if preset == Preset::Paper {
            10_000
        } else {
            warmup
        },
        log_every: 1,
        cooldown: if preset == Preset::Quick { 0.3 } else { 0.0 },
        ..TrainConfig::default()
    };
    (t1, t2)
}

/// Training augmentation per preset (stage 1, stage 2). `paper` is the reference (none).
/// `quick` changes stage 1's speed by up to ±15 % and drops up to 7 leading frames: on the
/// main job it took the stage-1 jaw correlation on unseen sentences from 0.78 to 0.82 and the
/// model's emotion-swap success from 53 % to 69 % at 60 epochs (README "Augmentation, epochs
/// and guidance"); stage 2 is not augmented (measured: no clear change).
pub fn augment_configs(preset: Preset) -> (Augment, Augment) {
    match preset {
        Preset::Quick => (
            Augment {
                stretch: 0.15,
                shift: 7,
            },
            Augment::default(),
        ),
        Preset::Paper | Preset::Tiny => (Augment::default(), Augment::default()),
    }
}

/// Refuses the flags of `flags` that are set (`true`), naming them: `--a, --b: not read
/// {why}`. A flag the command would not read is an error, not ignored.
pub fn refuse_unread(flags: &[(&str, bool)], why: &str) -> Result<()> {
    let set: Vec<&str> = flags.iter().filter(|f| f.1).map(|f| f.0).collect();
    if set.is_empty() {
        return Ok(());
    }
    bail!("{}: not read {why}", set.join(", "))
}

/// Which run a command uses: `run`, else the newest under `runs` (`--run` and `--runs` of
/// `generate`, `eval` and `serve`).
#[derive(Clone, Debug, PartialEq)]
pub struct RunChoice {
    /// The run (default: the newest under --runs).
    pub run: Option<PathBuf>,
    pub runs: PathBuf,
}

/// Where runs are kept unless `--runs` says otherwise.
pub const DEFAULT_RUNS: &str = "runs";

impl Default for RunChoice {
    /// The newest run under `runs/`.
    fn default() -> Self {
        Self {
            run: None,
            runs: PathBuf::from(DEFAULT_RUNS),
        }
    }
}

impl RunChoice {
    /// This run directory.
    pub fn of(run: PathBuf) -> Self {
        Self {
            run: Some(run),
            runs: PathBuf::from(DEFAULT_RUNS),
        }
    }

    /// The run directory: `--run`, else [`newest_run`] under `--runs`; says which on
    /// standard error, so that a default choice is never silent.
    pub fn resolve(&self) -> Result<PathBuf> {
        match &self.run {
            Some(r) => {
                eprintln!("run: {}", r.display());
                Ok(r.clone())
            }
            None => {
                let r = newest_run(&self.runs)?;
                eprintln!(
                    "run: {} (the newest under {}; --run chooses another)",
                    r.display(),
                    self.runs.display()
                );
                Ok(r)
            }
        }
    }
}

/// The marker file of a run made from another one (Table 2's variants and stage-2 seeds):
/// such runs are never taken as the default run.
pub const DERIVED_MARKER: &str = "derived.json";

/// Marks `dir` as made from `of` for `why` (see [`DERIVED_MARKER`]).
pub fn mark_derived(dir: &Path, of: &Path, why: &str) -> Result<()> {
    let body = serde_json::json!({"of": of.display().to_string(), "why": why});
    crate::assets::write_file(
        &dir.join(DERIVED_MARKER),
        &serde_json::to_vec_pretty(&body)?,
    )
}

/// Whether `dir` under `root` was made from another run: marked so, or (runs written before
/// the marker) named `OTHER-VARIANT`, `OTHER-s2seedN` or `OTHER-VARIANT-s2seedN` beside a run
/// `OTHER` under `root`.
fn is_derived(root: &Path, dir: &Path) -> bool {
    dir.join(DERIVED_MARKER).is_file()
        || dir
            .file_name()
            .is_some_and(|n| named_after_a_run(root, &n.to_string_lossy()))
}

/// Whether `name` is a run's name under `root` with Table 2's suffixes added.
fn named_after_a_run(root: &Path, name: &str) -> bool {
    let seed = name
        .rsplit_once("-s2seed")
        .filter(|(_, n)| n.parse::<u64>().is_ok())
        .map(|(stem, _)| stem.to_string());
    let variants = vqvae2::Variant::ALL
        .iter()
        .filter(|v| **v != vqvae2::Variant::Full)
        .filter_map(|v| {
            name.strip_suffix(&format!("-{}", v.name()))
                .map(str::to_string)
        });
    seed.into_iter()
        .chain(variants)
        .any(|stem| root.join(&stem).join("run.json").is_file() || named_after_a_run(root, &stem))
}

/// The newest run under `runs/` (by its run.json's modification time), leaving out runs made
/// from another one (Table 2's variants and seeds: see [`is_derived`]).
pub fn newest_run(root: &Path) -> Result<PathBuf> {
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    let entries = std::fs::read_dir(root).with_context(|| {
        format!(
            "{}: no runs yet; train one with `cargo run --release -p cli -- train`",
            root.display()
        )
    })?;
    for e in entries.flatten() {
        let p = e.path().join("run.json");
        if let Ok(t) = p.metadata().and_then(|m| m.modified())
            && best.as_ref().is_none_or(|(bt, _)| t > *bt)
            && !is_derived(root, &e.path())
        {
            best = Some((t, e.path()));
        }
    }
    best.map(|b| b.1)
        .with_context(|| format!("{}: no run directory with a run.json", root.display()))
}

/// The checkpoint to use in a stage directory: best on validation, else the last.
pub fn checkpoint(stage_dir: &Path) -> Result<PathBuf> {
    for name in ["best.bpk", "last.bpk"] {
        let p = stage_dir.join(name);
        if p.exists() {
            return Ok(p);
        }
    }
    bail!(
        "{}: no checkpoint (best.bpk or last.bpk); has this stage been trained?",
        stage_dir.display()
    )
}

/// The run's generator: both stages from their checkpoints (best on validation, else last).
pub fn load_generator(run: &Path, cfg: &RunConfig, device: &Device) -> Result<Generator> {
    let stage1 =
        vqvae2::train::load_stage1(&checkpoint(&run.join("stage1"))?, &cfg.stage1, device)?.valid();
    let stage2 = vqvae2::train::load_stage2(
        &checkpoint(&run.join("stage2"))?,
        &cfg.stage1,
        &cfg.stage2,
        device,
    )?
    .valid();
    Ok(Generator::new(stage1, stage2, &cfg.stage1, &cfg.stage2))
}

/// The identity vector the run's model takes for `subject`: its training one-hot, or zeros
/// for a subject it was not trained on (or none).
pub fn identity_vector(cfg: &RunConfig, subject: Option<&str>) -> Vec<f32> {
    let identity = Identity {
        subjects: cfg.subjects.clone(),
    };
    let mut v = subject
        .map(|s| identity.one_hot(s))
        .unwrap_or_else(|| vec![0.0; identity.len()]);
    v.resize(cfg.stage1.n_ids, 0.0);
    v
}

/// The seed of a test clip's samples in `eval`; `generate --seed` with it writes the same
/// samples.
pub fn clip_seed(eval_seed: u64, clip_name: &str) -> u64 {
    eval_seed ^ corpus::text::fnv1a(clip_name.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, SystemTime};

    /// Run files written when the preset was a string keep loading as the typed preset, and
    /// it is written back under the same name; an unknown one is refused by name.
    #[test]
    fn a_run_file_of_before_the_typed_preset_loads() {
        let fixture =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../cli/tests/fixtures/tiny_run.json");
        let text = std::fs::read_to_string(&fixture).unwrap();
        let cfg: RunConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(cfg.preset, Preset::Tiny);
        let again = serde_json::to_value(&cfg).unwrap();
        assert_eq!(again["preset"], "tiny");
        let bad = text.replace("\"preset\": \"tiny\"", "\"preset\": \"huge\"");
        let e = serde_json::from_str::<RunConfig>(&bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("huge") && e.contains("quick"), "{e}");
        assert_eq!("paper".parse(), Ok(Preset::Paper));
        assert!(
            "Quick"
                .parse::<Preset>()
                .unwrap_err()
                .contains("paper, quick or tiny")
        );
    }

    fn run_dir(root: &Path, name: &str, age_s: u64) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let f = std::fs::File::create(dir.join("run.json")).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(age_s))
            .unwrap();
        dir
    }

    /// `--run` wins; otherwise the run whose run.json is newest, not the newest folder name
    /// nor a folder without a run.json.
    #[test]
    fn a_run_choice_takes_run_else_the_newest_run_json() {
        let root = tempfile::tempdir().unwrap();
        let old = run_dir(root.path(), "a-old", 3600);
        let new = run_dir(root.path(), "m-new", 60);
        std::fs::create_dir_all(root.path().join("z-no-run-json")).unwrap();
        let newest = RunChoice {
            run: None,
            runs: root.path().to_path_buf(),
        };
        assert_eq!(newest.resolve().unwrap(), new);
        let given = RunChoice {
            run: Some(old.clone()),
            ..newest
        };
        assert_eq!(given.resolve().unwrap(), old);
    }

    /// Table 2's variant and seed runs are newer than the main run once `eval --table2` has
    /// run, but are never taken for it: marked, or (older ones) named after a run beside them.
    #[test]
    fn the_newest_run_is_never_a_table2_variant_or_seed_run() {
        let root = tempfile::tempdir().unwrap();
        let main = run_dir(root.path(), "main", 3600);
        run_dir(root.path(), "main-no-qtop", 60);
        run_dir(root.path(), "main-no-st-qtop-s2seed11", 50);
        let marked = run_dir(root.path(), "renamed-variant", 40);
        mark_derived(&marked, &main, "Table 2 variant no-st").unwrap();
        assert_eq!(newest_run(root.path()).unwrap(), main);
        // A run that only looks like a variant (no run of its stem beside it) is a run.
        let lone = run_dir(root.path(), "other-no-st", 30);
        assert_eq!(newest_run(root.path()).unwrap(), lone);
    }

    /// A run.json whose stage 1 cannot be built (heads that do not divide the width, or
    /// none) is refused when read, naming the file, instead of panicking in burn later.
    #[test]
    fn a_run_json_with_impossible_heads_is_refused_on_reading() {
        let dir = tempfile::tempdir().unwrap();
        // The minimal run.json of the CLI's fixtures: every model size at its default.
        let good = serde_json::json!({
            "corpus": "c", "preset": "tiny", "split": "sentence", "split_seed": 42,
            "speech": "logmel", "text": "hashed", "text_seed": 0, "backend": "flex",
            "window": 64, "stage1": {}, "stage2": {}, "train1": {}, "train2": {}
        });
        let path = dir.path().join("run.json");
        std::fs::write(&path, good.to_string()).unwrap();
        assert!(RunConfig::read(&path).is_ok());
        for heads in [7, 0] {
            let mut bad = good.clone();
            bad["stage1"]["n_heads"] = serde_json::json!(heads);
            std::fs::write(&path, bad.to_string()).unwrap();
            let e = RunConfig::read(&path).unwrap_err().to_string();
            assert!(e.contains(&path.display().to_string()), "{e}");
            assert!(e.contains(&format!("n_heads {heads}")), "{e}");
        }
    }

    #[test]
    fn no_run_under_runs_is_an_error_naming_the_folder() {
        let root = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(root.path().join("not-a-run")).unwrap();
        let e = RunChoice {
            run: None,
            runs: root.path().to_path_buf(),
        }
        .resolve()
        .unwrap_err()
        .to_string();
        assert!(e.contains(&root.path().display().to_string()), "{e}");
        assert!(e.contains("no run directory with a run.json"), "{e}");
        let missing = root.path().join("absent");
        let e = newest_run(&missing).unwrap_err().to_string();
        assert!(e.contains("no runs yet"), "{e}");
    }
}
