//! Training a run: the request (flags or a run configuration) resolved into a `RunConfig`,
//! then stage 1 and stage 2 on the prepared corpus (the synthetic one by default).

use std::path::{Path, PathBuf};
use std::time::Instant;

use corpus::SplitKind;
use vqvae2::train::{RunDir, RunOptions};
use vqvae2::{Preset, Stage1Config, Stage2Config, Variant};

use crate::bail;
use crate::baselines::BaselineKind;
use crate::dataset::Prepared;
use crate::encoders::{
    SpeechKind, TextKind, default_minilm_dir, default_whisper_dir, speech_encoder, text_encoder,
};
use crate::error::{Context, Error, Result};
use crate::run::{RunConfig, augment_configs, checkpoint, train_configs};

/// What to train (`cli train`'s flags are converted into one). `Default` is the main job:
/// vqface, `quick`, both stages, on the synthetic corpus.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainRequest {
    /// What to train: vqface, or a baseline of Table 1 beside a vqface run (faceformer,
    /// codetalker (codetalker-nd: the same model), b-facediffuser, facediffuser, probtalk3d; on the run's corpus, split and speech features,
    /// into RUN/baselines/NAME-SPACE/, with --preset quick or paper).
    pub model: ModelChoice,
    /// For a baseline: the vqface run it is trained beside (default: the newest under --runs).
    pub beside: Option<PathBuf>,
    /// For a baseline: what it predicts, `reference` (its own, BASELINES.md §0.7 rule 1:
    /// vertices, or ProbTalk3D's 53 scaled parameters), `vertices`, `params` (the
    /// 103-parameter port, rule 2) or `params53`.
    pub space: crate::baselines::TrainSpace,
    /// The corpus's FLAME model (default: the synthetic head in data/): where a vertex-space
    /// baseline's vertices come from (`eval --flame` must name the same) and, with `--lips`,
    /// what the lip-vertex term of stage 1 (`w_lip`, on in `quick`) is computed from.
    pub flame: Option<PathBuf>,
    /// The lip vertex list of `--flame` (one index a line, as `eval --lips`) for the
    /// lip-vertex term (default: the synthetic head's, which only fits the synthetic head).
    pub lips: Option<PathBuf>,
    /// Prepared corpus (default: the synthetic talking corpus in data/).
    pub corpus: Option<PathBuf>,
    /// Model size and recipe: quick (default, ~10 min on 2 cores), tiny, paper.
    pub preset: Preset,
    /// 1, 2 or both.
    pub stage: Stage,
    /// full, no-st, no-qtop, no-st-qtop (Table 2).
    pub variant: Variant,
    /// Speech encoder: auto (whisper-trim when Whisper tiny is found, else logmel), logmel,
    /// whisper (its own 30 s window), whisper-trim, hubert, wav2vec2.
    pub speech: SpeechKind,
    pub speech_weights: Option<PathBuf>,
    /// Text encoder: auto (MiniLM when found, else hashed), minilm, clip, hashed.
    pub text: TextKind,
    pub text_weights: Option<PathBuf>,
    /// flex (CPU) or wgpu (needs the vqvae2/wgpu feature).
    pub backend: vqvae2::Backend,
    /// Epochs of each stage (overrides the preset).
    pub epochs: Option<usize>,
    /// Epochs of stage 2 only (overrides --epochs for stage 2).
    pub epochs2: Option<usize>,
    /// Continue this run directory.
    pub resume: Option<PathBuf>,
    /// A run configuration (JSON or TOML, the format of run.json) instead of the flags.
    pub config: Option<PathBuf>,
    /// Run directory name under --runs (default: derived from corpus, preset and variant).
    pub name: Option<String>,
    pub runs: PathBuf,
    /// Replace a run of the same --name under --runs (without it, an existing run is never
    /// trained over: --resume continues it).
    pub overwrite: bool,
    /// The split; `None` (auto): sentence where the corpus records sentence ranges, else
    /// reference.
    pub split: Option<SplitKind>,
    /// Use a subset of N clips (smoke tests).
    pub max_clips: Option<usize>,
    /// Sentences drawn per clip for training (1 = one fixed sentence per clip; more = a fresh
    /// one per training item, as the reference draws per epoch).
    pub text_variants: usize,
    /// Training crop length in frames (with the matching audio span).
    pub window: usize,
    pub quiet: bool,
}

