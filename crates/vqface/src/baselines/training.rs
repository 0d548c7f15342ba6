//! Training a baseline beside a run: the motion it learns, each preset's recipe and
//! sizes, and the stages of each kind.

use super::*;

/// Per-frame motion of clip `c` as baseline `name` in `space` learns it: its parameters
/// (ProbTalk3D: scaled), or its vertices minus its neutral face (FLAME with the clip's shape,
/// zero expression and pose — §0.2's template).
pub fn clip_motion(
    data: &Prepared,
    layer: &FlameLayer,
    c: usize,
    kind: BaselineKind,
    space: Space,
) -> Result<Vec<f32>> {
    match space {
        Space::Params if kind == BaselineKind::ProbTalk3D => {
            Ok(Params::All103.scale(&data.faces[c]))
        }
        Space::Params => Ok(data.faces[c].clone()),
        Space::Params53 => Ok(Params::Reference53.scale(&data.faces[c])),
        Space::Vertices => {
            let mut v = layer.decode_sequence_host(&data.faces[c], &data.shapes[c])?;
            let neutral =
                layer.decode_sequence_host(&vec![0.0; corpus::FRAME_DIM], &data.shapes[c])?;
            for frame in v.chunks_exact_mut(neutral.len()) {
                for (x, n) in frame.iter_mut().zip(&neutral) {
                    *x -= n;
                }
            }
            Ok(v)
        }
    }
}

pub(super) fn motion_dim(space: Space, layer: &FlameLayer) -> usize {
    match space {
        Space::Params => corpus::FRAME_DIM,
        Space::Params53 => 53,
        Space::Vertices => layer.n_verts() * 3,
    }
}

/// Where a vertex-space baseline's motion scale is kept.
pub(super) const SCALE_FILE: &str = "motion_scale.json";

/// Whether baseline `kind` in `space` keeps a motion scale (`motion_scale.json`): what its
/// vertex offsets are divided by in training and multiplied by in generation. `quick` and
/// `tiny` scale them to unit RMS (the fix for the vertex-space two-term and diffusion models,
/// see [`recipe`]); `paper` records 1, the references' own units. CodeTalker's
/// stage-1 loss weighs an L1 on offsets of ~1 mm against a VQ term on unit-scale latents, and
/// FaceDiffuser's unit noise would drown ~1 mm offsets at every step (ᾱ₀'s noise alone is
/// 6 mm); scaled, both terms and the diffusion's signal-to-noise are what the references see on
/// their own data scales. FaceFormer (one MSE under Adam, which is scale-invariant) and the
/// parameter spaces keep their units.
pub(super) fn scales_motion(kind: BaselineKind, space: Space) -> bool {
    space == Space::Vertices
        && matches!(
            kind.trained_as(),
            BaselineKind::CodeTalker | BaselineKind::BFaceDiffuser | BaselineKind::FaceDiffuser
        )
}

pub(super) fn read_scale(dir: &Path) -> Option<f32> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(SCALE_FILE)).ok()?).ok()?;
    Some(v["scale"].as_f64()? as f32).filter(|s| s.is_finite() && *s > 0.0)
}

/// Root mean square of every value (1 when there are none or all are zero).
pub(super) fn rms<'a>(clips: impl Iterator<Item = &'a Vec<f32>>) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for c in clips {
        sum += c.iter().map(|x| (*x as f64).powi(2)).sum::<f64>();
        n += c.len();
    }
    let r = (sum / n.max(1) as f64).sqrt() as f32;
    if r > 0.0 { r } else { 1.0 }
}

/// How a baseline is trained: the sizes and the recipe of each stage.
pub(super) struct Recipe {
    /// The motion prior's recipe (two-stage models).
    pub(super) stage1: Option<TrainConfig>,
    pub(super) stage2: TrainConfig,
    /// Training crops' length cap (`None`: whole clips).
    pub(super) crop: Option<usize>,
}

impl Recipe {
    /// The recipe with every stage seeded from `seed` (initialisation, data order, crops and
    /// dropout); `None` keeps the recipe's own seeds.
    pub(super) fn seeded(mut self, seed: Option<u64>) -> Self {
        if let Some(s) = seed {
            self.stage2.seed = s;
            if let Some(p) = self.stage1.as_mut() {
                p.seed = s;
            }
        }
        self
    }

