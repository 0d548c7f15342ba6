//! Table 1's baselines beside a vqface run: trained on the run's corpus, split and speech
//! features (`RUN/baselines/NAME-SPACE/`), loaded for `eval` and `generate`, measured by the
//! same protocol.
//!
//! Built: FaceFormer, CodeTalker, FaceDiffuser and ProbTalk3D (BASELINES.md §1–4), each in
//! its reference representation (§0.7 rule 1: vertex offsets from the clip's neutral face,
//! decoded through the FLAME model `eval` uses; ProbTalk3D: 53 min–max-scaled parameters) or
//! as the parameter-space port of rule 2 (the 103 FLAME parameters; ProbTalk3D scaled with
//! [−3, 3] for every ψ), on the run's speech features at the frame rate (one audio key per
//! frame). Emotion-conditioned baselines (FaceDiffuser's ProbTalk3D variant, ProbTalk3D) take
//! the style `[identity | emotion 8 | intensity 3]` of the clip's labels (`generate`: of the
//! emotion words in the sentence).

use std::path::{Path, PathBuf};
use std::time::Instant;

use baselines::codetalker::{CodeTalker, CodeTalkerConfig};
use baselines::facediffuser::{FaceDiffuser, FaceDiffuserConfig};
use baselines::l2l::StackConfig;
use baselines::objectives::{
    CodeTalkerObjective, FaceDiffuserObjective, Frozen, PriorLoss, PriorObjective,
    ProbTalk3DObjective,
};
use baselines::prior::MotionPrior;
use baselines::probtalk3d::{Params, ProbTalk3D, ProbTalk3DConfig};
use baselines::train::{Clips, fit_objective, load_faceformer, load_module, train_faceformer};
use baselines::{FaceFormer, FaceFormerConfig};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use corpus::Emotion;
use flame::FlameLayer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::Preset;
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, TrainConfig};

use crate::bail;
use crate::dataset::Prepared;
use crate::error::{Context, Result};
use crate::run::{RunConfig, identity_vector};

/// What a baseline predicts per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// Vertex offsets from the clip's neutral face, `3V` values (the reference's for
    /// FaceFormer, CodeTalker and FaceDiffuser).
    Vertices,
    /// The 103 FLAME parameters (BASELINES.md §0.7 rule 2).
    Params,
    /// ProbTalk3D's 53 min–max-scaled parameters (ψ[0:50] ‖ θ_jaw; §4.1), its reference.
    Params53,
}

impl Space {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "vertices" => Ok(Space::Vertices),
            "params" => Ok(Space::Params),
            "params53" => Ok(Space::Params53),
            other => bail!(
                "representation {other:?}: vertices (the reference's), params (the 103-parameter port) or params53 (ProbTalk3D's reference)"
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Space::Vertices => "vertices",
            Space::Params => "params",
            Space::Params53 => "params53",
        }
    }
}

/// Table 1's baselines, each built here from BASELINES.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaselineKind {
    FaceFormer,
    CodeTalker,
    FaceDiffuser,
    ProbTalk3D,
}

impl BaselineKind {
    pub const ALL: [BaselineKind; 4] = [
        BaselineKind::FaceFormer,
        BaselineKind::CodeTalker,
        BaselineKind::FaceDiffuser,
        BaselineKind::ProbTalk3D,
    ];