impl Default for TrainRequest {
    fn default() -> Self {
        Self {
            model: ModelChoice::Vqface,
            beside: None,
            space: crate::baselines::TrainSpace::Reference,
            flame: None,
            lips: None,
            corpus: None,
            preset: Preset::Quick,
            stage: Stage::Both,
            variant: Variant::Full,
            speech: SpeechKind::Auto,
            speech_weights: None,
            text: TextKind::Auto,
            text_weights: None,
            backend: vqvae2::Backend::Flex,
            epochs: None,
            epochs2: None,
            resume: None,
            config: None,
            name: None,
            runs: PathBuf::from(crate::run::DEFAULT_RUNS),
            overwrite: false,
            split: None,
            max_clips: None,
            text_variants: 1,
            window: corpus::batch::DEFAULT_WINDOW,
            quiet: false,
        }
    }
}

impl TrainRequest {
    /// Arguments that train exactly the configuration in `config` into `dir`.
    pub fn from_config(config: &Path, dir: &Path, quiet: bool) -> Self {
        let runs = dir
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("runs"));
        Self {
            config: Some(config.to_path_buf()),
            name: dir.file_name().map(|n| n.to_string_lossy().into_owned()),
            runs,
            quiet,
            ..Self::default()
        }
    }

    /// Refuses the flags that this way of training would not read (set to other than their
    /// defaults), naming them: each was once taken and silently ignored.
    fn check_read(&self) -> Result<()> {
        let d = Self::default();
        let recorded = [
            ("--corpus", self.corpus != d.corpus),
            ("--preset", self.preset != d.preset),
            ("--variant", self.variant != d.variant),
            ("--speech", self.speech != d.speech),
            ("--speech-weights", self.speech_weights != d.speech_weights),
            ("--text", self.text != d.text),
            ("--text-weights", self.text_weights != d.text_weights),
            ("--backend", self.backend != d.backend),
            ("--split", self.split != d.split),
            ("--max-clips", self.max_clips != d.max_clips),
            ("--text-variants", self.text_variants != d.text_variants),
            ("--window", self.window != d.window),
            ("--lips", self.lips != d.lips),
        ];
        let (unread, why): (Vec<(&str, bool)>, &str) = if self.model != ModelChoice::Vqface {
            let mut v = recorded.to_vec();
            v.retain(|(f, _)| *f != "--preset");
            v.extend([
                ("--epochs", self.epochs != d.epochs),
                ("--epochs2", self.epochs2 != d.epochs2),
                ("--stage", self.stage != d.stage),
                ("--resume", self.resume != d.resume),
                ("--config", self.config != d.config),
                ("--name", self.name != d.name),
                ("--overwrite", self.overwrite),
            ]);
            (
                v,
                "when training a baseline: it trains its --preset's recipe on the data and \
                 speech features of the run it is trained beside (--beside)",
            )
        } else {
            let baseline = [
                ("--beside", self.beside != d.beside),
                ("--space", self.space != d.space),
            ];
            if baseline.iter().any(|f| f.1) {
                (
                    baseline.to_vec(),
                    "when training vqface: they are a baseline's (--model)",
                )
            } else if self.resume.is_some() {
                let mut v = recorded.to_vec();
                v.extend([
                    ("--config", self.config != d.config),
                    ("--name", self.name != d.name),
                    ("--flame", self.flame != d.flame),
                    ("--overwrite", self.overwrite),
                ]);
                (
                    v,
                    "with --resume: a resumed run keeps the configuration of its run.json \
                     (--epochs, --epochs2 and --stage apply)",
                )
            } else if self.config.is_some() {
                let mut v = recorded.to_vec();
                v.push(("--flame", self.flame != d.flame));
                (
                    v,
                    "with --config: the file holds them (--epochs, --epochs2, --stage, --name \
                     and --runs apply)",
                )
            } else {
                (Vec::new(), "")
            }
        };
        crate::run::refuse_unread(&unread, why)
    }

    /// `--epochs` and `--epochs2` over `cfg`'s epochs.
    fn apply_epochs(&self, cfg: &mut RunConfig) {
        if let Some(e) = self.epochs {
            cfg.train1.epochs = e;
            cfg.train2.epochs = e;
        }
        if let Some(e) = self.epochs2 {
            cfg.train2.epochs = e;
        }
    }
}