    /// The recipe under a time budget of `seconds` for all stages: split between a prior and
    /// its model in proportion to the recipe's epochs, each stage stopping when its share
    /// runs out ([`TrainConfig::time_budget_s`]) under a cap of 50× its epochs (the rates of
    /// `quick` are constant, so where a stage stops changes nothing else). `None` keeps it.
    pub(super) fn within(mut self, seconds: Option<f64>) -> Self {
        let Some(total) = seconds else { return self };
        let e2 = self.stage2.epochs as f64;
        let e1 = self.stage1.as_ref().map_or(0.0, |p| p.epochs as f64);
        for (stage, e) in self
            .stage1
            .iter_mut()
            .map(|p| (p, e1))
            .chain([(&mut self.stage2, e2)])
        {
            stage.time_budget_s = Some(total * e / (e1 + e2));
            stage.epochs *= 50;
        }
        self
    }
}

pub(super) fn constant(epochs: usize, batch: usize, lr: f64) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: batch,
        lr_init: lr,
        lr_schedule: LrSchedule::Constant,
        log_every: 10,
        ..TrainConfig::default()
    }
}

/// Each baseline's recipe. `paper` is the reference's, one whole clip per step (BASELINES.md
/// §1.4, §2.3/2.5, §3.5, §4.2/4.3): Adam at constant rates, except CodeTalker's stage 1
/// (AdamW, weight decay 0.01, ×0.5 every 20 epochs) and ProbTalk3D (betas 0.9/0.98, ε 1e-9,
/// AdamW with decay 0.01 for its prior, early stopping with patience 5 under the 201-epoch
/// cap). `quick` fits the 2-core machine's 10-minute
/// budget per baseline: 8 clips a step (FaceFormer end-padded; the others as equal-length
/// crops of at most 64 frames, since their stacks have no masks), larger constant rates for
/// the fewer, larger steps, the epochs below (measured to fit), and CodeTalker's and
/// FaceDiffuser's vertex offsets learnt at unit RMS ([`scales_motion`]; in every preset).
pub(super) fn recipe(kind: BaselineKind, preset: Preset, space: Space) -> Recipe {
    use BaselineKind::{
        BFaceDiffuser, CodeTalker, CodeTalkerNd, FaceDiffuser, FaceFormer, ProbTalk3D,
    };
    let vertices = space == Space::Vertices;
    let r = match (kind, preset) {
        (FaceFormer, Preset::Paper) => (None, constant(100, 1, 1e-4), None),
        (FaceFormer, Preset::Quick) => (
            None,
            constant(if vertices { 30 } else { 60 }, 8, 1e-3),
            None,
        ),
        (CodeTalker | CodeTalkerNd, Preset::Paper) => {
            let prior = TrainConfig {
                weight_decay: Some(0.01),
                lr_schedule: LrSchedule::Step {
                    every: 20,
                    gamma: 0.5,
                },
                ..constant(200, 1, 1e-4)
            };
            (Some(prior), constant(100, 1, 1e-4), None)
        }
        (CodeTalker | CodeTalkerNd, Preset::Quick) => {
            let e = if vertices { 10 } else { 30 };
            (Some(constant(e, 8, 1e-3)), constant(e, 8, 1e-3), Some(64))
        }
        (FaceDiffuser, Preset::Paper) => (None, constant(50, 1, 1e-4), None),
        (BFaceDiffuser, Preset::Paper) => (None, constant(100, 1, 1e-4), None),
        // The GRU runs frame by frame (autodiff per step): 32-frame crops.
        (FaceDiffuser | BFaceDiffuser, Preset::Quick) => (
            None,
            constant(if vertices { 16 } else { 60 }, 8, 1e-3),
            Some(32),
        ),
        (ProbTalk3D, Preset::Paper) => {
            let probtalk = |epochs, lr| TrainConfig {
                betas: [0.9, 0.98],
                eps: 1e-9,
                patience: Some(5),
                ..constant(epochs, 1, lr)
            };
            let prior = TrainConfig {
                weight_decay: Some(0.01),
                seed: 1234,
                ..probtalk(201, 1e-4)
            };
            (Some(prior), probtalk(201, 1e-5), None)
        }
        (ProbTalk3D, Preset::Quick) => {
            (Some(constant(60, 8, 1e-3)), constant(30, 8, 3e-4), Some(64))
        }
        (_, Preset::Tiny) => (
            // A smoke-test size for tests.
            kind.has_prior().then(|| constant(2, 4, 1e-3)),
            constant(2, 4, 1e-3),
            Some(16),
        ),
    };
    Recipe {
        stage1: r.0,
        stage2: r.1,
        crop: r.2,
    }
}