    /// The name on the command line, in the server's queries and in folder names.
    pub fn name(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "faceformer",
            BaselineKind::CodeTalker => "codetalker",
            BaselineKind::FaceDiffuser => "facediffuser",
            BaselineKind::ProbTalk3D => "probtalk3d",
        }
    }

    /// The name its paper gives it.
    pub fn display_name(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "FaceFormer",
            BaselineKind::CodeTalker => "CodeTalker",
            BaselineKind::FaceDiffuser => "FaceDiffuser",
            BaselineKind::ProbTalk3D => "ProbTalk3D",
        }
    }

    /// Its section of BASELINES.md.
    pub fn section(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "§1",
            BaselineKind::CodeTalker => "§2",
            BaselineKind::FaceDiffuser => "§3",
            BaselineKind::ProbTalk3D => "§4",
        }
    }

    /// Its reference representation (§0.7 rule 1).
    pub fn reference_space(self) -> Space {
        match self {
            BaselineKind::ProbTalk3D => Space::Params53,
            _ => Space::Vertices,
        }
    }

    /// The representation `generate` and the server use: ProbTalk3D's own 53 parameters, the
    /// others' 103-parameter port (both write FLAME parameters).
    pub fn generation_space(self) -> Space {
        match self {
            BaselineKind::ProbTalk3D => Space::Params53,
            _ => Space::Params,
        }
    }

    /// Whether it takes the emotion and intensity labels (the 43-d style of §4.1).
    pub fn takes_emotion(self) -> bool {
        matches!(self, BaselineKind::FaceDiffuser | BaselineKind::ProbTalk3D)
    }

    /// Whether it samples (so it gets the run's number of samples and MEE/CE/Diversity).
    pub fn stochastic(self) -> bool {
        self.takes_emotion()
    }

    /// Whether it has a motion prior trained first (`stage1/` beside its model).
    pub fn has_prior(self) -> bool {
        matches!(self, BaselineKind::CodeTalker | BaselineKind::ProbTalk3D)
    }

    /// Refuses more than one sample of a deterministic model (they would all be equal).
    pub fn check_samples(self, samples: usize) -> Result<()> {
        if !self.stochastic() && samples != 1 {
            bail!("baseline {self} is deterministic: one sample (samples=1)");
        }
        Ok(())
    }

    /// Every name, for messages.
    pub fn names() -> String {
        Self::ALL.map(Self::name).join(", ")
    }
}

impl std::fmt::Display for BaselineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BaselineKind {
    type Err = crate::Error;

    /// A baseline's name (`faceformer`, `codetalker`, `facediffuser`, `probtalk3d`).
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .with_context(|| format!("baseline {s:?}: one of {}", Self::names()))
    }
}

impl std::str::FromStr for Space {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        Space::parse(s)
    }
}

/// Which representations of each baseline `eval --baselines` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpaceChoice {
    /// Each one's own (alias `vertices`).
    Reference,
    /// The 103-parameter port.
    Params,
    Both,
}

impl std::str::FromStr for SpaceChoice {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "reference" | "vertices" => SpaceChoice::Reference,
            "params" => SpaceChoice::Params,
            "both" => SpaceChoice::Both,
            other => bail!("{other:?}: reference (alias vertices), params or both"),
        })
    }
}

/// What `train --model NAME --space` trains: the baseline's reference representation, or
/// one named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainSpace {
    Reference,
    Named(Space),
}

impl TrainSpace {
    pub fn of(self, kind: BaselineKind) -> Space {
        match self {
            TrainSpace::Reference => kind.reference_space(),
            TrainSpace::Named(s) => s,
        }
    }
}

impl std::str::FromStr for TrainSpace {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reference" => Ok(TrainSpace::Reference),
            s => Space::parse(s).map(TrainSpace::Named),
        }
    }
}

/// The spaces `choice` selects for `kind`.
pub fn spaces(kind: BaselineKind, choice: SpaceChoice) -> Vec<Space> {
    match choice {
        SpaceChoice::Reference => vec![kind.reference_space()],
        SpaceChoice::Params => vec![Space::Params],
        SpaceChoice::Both => vec![kind.reference_space(), Space::Params],
    }
}

/// Refuses a representation the baseline does not have.
pub fn check_space(kind: BaselineKind, space: Space) -> Result<()> {
    match (kind, space) {
        (BaselineKind::ProbTalk3D, Space::Vertices) => bail!(
            "ProbTalk3D works on FLAME parameters: params53 (its reference) or params (the 103-parameter port)"
        ),
        (BaselineKind::ProbTalk3D, _) | (_, Space::Vertices | Space::Params) => Ok(()),
        (k, Space::Params53) => {
            bail!("params53 is ProbTalk3D's representation; {k}: vertices or params")
        }
    }
}