fn resolve(a: &TrainRequest) -> Result<RunConfig> {
    let mut cfg = match &a.config {
        Some(p) => RunConfig::read(p)?,
        None => from_flags(a)?,
    };
    a.apply_epochs(&mut cfg);
    Ok(cfg)
}

/// The run configuration the flags describe.
fn from_flags(a: &TrainRequest) -> Result<RunConfig> {
    crate::encoders::check_speech_weights(
        "--speech-weights",
        a.speech,
        a.speech_weights.as_deref(),
    )?;
    crate::encoders::check_text_weights("--text-weights", a.text, a.text_weights.as_deref())?;
    let corpus = a
        .corpus
        .clone()
        .unwrap_or_else(|| crate::assets::data_dir().join("synthetic_talking_corpus"));
    let stage1 = Stage1Config::preset(a.preset).with_variant(a.variant);
    let stage2 = Stage2Config::preset(a.preset);
    let (train1, train2) = train_configs(a.preset);
    let (augment1, augment2) = augment_configs(a.preset);
    let split = match a.split {
        Some(kind) => kind,
        None => {
            let c = corpus::Corpus::open(&corpus)
                .with_context(|| format!("opening corpus {}", corpus.display()))?;
            if c.index.sentence_split.is_some() {
                SplitKind::Sentence
            } else {
                SplitKind::Reference
            }
        }
    };
    if a.window < 16 {
        bail!("--window {}: at least 16 frames", a.window);
    }
    Ok(RunConfig {
        corpus,
        synthetic: false,
        preset: a.preset,
        split,
        split_seed: corpus::split::REFERENCE_SEED,
        max_clips: a.max_clips,
        speech: a.speech,
        speech_weights: a.speech_weights.clone(),
        text: a.text,
        text_weights: a.text_weights.clone(),
        text_seed: 0,
        text_variants: a.text_variants.max(1),
        backend: a.backend,
        window: a.window,
        subjects: Vec::new(),
        stage1,
        stage2,
        train1,
        train2,
        augment1,
        augment2,
        // Off in every preset: README "Silence" (they did not make the face still on silence).
        pauses: corpus::pauses::Pauses::default(),
        degrade: corpus::degrade::Degrade::default(),
        flame: a.flame.clone(),
        lips: a.lips.clone(),
    })
}

/// Which stages `train` trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    One,
    Two,
    Both,
}

impl Stage {
    /// Whether stage 1 and stage 2 train.
    pub fn trains(self) -> [bool; 2] {
        match self {
            Stage::One => [true, false],
            Stage::Two => [false, true],
            Stage::Both => [true, true],
        }
    }
}

impl std::str::FromStr for Stage {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "1" => Stage::One,
            "2" => Stage::Two,
            "both" => Stage::Both,
            other => bail!("{other:?}: 1, 2 or both"),
        })
    }
}

/// What `train --model` trains: vqface, or a Table 1 baseline beside a vqface run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelChoice {
    Vqface,
    Baseline(BaselineKind),
}

impl std::str::FromStr for ModelChoice {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        if s == "vqface" {
            return Ok(ModelChoice::Vqface);
        }
        s.parse().map(ModelChoice::Baseline).map_err(|_| {
            crate::Error::msg(format!(
                "model {s:?}: one of vqface, {}",
                BaselineKind::names()
            ))
        })
    }
}