/// The `quick` / `tiny` width of the §0.4 stacks, or `None` for the reference's.
pub(super) fn small_stack(preset: Preset, base: &StackConfig) -> StackConfig {
    match preset {
        Preset::Quick => StackConfig {
            hidden: 128,
            heads: 4,
            ff: 192,
            layers: 2,
            ..base.clone()
        },
        Preset::Tiny => StackConfig {
            hidden: 32,
            heads: 2,
            ff: 48,
            layers: 1,
            ..base.clone()
        },
        Preset::Paper => base.clone(),
    }
}

/// FaceFormer's sizes for a run's data (3DMEAD benchmark sizes: d 64, 4 heads, period 25).
pub fn faceformer_config(
    data: &Prepared,
    cfg: &RunConfig,
    preset: Preset,
    motion_dim: usize,
) -> FaceFormerConfig {
    FaceFormerConfig {
        // `quick`: the incremental loop for training (see FaceFormerConfig).
        incremental_training: preset != Preset::Paper,
        ..FaceFormerConfig::new(data.speech_dim, 1, cfg.stage1.n_ids, motion_dim)
    }
}

/// CodeTalker's sizes: the reference's for `paper`; `quick` keeps the 16 components per
/// frame and the 256-code codebook at width 128 (components of 8), 2 + 2 prior blocks and a
/// 2-layer stage-2 decoder of d 128.
pub fn codetalker_config(
    data: &Prepared,
    cfg: &RunConfig,
    preset: Preset,
    motion_dim: usize,
) -> CodeTalkerConfig {
    let mut c = CodeTalkerConfig::new(data.speech_dim, 1, cfg.stage1.n_ids, motion_dim);
    if preset != Preset::Paper {
        c.prior.stack = small_stack(preset, &c.prior.stack);
        c.prior.code_width = c.prior.stack.hidden / 16;
        c.feature_dim = c.prior.stack.hidden;
        c.layers = c.prior.stack.layers;
        // The style init `quick`'s published rows were measured with (docs/baselines.md).
        c.style_normal_init = false;
    }
    c
}

/// The width of [`condition`]'s vector for the emotion-conditioned baselines: the run's
/// subjects one-hot (at least one value), then 8 emotions and 3 levels one-hot.
pub(super) fn style_width(cfg: &RunConfig) -> usize {
    cfg.stage1.n_ids.max(1) + 11
}

/// ProbTalk3D's sizes: the reference's for `paper`; `quick` width 128 with codes of 64 (two
/// rows per frame's worth of latent, as 256/128 in the reference), 2 + 2 prior blocks and 4
/// predictor blocks, sampled at the reference's temperature per code dimension (τ = 0.1 for
/// codes of 64; [`ProbTalk3DConfig::tau_per_dimension`]).
pub fn probtalk3d_config(
    data: &Prepared,
    cfg: &RunConfig,
    preset: Preset,
    params: Params,
) -> ProbTalk3DConfig {
    let mut c = ProbTalk3DConfig::new(data.speech_dim, 1, style_width(cfg), params);
    if preset != Preset::Paper {
        c.prior.stack = small_stack(preset, &c.prior.stack);
        c.prior.code_width = c.prior.stack.hidden / 2;
        c.predictor = StackConfig {
            layers: 2 * c.prior.stack.layers,
            ..c.prior.stack.clone()
        };
        c.tau = c.tau_per_dimension();
    }
    c
}