/// Where baseline `kind` in `space` lives beside `run`.
pub fn dir(run: &Path, kind: BaselineKind, space: Space) -> PathBuf {
    run.join("baselines")
        .join(format!("{kind}-{}", space.name()))
}

/// The row name of a baseline.
pub fn label(kind: BaselineKind, space: Space) -> String {
    let model = kind.display_name();
    match space {
        Space::Vertices => format!("{model}, vertex space"),
        Space::Params => format!("{model}, 103-param port"),
        Space::Params53 => format!("{model}, 53 params"),
    }
}

/// The style vector of a clip: the identity one-hot ([`identity_vector`]), then for the emotion-conditioned
/// baselines the emotion one-hot (§0.1's order, which `Emotion` shares) and the intensity
/// one-hot of levels 1–3.
pub fn condition(
    kind: BaselineKind,
    identity: Vec<f32>,
    emotion: Option<(Emotion, u8)>,
) -> Vec<f32> {
    let mut v = identity;
    if v.is_empty() {
        v.push(0.0);
    }
    if kind.takes_emotion() {
        let (e, level) = emotion.unwrap_or((Emotion::Neutral, 1));
        let mut em = [0.0f32; 8];
        em[e.index()] = 1.0;
        let mut lv = [0.0f32; 3];
        lv[usize::from(level.clamp(1, 3)) - 1] = 1.0;
        v.extend(em);
        v.extend(lv);
    }
    v
}

/// The emotion and intensity a sentence names, from the corpus's emotion lexicon (the
/// longest word or phrase of it found in the sentence), for `generate` with an
/// emotion-conditioned baseline.
pub fn emotion_of_sentence(sentence: &str) -> Option<(Emotion, u8)> {
    let s = sentence.to_lowercase();
    let mut best: Option<(usize, Emotion, u8)> = None;
    for e in Emotion::ALL {
        for level in 1..=3u8 {
            for w in corpus::text::words(e, level) {
                let found = s
                    .match_indices(w)
                    .any(|(i, _)| word_bounded(&s, i, w.len()));
                if found && best.is_none_or(|(n, _, _)| w.len() > n) {
                    best = Some((w.len(), e, level));
                }
            }
        }
    }
    best.map(|(_, e, l)| (e, l))
}

/// Loads baseline `kind` of `run` for `generate` and the server, which write FLAME
/// parameters ([`BaselineKind::generation_space`]).
pub fn for_generation(
    run: &Path,
    kind: BaselineKind,
    speech_dim: usize,
    device: &Device,
) -> Result<Baseline> {
    Baseline::load(run, kind, kind.generation_space(), speech_dim, device)
}

/// The emotion label an emotion-conditioned baseline generates with: `label` (`NAME` or
/// `NAME:LEVEL`) when given, else the emotion words of `sentence`; `None` for a baseline
/// without an emotion input (a label is then refused).
pub fn generation_emotion(
    kind: BaselineKind,
    label: Option<&str>,
    texts: &[crate::service::KeyedText],
) -> Result<Option<(Emotion, u8)>> {
    if texts.len() > 1 {
        bail!(
            "{} takes one sentence (or an emotion label); sentences keyed over time are \
             vqface's",
            kind.display_name()
        );
    }
    let sentence = texts.first().map(|t| t.text.as_str()).unwrap_or_default();
    match (kind.takes_emotion(), label) {
        (false, Some(_)) => bail!("emotion label: {kind} has no emotion input"),
        (false, None) => Ok(None),
        (true, Some(l)) => parse_emotion(l).map(Some),
        (true, None) => emotion_of_sentence(sentence).map(Some).with_context(|| {
            format!(
                "text {sentence:?}: {} takes an emotion label; name an emotion word (e.g. \"A woman feels furious.\") or give the label",
                kind.display_name()
            )
        }),
    }
}