/// Trains as the arguments say; returns the run directory.
pub fn train(a: &TrainRequest) -> Result<PathBuf> {
    a.check_read()?;
    if let ModelChoice::Baseline(kind) = a.model {
        return train_baseline(a, kind);
    }
    let started = Instant::now();
    if a.epochs == Some(0) || a.epochs2 == Some(0) {
        bail!("--epochs/--epochs2 0: train at least one epoch");
    }
    let (dir, mut cfg, resume) = match &a.resume {
        Some(dir) => (dir.clone(), resumed_config(a, dir)?, true),
        None => {
            let (dir, cfg) = new_run(a)?;
            (dir, cfg, false)
        }
    };
    let stages = a.stage.trains();
    let device = cfg.backend.device().map_err(Error::msg)?;
    // A folder this call makes is removed again if training fails before it is a run.
    let made = NewFolder::create(&dir)?;
    // One training process per run directory, for as long as it trains.
    let lock = vqvae2::train::RunLock::acquire(&dir)?;
    let mut data = Prepared::load(&cfg, &dir, &device, stages[1], a.quiet)?;
    if stages[1] {
        data.add_pauses(&cfg, &device, a.quiet)?;
        data.add_degraded(&cfg, &device, a.quiet)?;
    }
    if stages[0] && cfg.stage1.w_lip > 0.0 {
        data.lip_metric = Some(lip_metric(cfg.flame.as_deref(), cfg.lips.as_deref())?);
    }
    cfg.synthetic = data.corpus.index.synthetic;
    cfg.subjects = data.identity.subjects.clone();
    cfg.stage1.n_ids = data.identity.len().max(1);
    cfg.stage1.text_dim = data.text_dim;
    cfg.stage2.speech_dim = data.speech_dim;
    write_run_json(&dir, &cfg)?;
    made.keep();
    let _lock = lock;
    announce(&dir, &cfg, &data);
    let opts = RunOptions {
        resume,
        quiet: a.quiet,
        ..RunOptions::default()
    };
    train_stages(&dir, &cfg, &data, &device, stages, &opts)?;
    // Training time for Table 1's speed column (accumulated over resumed calls).
    let seconds =
        crate::baselines::read_timing(&dir).unwrap_or(0.0) + started.elapsed().as_secs_f64();
    crate::assets::write_file(
        &dir.join("timing.json"),
        &serde_json::to_vec_pretty(
            &serde_json::json!({"train_seconds": seconds, "preset": cfg.preset}),
        )?,
    )?;
    eprintln!(
        "trained in {:.1} min; evaluate with `cargo run --release -p cli -- eval --table1 --run {}`",
        started.elapsed().as_secs_f64() / 60.0,
        dir.display()
    );
    Ok(dir)
}

/// The configuration of the run in `dir` to resume: its run.json with the request's epochs
/// (more epochs may be asked of a resumed run; nothing else changes).
fn resumed_config(a: &TrainRequest, dir: &Path) -> Result<RunConfig> {
    let mut cfg = RunConfig::read(&dir.join("run.json"))
        .with_context(|| format!("{}: not a run directory", dir.display()))?;
    a.apply_epochs(&mut cfg);
    // Fewer epochs than a stage already trained would silently do nothing.
    for (stage, want) in [("stage1", cfg.train1.epochs), ("stage2", cfg.train2.epochs)] {
        let done = trained_epochs(&dir.join(stage));
        if done > want {
            bail!(
                "{}: {stage} has already trained {done} epochs; --epochs {want} would not \
                 continue it (ask for more than {done})",
                dir.display()
            );
        }
    }
    Ok(cfg)
}

/// Says on standard error what the run trains on (a synthetic corpus says so) and with which
/// encoders, and the first training clip's sentence.
fn announce(dir: &Path, cfg: &RunConfig, data: &Prepared) {
    let label = if cfg.synthetic {
        "SYNTHETIC corpus"
    } else {
        "corpus"
    };
    eprintln!(
        "run {}: {label} {} ({} split: {} train / {} val / {} test / {} unseen-voice clips), preset {}, variant {}, text {}, speech {}, backend {}",
        dir.display(),
        cfg.corpus.display(),
        cfg.split.name(),
        data.split.train.len(),
        data.split.val.len(),
        data.split.test.len(),
        data.split.unseen.len(),
        cfg.preset,
        cfg.stage1.variant.name(),
        cfg.text,
        cfg.speech,
        cfg.backend
    );
    if let Some(&c) = data.split.train.first() {
        eprintln!(
            "text for {}: {:?}",
            data.corpus.clips()[c].name,
            data.sentences[c]
        );
    }
}

/// Stage 1 and/or stage 2 (`stages`) of the run in `dir`, each with its loss curve.
fn train_stages(
    dir: &Path,
    cfg: &RunConfig,
    data: &Prepared,
    device: &burn::tensor::Device,
    stages: [bool; 2],
    opts: &RunOptions,
) -> Result<()> {
    let s1 = RunDir::new(dir.join("stage1"));
    if stages[0] {
        vqvae2::train::train_stage1(&s1, &cfg.stage1, &cfg.train1, data, device, opts)?;
        let png = crate::plot::loss_curve(&s1.root, "stage 1 loss")?;
        eprintln!(
            "stage 1: {} (log {}, curve {})",
            s1.root.display(),
            s1.log().display(),
            png.display()
        );
    }
    if stages[1] {
        let ckpt = checkpoint(&s1.root)?;
        let stage1 = vqvae2::train::load_stage1(&ckpt, &cfg.stage1, device)?;
        let s2 = RunDir::new(dir.join("stage2"));
        let frozen = vqvae2::train::FrozenStage1 {
            config: &cfg.stage1,
            model: &stage1,
        };
        vqvae2::train::train_stage2(&s2, frozen, &cfg.stage2, &cfg.train2, data, device, opts)?;
        let png = crate::plot::loss_curve(&s2.root, "stage 2 loss")?;
        eprintln!(
            "stage 2: {} (frozen stage 1 from {}; curve {})",
            s2.root.display(),
            ckpt.display(),
            png.display()
        );
    }
    Ok(())
}