/// FaceDiffuser's sizes, 1000 steps. ProbTalk3D's 3DMEAD variant ([`BaselineKind::FaceDiffuser`]):
/// style on the audio tokens, DDIM from step 99, L = GRU 256 for `paper`. The benchmark's
/// ([`BaselineKind::BFaceDiffuser`]): the identity one-hot on the GRU output, L = GRU 512 and
/// DDPM over all steps for `paper`. `quick`: L = GRU 128 and DDIM from step 99 for both (a
/// tenth of DDPM's denoiser calls per sample: the 2-core budget).
pub fn facediffuser_config(
    kind: BaselineKind,
    data: &Prepared,
    cfg: &RunConfig,
    preset: Preset,
    motion_dim: usize,
) -> FaceDiffuserConfig {
    let benchmark = kind == BaselineKind::BFaceDiffuser;
    let style = match benchmark {
        true => cfg.stage1.n_ids.max(1),
        false => style_width(cfg),
    };
    let mut c = FaceDiffuserConfig::new(data.speech_dim, 1, style, motion_dim);
    if benchmark {
        c.style_placement = baselines::facediffuser::StylePlacement::GruOutput;
        if preset == Preset::Paper {
            c.sampler = baselines::diffusion::Sampler::Ddpm;
        }
    }
    let width = match preset {
        Preset::Paper if benchmark => 512,
        Preset::Paper => 256,
        Preset::Quick => 128,
        Preset::Tiny => 16,
    };
    c.latent = width;
    c.gru_width = width;
    // The GRU init `quick`'s published rows were measured with (docs/baselines.md).
    // (B-FaceDiffuser came after them: the reference's init at every preset.)
    c.gru_torch_init = preset == Preset::Paper || benchmark;
    c
}

/// What `train` did.
pub struct Trained {
    pub dir: PathBuf,
    pub seconds: f64,
}

/// What a baseline trains on: the vqface run it is trained beside, with that run's prepared
/// data (corpus, split, speech features), configuration, FLAME layer (vertex space: the
/// clips decoded through the model `eval` measures with) and device.
pub struct Beside<'a> {
    pub run: &'a Path,
    pub data: &'a Prepared,
    pub cfg: &'a RunConfig,
    pub layer: &'a FlameLayer,
    pub device: &'a Device,
}

/// How a baseline is trained: the preset's recipe, from a seed (`None`: the recipe's own;
/// see [`seeded_dir`]), under a time budget or the recipe's epochs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    pub preset: Preset,
    pub seed: Option<u64>,
    /// Training seconds for all stages together ([`Recipe::within`]); `None`: the recipe's
    /// epochs.
    pub budget_s: Option<f64>,
}

impl Plan {
    /// The preset's recipe as it is.
    pub fn of(preset: Preset) -> Self {
        Self {
            preset,
            seed: None,
            budget_s: None,
        }
    }
}

/// A time budget for training every stage of a baseline (`eval --baseline-budget`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Budget {
    /// This many minutes.
    Minutes(f64),
    /// The vqface run's own training time (its `timing.json`): equal budgets.
    Run,
}

impl Budget {
    /// The budget in seconds beside `run`.
    pub fn seconds(self, run: &Path) -> Result<f64> {
        match self {
            Budget::Minutes(m) => Ok(m * 60.0),
            Budget::Run => {
                let path = run.join("timing.json");
                let v: serde_json::Value = std::fs::read(&path)
                    .ok()
                    .and_then(|b| serde_json::from_slice(&b).ok())
                    .with_context(|| format!("{}: no training time to match", path.display()))?;
                let s = v["train_seconds"].as_f64().filter(|s| *s > 0.0);
                s.with_context(|| format!("{}: no positive train_seconds", path.display()))
            }
        }
    }
}

impl std::str::FromStr for Budget {
    type Err = crate::Error;

    /// `run` or a positive number of minutes.
    fn from_str(s: &str) -> Result<Self> {
        if s == "run" {
            return Ok(Budget::Run);
        }
        match s.parse::<f64>() {
            Ok(m) if m > 0.0 && m.is_finite() => Ok(Budget::Minutes(m)),
            _ => bail!("{s:?}: minutes (a positive number) or `run` (the run's own training time)"),
        }
    }
}