/// `NAME` or `NAME:LEVEL` (an emotion of §0.1, level 1–3; default 1).
pub fn parse_emotion(label: &str) -> Result<(Emotion, u8)> {
    let (name, level) = match label.split_once(':') {
        Some((n, l)) => (n, l.parse::<u8>().ok().filter(|l| (1..=3).contains(l))),
        None => (label, Some(1)),
    };
    let names: Vec<&str> = Emotion::ALL.iter().map(|e| e.name()).collect();
    let Some(e) = Emotion::ALL.iter().find(|e| e.name() == name) else {
        bail!(
            "--emotion {label:?}: one of {} (optionally :LEVEL, 1–3)",
            names.join(", ")
        );
    };
    let Some(level) = level else {
        bail!("emotion {label:?}: the level after ':' is 1, 2 or 3");
    };
    Ok((*e, level))
}

fn word_bounded(s: &str, start: usize, len: usize) -> bool {
    let before = s[..start].chars().next_back();
    let after = s[start + len..].chars().next();
    !before.is_some_and(char::is_alphanumeric) && !after.is_some_and(char::is_alphanumeric)
}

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

fn motion_dim(space: Space, layer: &FlameLayer) -> usize {
    match space {
        Space::Params => corpus::FRAME_DIM,
        Space::Params53 => 53,
        Space::Vertices => layer.n_verts() * 3,
    }
}

/// Where a vertex-space baseline's motion scale is kept.
const SCALE_FILE: &str = "motion_scale.json";

/// Whether baseline `name` learns vertex offsets divided by their training RMS (`quick`'s
/// fix for the vertex-space two-term and diffusion models, see [`recipe`]): CodeTalker's
/// stage-1 loss weighs an L1 on offsets of ~1 mm against a VQ term on unit-scale latents, and
/// FaceDiffuser's unit noise would drown ~1 mm offsets at every step (ᾱ₀'s noise alone is
/// 6 mm); scaled, both terms and the diffusion's signal-to-noise are what the references see on
/// their own data scales. FaceFormer (one MSE under Adam, which is scale-invariant) and the
/// parameter spaces keep their units.
fn scales_motion(kind: BaselineKind, space: Space) -> bool {
    space == Space::Vertices
        && matches!(kind, BaselineKind::CodeTalker | BaselineKind::FaceDiffuser)
}

fn read_scale(dir: &Path) -> Option<f32> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(SCALE_FILE)).ok()?).ok()?;
    Some(v["scale"].as_f64()? as f32).filter(|s| s.is_finite() && *s > 0.0)
}

/// Root mean square of every value (1 when there are none or all are zero).
fn rms<'a>(clips: impl Iterator<Item = &'a Vec<f32>>) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for c in clips {
        sum += c.iter().map(|x| (*x as f64).powi(2)).sum::<f64>();
        n += c.len();
    }
    let r = (sum / n.max(1) as f64).sqrt() as f32;
    if r > 0.0 { r } else { 1.0 }
}

/// How a baseline is trained: the sizes and the recipe of each stage.
struct Recipe {
    /// The motion prior's recipe (two-stage models).
    stage1: Option<TrainConfig>,
    stage2: TrainConfig,
    /// Training crops' length cap (`None`: whole clips).
    crop: Option<usize>,
}

fn constant(epochs: usize, batch: usize, lr: f64) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: batch,
        lr_init: lr,
        lr_schedule: LrSchedule::Constant,
        log_every: 10,
        ..TrainConfig::default()
    }
}

