//! `cli train`: stage 1 then stage 2 on a prepared corpus (the synthetic one by default).

use std::path::PathBuf;

use anyhow::{Result, bail};
use corpus::SplitKind;
use vqface::baselines::TrainSpace;
use vqface::encoders::{SpeechKind, TextKind};
use vqface::train::{ModelChoice, Stage, TrainRequest};
use vqvae2::{Backend, Preset, Variant};

/// The `cli train` flags; their defaults are `TrainRequest::default()` (a test checks).
#[derive(clap::Args, Clone, Debug)]
pub struct TrainArgs {
    /// What to train: vqface, or a baseline of Table 1 beside a vqface run (faceformer,
    /// codetalker (codetalker-nd: the same model), b-facediffuser, facediffuser, probtalk3d; on the run's corpus, split and speech features,
    /// into RUN/baselines/NAME-SPACE/, with --preset quick or paper).
    #[arg(long, default_value = "vqface")]
    model: ModelChoice,
    /// For a baseline: the vqface run it is trained beside (default: the newest under --runs).
    #[arg(long)]
    beside: Option<PathBuf>,
    /// For a baseline: what it predicts, `reference` (its own, BASELINES.md §0.7 rule 1:
    /// vertices, or ProbTalk3D's 53 scaled parameters), `vertices`, `params` (the
    /// 103-parameter port, rule 2) or `params53`.
    #[arg(long, default_value = "reference")]
    space: TrainSpace,
    /// The corpus's FLAME model (default: the synthetic head in data/): where a vertex-space
    /// baseline's vertices come from (`eval --flame` must name the same) and, with `--lips`,
    /// what the lip-vertex term of stage 1 (`w_lip`, on in `quick`) is computed from.
    #[arg(long)]
    flame: Option<PathBuf>,
    /// The lip vertex list of `--flame` (one index a line, as `eval --lips`) for the
    /// lip-vertex term (default: the synthetic head's, which only fits the synthetic head).
    #[arg(long)]
    lips: Option<PathBuf>,
    /// Prepared corpus (default: the synthetic talking corpus in data/).
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// Model size and recipe: quick (default, ~10 min on 2 cores), tiny, paper.
    #[arg(long, default_value = "quick")]
    preset: Preset,
    /// 1, 2 or both.
    #[arg(long, default_value = "both")]
    stage: Stage,
    /// full, no-st, no-qtop, no-st-qtop (Table 2).
    #[arg(long, default_value = "full")]
    variant: Variant,
    /// Speech encoder: auto (whisper-trim when Whisper tiny is found, else logmel), logmel,
    /// whisper (its own 30 s window), whisper-trim, hubert, wav2vec2.
    #[arg(long, default_value = "auto")]
    speech: SpeechKind,
    #[arg(long)]
    speech_weights: Option<PathBuf>,
    /// Text encoder: auto (MiniLM when found, else hashed), minilm, clip, hashed.
    #[arg(long, default_value = "auto")]
    text: TextKind,
    #[arg(long)]
    text_weights: Option<PathBuf>,
    /// flex (CPU) or wgpu (needs the vqvae2/wgpu feature).
    #[arg(long, default_value = "flex")]
    backend: Backend,
    /// Epochs of each stage (overrides the preset).
    #[arg(long)]
    epochs: Option<usize>,
    /// Epochs of stage 2 only (overrides --epochs for stage 2).
    #[arg(long)]
    epochs2: Option<usize>,
    /// Continue this run directory.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// A run configuration (JSON or TOML, the format of run.json) instead of the flags.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run directory name under --runs (default: derived from corpus, preset and variant).
    #[arg(long)]
    name: Option<String>,
    #[arg(long, default_value = "runs")]
    runs: PathBuf,
    /// Replace a run of the same --name under --runs (without it, an existing run is never
    /// trained over: --resume continues it).
    #[arg(long)]
    overwrite: bool,
    /// auto (sentence where the corpus records sentence ranges, else reference), sentence
    /// (sentence-disjoint, unseen-voice test), reference (80/10/10 clips, seed 42, the paper's
    /// protocol on 3DMEAD) or benchmark (ProbTalk3D's MEAD sentence numbers).
    #[arg(long, default_value = "auto")]
    split: SplitArg,
    /// Use a subset of N clips (smoke tests).
    #[arg(long)]
    max_clips: Option<usize>,
    /// Sentences drawn per clip for training (1 = one fixed sentence per clip; more = a fresh
    /// one per training item, as the reference draws per epoch).
    #[arg(long, default_value_t = 1)]
    text_variants: usize,
    /// Training crop length in frames (with the matching audio span).
    #[arg(long, default_value_t = corpus::batch::DEFAULT_WINDOW)]
    window: usize,
    #[arg(long)]
    quiet: bool,
    /// For a baseline: print its recipe at --preset beside the reference's (BASELINES.md),
    /// item by item, differences marked, and train nothing.
    #[arg(long)]
    show_recipe: bool,
}

impl From<TrainArgs> for TrainRequest {
    fn from(a: TrainArgs) -> Self {
        Self {
            model: a.model,
            beside: a.beside,
            space: a.space,
            flame: a.flame,
            lips: a.lips,
            corpus: a.corpus,
            preset: a.preset,
            stage: a.stage,
            variant: a.variant,
            speech: a.speech,
            speech_weights: a.speech_weights,
            text: a.text,
            text_weights: a.text_weights,
            backend: a.backend,
            epochs: a.epochs,
            epochs2: a.epochs2,
            resume: a.resume,
            config: a.config,
            name: a.name,
            runs: a.runs,
            overwrite: a.overwrite,
            split: a.split.0,
            max_clips: a.max_clips,
            text_variants: a.text_variants,
            window: a.window,
            quiet: a.quiet,
        }
    }
}

/// `--split`: `auto` or a split kind.
#[derive(Clone, Copy, Debug)]
struct SplitArg(Option<SplitKind>);

impl std::str::FromStr for SplitArg {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(SplitArg(None));
        }
        s.parse().map(|k| SplitArg(Some(k)))
    }
}

pub fn run(a: TrainArgs) -> Result<()> {
    if a.show_recipe {
        let ModelChoice::Baseline(kind) = a.model else {
            bail!("--show-recipe is for a baseline's recipe (--model NAME)");
        };
        let space = a.space.of(kind);
        print!(
            "{}",
            vqface::baselines::recipe_markdown(kind, a.preset, space)
        );
        return Ok(());
    }
    vqface::train::train(&a.into())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::parse;

    /// The flags' defaults and the library's are one set of values.
    #[test]
    fn an_empty_command_line_is_the_default_request() {
        let a = parse::<TrainArgs>(&["train"]);
        assert_eq!(TrainRequest::from(a), TrainRequest::default());
        let a = parse::<TrainArgs>(&["train", "--split", "benchmark"]);
        assert_eq!(TrainRequest::from(a).split, Some(SplitKind::Benchmark));
    }
}