/// `train --model NAME`: a baseline beside a vqface run (resumed when already started).
fn train_baseline(a: &TrainRequest, kind: BaselineKind) -> Result<PathBuf> {
    // Before any data is loaded: a representation the model lacks is refused at once.
    let space = a.space.of(kind);
    crate::baselines::check_space(kind, space)?;
    let run = match &a.beside {
        Some(r) => r.clone(),
        None => crate::run::newest_run(&a.runs)?,
    };
    let cfg = RunConfig::read(&run.join("run.json"))
        .with_context(|| format!("{}: not a vqface run directory (--beside)", run.display()))?;
    let device = cfg.backend.device().map_err(crate::Error::msg)?;
    let model = crate::assets::load_flame(a.flame.as_deref())?;
    let data = Prepared::load(&cfg, &run, &device, true, a.quiet)?;
    let layer = flame::FlameLayer::new(&model, &device);
    let beside = crate::baselines::Beside {
        run: &run,
        data: &data,
        cfg: &cfg,
        layer: &layer,
        device: &device,
    };
    use crate::baselines::Plan;
    let t = crate::baselines::train(kind, space, &Plan::of(a.preset), &beside, a.quiet)?;
    eprintln!(
        "{}: trained in {:.1} min beside {} ({}); measure with `cargo run --release -p cli -- eval --table1 --baselines --baseline-models {} --baseline-space {} --run {}`",
        crate::baselines::label(kind, space),
        t.seconds / 60.0,
        run.display(),
        t.dir.display(),
        kind,
        if space == crate::baselines::Space::Params {
            "params"
        } else {
            "reference"
        },
        run.display()
    );
    Ok(t.dir)
}

/// Epochs a stage directory's `state.json` says were completed (0 if none).
fn trained_epochs(stage_dir: &Path) -> usize {
    std::fs::read(stage_dir.join("state.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["epoch"].as_u64())
        .unwrap_or(0) as usize
}

/// A new run's folder and configuration: the flags (or `--config`) with "auto" encoders
/// resolved, so the run records what it used, in a folder that is not a run already.
fn new_run(a: &TrainRequest) -> Result<(PathBuf, RunConfig)> {
    let mut cfg = resolve(a)?;
    let stem = cfg
        .corpus
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = a.name.clone().unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        format!("{stem}-{}-{}-{secs}", cfg.preset, cfg.stage1.variant.name())
    });
    // Resolve "auto" encoders now, so the run records what it used.
    let device = cfg.backend.device().map_err(Error::msg)?;
    cfg.text = text_encoder(cfg.text, cfg.text_weights.as_deref(), &device)?.0;
    if cfg.text == TextKind::Minilm && cfg.text_weights.is_none() {
        cfg.text_weights = Some(default_minilm_dir());
    }
    if cfg.speech == SpeechKind::Auto && default_whisper_dir().join("model.bin").is_file() {
        cfg.speech_weights = Some(default_whisper_dir());
    }
    cfg.speech = speech_encoder(cfg.speech, cfg.speech_weights.as_deref(), &device)?.0;
    check_run_name(&name)?;
    let dir = a.runs.join(name);
    check_new_run_dir(&dir, a.overwrite)?;
    Ok((dir, cfg))
}