/// Each baseline's recipe. `paper` is the reference's (Adam, constant rates, one whole clip
/// per step, BASELINES.md §1.4, §2.3/2.5, §3.5, §4.2/4.3; epochs as there, with ProbTalk3D's
/// early stopping replaced by its epoch cap). `quick` fits the 2-core machine's 10-minute
/// budget per baseline: 8 clips a step (FaceFormer end-padded; the others as equal-length
/// crops of at most 64 frames, since their stacks have no masks), larger constant rates for
/// the fewer, larger steps, the epochs below (measured to fit), and CodeTalker's and
/// FaceDiffuser's vertex offsets learnt at unit RMS ([`scales_motion`]; in every preset).
fn recipe(kind: BaselineKind, preset: Preset, space: Space) -> Recipe {
    use BaselineKind::{CodeTalker, FaceDiffuser, FaceFormer, ProbTalk3D};
    let vertices = space == Space::Vertices;
    let r = match (kind, preset) {
        (FaceFormer, Preset::Paper) => (None, constant(100, 1, 1e-4), None),
        (FaceFormer, Preset::Quick) => (
            None,
            constant(if vertices { 30 } else { 60 }, 8, 1e-3),
            None,
        ),
        (CodeTalker, Preset::Paper) => (Some(constant(200, 1, 1e-4)), constant(100, 1, 1e-4), None),
        (CodeTalker, Preset::Quick) => {
            let e = if vertices { 10 } else { 30 };
            (Some(constant(e, 8, 1e-3)), constant(e, 8, 1e-3), Some(64))
        }
        (FaceDiffuser, Preset::Paper) => (None, constant(50, 1, 1e-4), None),
        // The GRU runs frame by frame (autodiff per step): 32-frame crops.
        (FaceDiffuser, Preset::Quick) => (
            None,
            constant(if vertices { 16 } else { 60 }, 8, 1e-3),
            Some(32),
        ),
        (ProbTalk3D, Preset::Paper) => (Some(constant(201, 1, 1e-4)), constant(201, 1, 1e-5), None),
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
fn small_stack(preset: Preset, base: &StackConfig) -> StackConfig {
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
    }
    c
}

/// The width of [`condition`]'s vector for the emotion-conditioned baselines: the run's
/// subjects one-hot (at least one value), then 8 emotions and 3 levels one-hot.
fn style_width(cfg: &RunConfig) -> usize {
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

/// FaceDiffuser's sizes (ProbTalk3D's 3DMEAD variant: style on the audio tokens, 1000 steps,
/// DDIM from step 99): L = GRU 256 for `paper`, 128 for `quick`.
pub fn facediffuser_config(
    data: &Prepared,
    cfg: &RunConfig,
    preset: Preset,
    motion_dim: usize,
) -> FaceDiffuserConfig {
    let mut c = FaceDiffuserConfig::new(data.speech_dim, 1, style_width(cfg), motion_dim);
    let width = match preset {
        Preset::Paper => 256,
        Preset::Quick => 128,
        Preset::Tiny => 16,
    };
    c.latent = width;
    c.gru_width = width;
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

/// Trains baseline `kind` in `space` beside a run, continuing a run already started there
/// (exact resume; a two-stage model's prior in `stage1/`). Writes `timing.json` (wall-clock
/// training seconds, accumulated over calls) and the loss curve.
pub fn train(
    kind: BaselineKind,
    space: Space,
    preset: Preset,
    at: &Beside<'_>,
    quiet: bool,
) -> Result<Trained> {
    check_space(kind, space)?;
    let recipe = recipe(kind, preset, space);
    let started = Instant::now();
    let out = dir(at.run, kind, space);
    let motion = training_motion(kind, space, at, &out)?;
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
fn training_motion(
    kind: BaselineKind,
    space: Space,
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
            None => {
                let s = rms(data.split.train.iter().map(|&c| &motion[c]));
                std::fs::create_dir_all(out)
                    .with_context(|| format!("creating {}", out.display()))?;
                crate::assets::write_file(
                    &out.join(SCALE_FILE),
                    &serde_json::to_vec_pretty(&serde_json::json!({ "scale": s }))?,
                )?;
                s
            }
        };
        for m in &mut motion {
            m.iter_mut().for_each(|x| *x /= scale);
        }
    }
    Ok(motion)
}

/// What every stage's training shares: the clips, the device and the run options.
struct Fit<'a> {
    clips: &'a Clips<'a>,
    device: &'a Device,
    opts: &'a RunOptions,
    /// The model's folder, and its motion prior's (`stage1/`).
    root: RunDir,
    prior: RunDir,
    recipe: &'a Recipe,
    /// The device's autodiff twin, made once (models to train are initialised on it).
    autodiff: Device,
}

impl Fit<'_> {
    /// Trains (or resumes) `kind`'s stages.
    fn kind(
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
                    self.opts,
                    true,
                )?;
            }
            BaselineKind::FaceDiffuser => {
                let config = facediffuser_config(data, cfg, preset, md);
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
            BaselineKind::CodeTalker => {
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
    fn prior(&self, config: &baselines::prior::PriorConfig, loss: PriorLoss) -> Result<Frozen> {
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
    fn seeded(&self, seed: u64) -> &Device {
        self.autodiff.seed(seed);
        &self.autodiff
    }

    /// Trains (or resumes) `model` against `objective` in `dir`.
    fn run<O: baselines::train::Objective>(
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
            true,
            self.opts,
        )?;
        Ok(())
    }
}

/// A configuration's `validate()` as the crate's error.
fn check(r: std::result::Result<(), String>) -> Result<()> {
    r.map_err(crate::Error::msg)
}

fn params_of(space: Space) -> Params {
    if space == Space::Params53 {
        Params::Reference53
    } else {
        Params::All103
    }
}

/// Whether the run in `dir` has trained `epochs` epochs.
fn stage_done(dir: &RunDir, epochs: usize) -> bool {
    std::fs::read(dir.state())
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["epoch"].as_u64())
        .is_some_and(|e| e >= epochs as u64)
}