/// Trains baseline `kind` in `space` beside a run as `plan` says, continuing a run already
/// started there (exact resume; a two-stage model's prior in `stage1/`). Writes
/// `timing.json` (wall-clock training seconds, accumulated over calls, the preset, the seed
/// and the budget) and the loss curve.
pub fn train(
    kind: BaselineKind,
    space: Space,
    plan: &Plan,
    at: &Beside<'_>,
    quiet: bool,
) -> Result<Trained> {
    check_space(kind, space)?;
    // CodeTalker-ND samples CodeTalker's model: training it is training that.
    let kind = kind.trained_as();
    let (preset, seed) = (plan.preset, plan.seed);
    let recipe = recipe(kind, preset, space)
        .seeded(seed)
        .within(plan.budget_s);
    let started = Instant::now();
    let out = seeded_dir(at.run, kind, space, seed);
    let motion = training_motion(kind, space, preset, at, &out)?;
    let cond: Vec<Vec<f32>> = (at.data.corpus.clips().iter())
        .map(|m| {
            let id = identity_vector(at.cfg, Some(&m.subject));
            condition(kind, id, Some((m.emotion, m.intensity)))
        })
        .collect();
    let clips = Clips {
        speech: &at.data.speech,
        speech_dim: at.data.speech_dim,
        motion: &motion,
        motion_dim: motion_dim(space, at.layer),
        frames: &at.data.frames,
        identity: &cond,
        train: &at.data.split.train,
        val: &at.data.split.val,
    };
    let opts = RunOptions {
        quiet,
        ..RunOptions::default()
    };
    let fit = Fit {
        clips: &clips,
        device: at.device,
        opts: &opts,
        root: RunDir::new(&out),
        prior: RunDir::new(out.join("stage1")),
        recipe: &recipe,
        autodiff: at.device.clone().autodiff(),
    };
    fit.kind(kind, space, preset, at)?;
    let seconds = started.elapsed().as_secs_f64();
    let previous = read_timing(&out).unwrap_or(0.0);
    crate::assets::write_file(
        &out.join("timing.json"),
        &serde_json::to_vec_pretty(&serde_json::json!({
            "train_seconds": previous + seconds,
            "preset": preset,
            "space": space.name(),
            "seed": recipe.stage2.seed,
            "budget_seconds": plan.budget_s,
        }))?,
    )?;
    crate::plot::loss_curve(&out, &format!("{} loss", label(kind, space)))?;
    if fit.prior.root.exists() {
        crate::plot::loss_curve(
            &fit.prior.root,
            &format!("{} motion prior loss", label(kind, space)),
        )?;
    }
    Ok(Trained { dir: out, seconds })
}

/// Every training and validation clip's motion as `kind` in `space` learns it, scaled to unit
/// RMS where [`scales_motion`] (the scale kept in `out`, so a resumed run keeps its own).
pub(super) fn training_motion(
    kind: BaselineKind,
    space: Space,
    preset: Preset,
    at: &Beside<'_>,
    out: &Path,
) -> Result<Vec<Vec<f32>>> {
    let data = at.data;
    let mut motion = vec![Vec::new(); data.faces.len()];
    for &c in data.split.train.iter().chain(&data.split.val) {
        motion[c] = clip_motion(data, at.layer, c, kind, space)?;
    }
    if scales_motion(kind, space) {
        let scale = match read_scale(out) {
            Some(s) => s,
            // The references learn offsets in their own units.
            None if preset == Preset::Paper => write_scale(out, 1.0)?,
            None => write_scale(out, rms(data.split.train.iter().map(|&c| &motion[c])))?,
        };
        for m in &mut motion {
            m.iter_mut().for_each(|x| *x /= scale);
        }
    }
    Ok(motion)
}

/// Records `scale` as a baseline's motion scale in `out`; `scale`.
fn write_scale(out: &Path, s: f32) -> Result<f32> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::assets::write_file(
        &out.join(SCALE_FILE),
        &serde_json::to_vec_pretty(&serde_json::json!({ "scale": s }))?,
    )?;
    Ok(s)
}

/// What every stage's training shares: the clips, the device and the run options.
pub(super) struct Fit<'a> {
    pub(super) clips: &'a Clips<'a>,
    pub(super) device: &'a Device,
    pub(super) opts: &'a RunOptions,
    /// The model's folder, and its motion prior's (`stage1/`).
    pub(super) root: RunDir,
    pub(super) prior: RunDir,
    pub(super) recipe: &'a Recipe,
    /// The device's autodiff twin, made once (models to train are initialised on it).
    pub(super) autodiff: Device,
}