/// Refuses to train a new run into `dir` when it is a run already (unless `overwrite`, which
/// removes it first) or a symbolic link (which would write the run somewhere else).
fn check_new_run_dir(dir: &Path, overwrite: bool) -> Result<()> {
    let meta = std::fs::symlink_metadata(dir);
    if meta.as_ref().is_ok_and(|m| m.file_type().is_symlink()) {
        bail!(
            "{}: a symbolic link; a new run is written only into a folder of its own under              --runs (choose another --name)",
            dir.display()
        );
    }
    if meta.as_ref().is_ok_and(|m| !m.is_dir()) {
        bail!(
            "{}: a file, not a run folder (choose another --name)",
            dir.display()
        );
    }
    if !dir.join("run.json").exists() {
        return Ok(());
    }
    if !overwrite {
        bail!(
            "{}: already a run; continue it with `train --resume {}`, choose another --name,              or replace it with --overwrite",
            dir.display(),
            dir.display()
        );
    }
    eprintln!("--overwrite: removing the run {}", dir.display());
    std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))
}

/// A folder made for a new run, removed again on drop unless [`NewFolder::keep`] was called
/// (so a run that fails before training, on `--max-clips 0` or a bad corpus, leaves nothing).
struct NewFolder(Option<PathBuf>);

impl NewFolder {
    fn create(dir: &Path) -> Result<Self> {
        let existed = dir.exists();
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self((!existed).then(|| dir.to_path_buf())))
    }

    fn keep(mut self) {
        self.0 = None;
    }
}

impl Drop for NewFolder {
    fn drop(&mut self) {
        if let Some(d) = self.0.take() {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// A run name is one folder under `--runs`: letters, digits, `-`, `_` and `.`, not starting
/// with `.` (so `..` and `a/b` cannot leave it).
fn check_run_name(name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 200
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !ok {
        bail!(
            "--name {name:?}: a run name is one folder under --runs (letters, digits, '-', '_', \
             '.'; not starting with '.'; at most 200 characters)"
        );
    }
    Ok(())
}

fn write_run_json(dir: &Path, cfg: &RunConfig) -> Result<()> {
    let json = serde_json::to_vec_pretty(cfg)?;
    crate::assets::write_file(&dir.join("run.json"), &json)
}

/// The lip-vertex metric of stage 1's lip term (`flame::lip_metric::vertex_metric`): of
/// `--flame` and its `--lips`, or of the synthetic head and its lip list.
fn lip_metric(flame: Option<&Path>, lips: Option<&Path>) -> Result<Vec<f32>> {
    if flame.is_some() && lips.is_none() {
        bail!(
            "--flame needs --lips: the lip-vertex term of stage 1 (w_lip > 0) is measured on \
             that model's lip vertices (or set w_lip to 0 in a --config run file)"
        );
    }
    let model = crate::assets::load_flame(flame)?;
    let path = lips
        .map(Path::to_path_buf)
        .unwrap_or_else(|| crate::assets::synthetic_region("lips"));
    let verts = flame::Regions::read_index_file(&path, model.n_verts)?;
    eprintln!(
        "lip-vertex term: {} lip vertices of {} ({})",
        verts.len(),
        model.source,
        path.display()
    );
    Ok(flame::lip_metric::vertex_metric(&model, &verts)?)
}

#[cfg(test)]
mod tests {
    /// `--epochs` with `--config` trains that many epochs; it was read for flags and
    /// `--resume` only, and the file's epochs were trained.
    #[test]
    fn epochs_apply_to_a_run_configuration_file_too() {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../cli/tests/fixtures/tiny_run.json");
        let saved = crate::run::RunConfig::read(&file).unwrap();
        let mut a = super::TrainRequest::from_config(&file, std::path::Path::new("runs/x"), true);
        a.epochs = Some(saved.train1.epochs + 3);
        a.epochs2 = Some(2);
        let cfg = super::resolve(&a).unwrap();
        assert_eq!(cfg.train1.epochs, saved.train1.epochs + 3);
        assert_eq!(cfg.train2.epochs, 2);
        assert_eq!(cfg.stage1, saved.stage1);
    }

    #[test]
    fn the_lip_metric_is_the_synthetic_head_s_by_default_and_flame_needs_lips() {
        let m = super::lip_metric(None, None).unwrap();
        let head = crate::assets::load_flame(None).unwrap();
        let lips =
            flame::Regions::read_index_file(&crate::assets::synthetic_region("lips"), head.n_verts)
                .unwrap();
        assert_eq!(m, flame::lip_metric::vertex_metric(&head, &lips).unwrap());
        let e = super::lip_metric(Some(&crate::assets::default_model_path()), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--flame needs --lips"), "{e}");
    }
}