/// Training seconds a run directory's `timing.json` records.
pub fn read_timing(dir: &Path) -> Option<f64> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("timing.json")).ok()?).ok()?;
    v.get("train_seconds")?.as_f64()
}

/// Whether baseline `kind` in `space` beside `run` has finished training (its last stage).
pub fn is_trained(run: &Path, kind: BaselineKind, space: Space) -> bool {
    let d = dir(run, kind, space);
    let cfg: Option<serde_json::Value> = std::fs::read(d.join("config.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let epochs = cfg
        .as_ref()
        .and_then(|c| c["train"]["epochs"].as_u64())
        .unwrap_or(u64::MAX);
    stage_done(&RunDir::new(&d), epochs as usize)
}

/// A trained baseline's model, in evaluation mode (one is loaded per baseline: the variants'
/// sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum Model {
    FaceFormer(FaceFormer),
    CodeTalker(MotionPrior, CodeTalker),
    FaceDiffuser(FaceDiffuser, FaceDiffuserConfig),
    ProbTalk3D(MotionPrior, ProbTalk3D, ProbTalk3DConfig),
}

/// What a baseline's generations are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// The 103 FLAME parameters per frame.
    Params,
    /// Vertex offsets from the neutral face, `3V` per frame.
    Offsets,
}

/// A trained baseline of a run, loaded once; the reference evaluates the last epoch.
pub struct Baseline {
    pub kind: BaselineKind,
    pub space: Space,
    model: Model,
    speech_dim: usize,
    cond_dim: usize,
    /// Outputs are multiplied by this (the training motion's scale; 1 when not scaled).
    scale: f32,
    device: Device,
}

fn read_config<T: serde::de::DeserializeOwned>(dir: &Path, key: &str, what: &str) -> Result<T> {
    let path = dir.join("config.json");
    let saved: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&path)
            .with_context(|| format!("{}: {what} is not trained", dir.display()))?,
    )
    .with_context(|| path.display().to_string())?;
    serde_json::from_value(saved[key].clone())
        .with_context(|| format!("{}: not a {what} config", path.display()))
}