impl Fit<'_> {
    /// Trains (or resumes) `kind`'s stages.
    pub(super) fn kind(
        &self,
        kind: BaselineKind,
        space: Space,
        preset: Preset,
        at: &Beside<'_>,
    ) -> Result<()> {
        let (data, cfg, md) = (at.data, at.cfg, self.clips.motion_dim);
        let stage2 = &self.recipe.stage2;
        match kind {
            BaselineKind::FaceFormer => {
                let config = faceformer_config(data, cfg, preset, md);
                train_faceformer(
                    &self.root,
                    &config,
                    stage2,
                    self.clips,
                    self.device,
                    &self.opts.resuming(true),
                )?;
            }
            BaselineKind::BFaceDiffuser | BaselineKind::FaceDiffuser => {
                let config = facediffuser_config(kind, data, cfg, preset, md);
                check(config.validate())?;
                let model = config.init(self.seeded(stage2.seed));
                let schedule = baselines::diffusion::Schedule::cosine(config.steps);
                let objective = FaceDiffuserObjective {
                    config,
                    with: schedule,
                    crop: self.recipe.crop,
                };
                self.run(&self.root, objective, model, stage2)?;
            }
            BaselineKind::CodeTalker | BaselineKind::CodeTalkerNd => {
                let c = codetalker_config(data, cfg, preset, md);
                let frozen = self.prior(&c.prior, PriorLoss::CodeTalker)?;
                check(c.validate())?;
                let model = c.init(self.seeded(stage2.seed));
                let objective = CodeTalkerObjective {
                    config: c,
                    with: frozen,
                    crop: self.recipe.crop,
                };
                self.run(&self.root, objective, model, stage2)?;
            }
            BaselineKind::ProbTalk3D => {
                let c = probtalk3d_config(data, cfg, preset, params_of(space));
                let loss = PriorLoss::ProbTalk3D {
                    expressions: c.params.expressions(),
                };
                let frozen = self.prior(&c.prior, loss)?;
                check(c.validate())?;
                let model = c.init(self.seeded(stage2.seed));
                let objective = ProbTalk3DObjective {
                    config: c,
                    with: frozen,
                    crop: self.recipe.crop,
                };
                self.run(&self.root, objective, model, stage2)?;
            }
        }
        Ok(())
    }

    /// Trains the motion prior of a two-stage baseline (unless done) and freezes it.
    pub(super) fn prior(
        &self,
        config: &baselines::prior::PriorConfig,
        loss: PriorLoss,
    ) -> Result<Frozen> {
        check(config.validate())?;
        let stage1 = self.recipe.stage1.as_ref().unwrap_or(&self.recipe.stage2);
        if !stage_done(&self.prior, stage1.epochs) {
            let model = config.init(self.seeded(stage1.seed));
            let objective = PriorObjective {
                config: config.clone(),
                with: loss,
                crop: self.recipe.crop,
            };
            self.run(&self.prior, objective, model, stage1)?;
        }
        let prior = load_module(&self.prior.last_model(), config.init(self.device))?;
        Ok(Frozen::new(&prior, self.device))
    }

    /// The autodiff device, seeded.
    pub(super) fn seeded(&self, seed: u64) -> &Device {
        self.autodiff.seed(seed);
        &self.autodiff
    }

    /// Trains (or resumes) `model` against `objective` in `dir`.
    pub(super) fn run<O: baselines::train::Objective>(
        &self,
        dir: &RunDir,
        objective: O,
        model: O::Model,
        recipe: &TrainConfig,
    ) -> Result<()> {
        fit_objective(
            dir,
            objective,
            model,
            recipe,
            self.clips,
            self.device,
            &self.opts.resuming(true),
        )?;
        Ok(())
    }
}

/// A configuration's `validate()` as the crate's error.
pub(super) fn check(r: std::result::Result<(), String>) -> Result<()> {
    r.map_err(crate::Error::msg)
}

pub(super) fn params_of(space: Space) -> Params {
    if space == Space::Params53 {
        Params::Reference53
    } else {
        Params::All103
    }
}

/// Whether the run in `dir` has trained `epochs` epochs.
pub(super) fn stage_done(dir: &RunDir, epochs: usize) -> bool {
    std::fs::read(dir.state())
        .ok()
        .and_then(|b| serde_json::from_slice::<vqvae2::train::RunState>(&b).ok())
        .is_some_and(|s| s.epoch >= epochs || s.stopped_early || s.out_of_time)
}