/// The model of baseline `kind` in folder `d` (its config.json and last checkpoint; a
/// prior's in `stage1/`), with the speech width and condition width it was trained with.
fn load_model(kind: BaselineKind, d: &Path, device: &Device) -> Result<(Model, usize, usize)> {
    let what = kind.display_name();
    let last = d.join("last.bpk");
    fn load<M: Module>(m: M, path: &Path, what: &str) -> Result<M> {
        load_module(path, m).with_context(|| format!("loading {what} from {}", path.display()))
    }
    let prior_last = d.join("stage1").join("last.bpk");
    Ok(match kind {
        BaselineKind::FaceFormer => {
            let c: FaceFormerConfig = read_config(d, kind.name(), what)?;
            let m = load_faceformer(&last, &c, device)
                .with_context(|| format!("loading {what} from {}", last.display()))?;
            (Model::FaceFormer(m.valid()), c.speech_dim, c.n_ids.max(1))
        }
        BaselineKind::CodeTalker => {
            let c: CodeTalkerConfig = read_config(d, kind.name(), what)?;
            let prior = load(c.prior.init(device), &prior_last, what)?;
            let m = load(c.init(device), &last, what)?;
            let model = Model::CodeTalker(prior.valid(), m.valid());
            (model, c.speech_dim, c.n_ids.max(1))
        }
        BaselineKind::FaceDiffuser => {
            let c: FaceDiffuserConfig = read_config(d, kind.name(), what)?;
            let m = load(c.init(device), &last, what)?;
            let (s, n) = (c.speech_dim, c.style_dim);
            (Model::FaceDiffuser(m.valid(), c), s, n)
        }
        BaselineKind::ProbTalk3D => {
            let c: ProbTalk3DConfig = read_config(d, kind.name(), what)?;
            let prior = load(c.prior.init(device), &prior_last, what)?;
            let m = load(c.init(device), &last, what)?;
            let (s, n) = (c.speech_dim, c.style_dim);
            (Model::ProbTalk3D(prior.valid(), m.valid(), c), s, n)
        }
    })
}

impl Baseline {
    /// Loads baseline `kind` in `space` of `run`, checking it takes `speech_dim`-wide
    /// features (the run's). The sizes come from its config.json, whatever the preset was.
    pub fn load(
        run: &Path,
        kind: BaselineKind,
        space: Space,
        speech_dim: usize,
        device: &Device,
    ) -> Result<Self> {
        check_space(kind, space)?;
        let d = dir(run, kind, space);
        let what = kind.display_name();
        if !d.join("config.json").is_file() {
            bail!(
                "{}: {what} is not trained beside this run; `cli train --model {kind} --space \
                 {} --beside {}` trains it (as does `cli eval --table1 --baselines`)",
                d.display(),
                space.name(),
                run.display()
            );
        }
        let (model, trained_speech, cond_dim) = load_model(kind, &d, device)?;
        if trained_speech != speech_dim {
            bail!(
                "{}: {what} was trained on {trained_speech}-d speech features, the run gives {speech_dim}",
                d.display()
            );
        }
        let scale = if scales_motion(kind, space) {
            read_scale(&d).with_context(|| {
                format!(
                    "{}: no valid {SCALE_FILE} (the motion scale it was trained with)",
                    d.display()
                )
            })?
        } else {
            1.0
        };
        Ok(Self {
            kind,
            space,
            model,
            speech_dim,
            cond_dim,
            scale,
            device: device.clone(),
        })
    }

    pub fn stochastic(&self) -> bool {
        self.kind.stochastic()
    }

    pub fn output(&self) -> Output {
        if self.space == Space::Vertices {
            Output::Offsets
        } else {
            Output::Params
        }
    }