/// Training seconds a run directory's `timing.json` records.
pub fn read_timing(dir: &Path) -> Option<f64> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("timing.json")).ok()?).ok()?;
    v.get("train_seconds")?.as_f64()
}

/// Whether baseline `kind` in `space` beside `run`, trained as `plan` says (its folder:
/// [`seeded_dir`]), has finished training (its last stage). A folder trained with another
/// preset, seed or budget is refused, naming both and how to train the one asked for: the
/// folder holds one recipe, and a `quick` row must never stand in for a `paper` one.
pub fn is_trained(run: &Path, kind: BaselineKind, space: Space, plan: &Plan) -> Result<bool> {
    let d = seeded_dir(run, kind, space, plan.seed);
    let read = |name: &str| -> Option<serde_json::Value> {
        serde_json::from_slice(&std::fs::read(d.join(name)).ok()?).ok()
    };
    if let Some(timing) = read("timing.json") {
        check_recorded(&d, &timing, plan)?;
    }
    let epochs = read("config.json")
        .and_then(|c| c["train"]["epochs"].as_u64())
        .unwrap_or(u64::MAX);
    Ok(stage_done(&RunDir::new(&d), epochs as usize))
}

/// Refuses a baseline folder `d` whose `timing.json` records another preset, seed or budget
/// than `plan`'s (a record from before a field was written passes on it).
fn check_recorded(d: &Path, timing: &serde_json::Value, plan: &Plan) -> Result<()> {
    let preset = plan.preset;
    let was = timing.get("preset").cloned();
    if let Some(was) = was.and_then(|p| serde_json::from_value::<Preset>(p).ok())
        && was != preset
    {
        bail!(
            "{}: trained with the {was} preset, not {preset}; remove the folder to train {preset} \
             there, or ask for --baseline-preset {was}",
            d.display()
        );
    }
    if let (Some(s), Some(was)) = (plan.seed, timing.get("seed").and_then(|v| v.as_u64()))
        && was != s
    {
        bail!(
            "{}: trained from seed {was}, not {s}; remove the folder to train seed {s} there",
            d.display()
        );
    }
    let budget = timing.get("budget_seconds").map(|b| b.as_f64());
    if let Some(was) = budget
        && was != plan.budget_s
    {
        let say = |b: Option<f64>| b.map_or("its recipe's epochs".into(), |s| format!("{s:.0} s"));
        bail!(
            "{}: trained with a budget of {}, not {}; remove the folder to train it again \
             (or ask for the budget it has)",
            d.display(),
            say(was),
            say(plan.budget_s)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `paper` carries the references' optimisers and model selection (BASELINES.md §2.3,
    /// §4.2, §4.3); `quick` keeps plain Adam at constant rates.
    #[test]
    fn paper_recipes_carry_the_references_optimisers() {
        let ct = recipe(BaselineKind::CodeTalker, Preset::Paper, Space::Vertices);
        let prior = ct.stage1.expect("CodeTalker's stage 1");
        assert_eq!(prior.weight_decay, Some(0.01));
        assert_eq!(
            prior.lr_schedule,
            LrSchedule::Step {
                every: 20,
                gamma: 0.5
            }
        );
        assert_eq!(
            (prior.epochs, prior.batch_size, prior.lr_init),
            (200, 1, 1e-4)
        );
        assert_eq!(ct.stage2.weight_decay, None);
        let pt = recipe(BaselineKind::ProbTalk3D, Preset::Paper, Space::Params53);
        let prior = pt.stage1.expect("ProbTalk3D's prior");
        for (stage, wd, lr) in [(&prior, Some(0.01), 1e-4), (&pt.stage2, None, 1e-5)] {
            assert_eq!((stage.betas, stage.eps), ([0.9, 0.98], 1e-9));
            assert_eq!((stage.weight_decay, stage.patience), (wd, Some(5)));
            assert_eq!((stage.epochs, stage.lr_init), (201, lr));
        }
        for kind in BaselineKind::ALL {
            let q = recipe(kind, Preset::Quick, Space::Params);
            for s in q.stage1.iter().chain([&q.stage2]) {
                assert_eq!((s.weight_decay, s.patience), (None, None), "{kind}");
                assert_eq!(s.lr_schedule, LrSchedule::Constant, "{kind}");
                assert_eq!((s.betas, s.eps), ([0.9, 0.999], 1e-8), "{kind}");
            }
        }
    }
}