    /// `samples` motions `(frames, ·)` for speech features `(S ≥ frames, speech_dim)` and the
    /// clip's condition ([`condition`]): 103 parameters per frame, or vertex offsets from the
    /// neutral face ([`Baseline::output`]). Deterministic models give one and ignore `seed`.
    pub fn generate(
        &self,
        speech: &[f32],
        frames: usize,
        cond: &[f32],
        samples: usize,
        seed: u64,
    ) -> Result<Vec<Vec<f32>>> {
        let dim = self.speech_dim;
        if frames == 0 || speech.len() < frames * dim {
            bail!(
                "{}: {} speech values for {frames} frames of {dim}",
                self.kind.display_name(),
                speech.len()
            );
        }
        let s = speech.len() / dim;
        let speech = Tensor::<3>::from_data(
            TensorData::new(speech[..s * dim].to_vec(), [1, s, dim]),
            &self.device,
        );
        let mut cond = cond.to_vec();
        cond.resize(self.cond_dim, 0.0);
        let cond = Tensor::<2>::from_data(TensorData::new(cond, [1, self.cond_dim]), &self.device);
        let out = match &self.model {
            Model::FaceFormer(m) => vec![m.generate(speech, cond, frames)],
            Model::CodeTalker(prior, m) => {
                vec![vqvae2::host(m.generate(prior, speech, cond, frames))]
            }
            Model::FaceDiffuser(m, c) => {
                m.generate(c.sampler, speech, cond, frames, samples.max(1), seed)
            }
            Model::ProbTalk3D(prior, m, c) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                (0..samples.max(1))
                    .map(|_| {
                        let scaled = vqvae2::host(m.generate(
                            prior,
                            speech.clone(),
                            cond.clone(),
                            frames,
                            c.tau,
                            Some(&mut rng),
                        ));
                        c.params.unscale(&scaled)
                    })
                    .collect()
            }
        };
        Ok(if self.scale == 1.0 {
            out
        } else {
            out.into_iter()
                .map(|m| m.into_iter().map(|x| x * self.scale).collect())
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentences_name_their_emotion_and_labels_parse() {
        assert_eq!(
            emotion_of_sentence("A man is in a rage."),
            Some((Emotion::Angry, 3))
        );
        assert_eq!(
            emotion_of_sentence("A WOMAN FEELS FURIOUS."),
            emotion_of_sentence("a woman feels furious.")
        );
        assert_eq!(emotion_of_sentence("A man."), None);
        // Every lexicon word of every emotion is found, under its own emotion.
        for e in Emotion::ALL {
            for level in 1..=3 {
                for w in corpus::text::words(e, level) {
                    let got = emotion_of_sentence(&format!("A man shows {w}."));
                    assert_eq!(got.map(|g| g.0), Some(e), "{w}");
                }
            }
        }
        assert_eq!(parse_emotion("sad:2").unwrap(), (Emotion::Sad, 2));
        assert_eq!(parse_emotion("fear").unwrap(), (Emotion::Fear, 1));
        assert!(
            parse_emotion("sad:4")
                .unwrap_err()
                .to_string()
                .contains("1, 2 or 3")
        );
        assert!(
            parse_emotion("glad")
                .unwrap_err()
                .to_string()
                .contains("one of neutral")
        );
    }

    #[test]
    fn the_style_is_identity_emotion_and_intensity() {
        let n = 6;
        let mut id = vec![0.0; n];
        id[1] = 1.0;
        let v = condition(
            BaselineKind::ProbTalk3D,
            id.clone(),
            Some((Emotion::Sad, 2)),
        );
        assert_eq!(v.len(), n + 11);
        assert_eq!(v[1], 1.0, "the identity comes first");
        assert_eq!(v[n + Emotion::Sad.index()], 1.0);
        assert_eq!(v[n + 8 + 1], 1.0, "level 2");
        assert_eq!(v.iter().sum::<f32>(), 3.0);
        assert_eq!(
            condition(BaselineKind::FaceFormer, id, Some((Emotion::Sad, 2))).len(),
            n
        );
        assert_eq!(
            spaces(BaselineKind::ProbTalk3D, "reference".parse().unwrap()),
            vec![Space::Params53]
        );
        assert_eq!(
            spaces(BaselineKind::CodeTalker, "both".parse().unwrap()),
            vec![Space::Vertices, Space::Params]
        );
        assert!(check_space(BaselineKind::ProbTalk3D, Space::Vertices).is_err());
    }

    #[test]
    fn a_baseline_is_named_one_way_everywhere() {
        for k in BaselineKind::ALL {
            assert_eq!(k.name().parse::<BaselineKind>().unwrap(), k);
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(k.display_name().to_lowercase(), k.name());
            check_space(k, k.reference_space()).unwrap();
            check_space(k, k.generation_space()).unwrap();
        }
        let e = "talkshow".parse::<BaselineKind>().unwrap_err().to_string();
        assert!(
            e.contains("one of faceformer, codetalker, facediffuser, probtalk3d"),
            "{e}"
        );
        assert!("FaceFormer".parse::<BaselineKind>().is_err());
        let sections: Vec<&str> = BaselineKind::ALL.map(BaselineKind::section).to_vec();
        assert_eq!(sections, ["§1", "§2", "§3", "§4"]);
    }
}
