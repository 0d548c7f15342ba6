//! `cli eval --table1 / --table2`: the paper's tables, measured on a run's test split beside
//! the published rows, with Figure-3-style motion heatmaps.

use std::path::{Path, PathBuf};

use corpus::batch::Span;
use corpus::{FRAME_DIM, SplitKind};
use flame::FlameLayer;
use metrics::{Evaluator, Report};
use render::{Camera, Image, MeshRenderer, colormap};
use serde::Serialize;
use vqvae2::Variant;

use crate::bail;
use crate::baselines::{BaselineKind, Space};
use crate::dataset::Prepared;
use crate::error::{Context, Error, Result};
use crate::run::{self as pipeline, RunConfig};

mod baseline;
mod codes;
mod context;
mod figure;
mod levels;
mod measure;
mod published;
mod recordings;
mod rows;
mod seeds;
mod silence;
mod speed;
mod strip;
mod table2;
mod tables;

use baseline::*;
use codes::*;
use context::*;
use figure::*;
use measure::*;
use published::*;
use rows::*;
use silence::*;
use speed::*;
use tables::*;

pub use levels::{Carried, Level, Levels, SHUFFLES, levels_text};
pub use measure::{ClipResult, CodeSummary, Measured, SyncSummary};
pub use recordings::{
    Follow, MAX_LAG, Recording, Recordings, Summary, follow, recordings_text, summary,
};
pub use rows::{Part, Row, RowKey, RowSource, Seeds, Speed, Spread, find};
pub use seeds::{EXTRA_SEEDS, MAX_SEEDS, seeds_from};
pub use silence::{NOISE_DBFS, QUIET_SECONDS, Quiet, Silence, silence_text};
pub use table2::{Table2, table2};
pub use tables::{sync_text, table_text};

/// How a run is measured (`cli eval`'s options are converted into one). `Default` is what
/// `eval --table1` measures without options.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOptions {
    /// Sampled generations per test clip (MEE, CE and Diversity need ≥ 2; at most 100).
    pub samples: usize,
    /// Also write each clip's samples as `RUN/eval_samples/CLIP.npy`, as `generate` writes
    /// params.npy: (T, 103) for one sample, (S, T, 103) for more.
    pub save_samples: bool,
    /// Evaluate only the first N test clips.
    pub max_clips: Option<usize>,
    /// FLAME model (default: the synthetic head in data/) and its region files.
    pub flame: Option<PathBuf>,
    /// The lip vertex list of --flame, one index a line, for LVE (default: the synthetic
    /// head's).
    pub lips: Option<PathBuf>,
    /// The upper-face vertex list of --flame, one index a line, for FDD (default: the
    /// synthetic head's).
    pub upper: Option<PathBuf>,
    pub seed: u64,
    /// Skip the controllability measurement of --table1 (emotion and identity swaps).
    pub no_control: bool,
    /// Also measure Table 1's baselines (FaceFormer, CodeTalker, the benchmark's emotion-less
    /// B-FaceDiffuser, ProbTalk3D) on the same clips by the same protocol, training any that
    /// is missing beside the run (`RUN/baselines/NAME-SPACE/`) on the run's corpus, split and
    /// speech features.
    pub baselines: bool,
    /// Only these baselines (comma-separated; default: Table 1's four; `facediffuser` is
    /// ProbTalk3D's emotion-conditioned FaceDiffuser).
    pub baseline_models: Vec<crate::baselines::BaselineKind>,
    /// Recipe for baselines trained by --baselines: `quick` (fits the 2-core machine) or
    /// `paper` (the reference's).
    pub baseline_preset: vqvae2::Preset,
    /// What the baselines predict: `reference` (each one's representation, BASELINES.md §0.7
    /// rule 1: vertices, ProbTalk3D's 53 scaled parameters; alias `vertices`), `params` (the
    /// 103-parameter port, rule 2) or `both`.
    pub baseline_space: crate::baselines::SpaceChoice,
    /// Train each missing baseline under this time budget for all its stages (minutes, or
    /// `run`: the run's own training time, equal budgets) instead of its recipe's epochs.
    pub baseline_budget: Option<crate::baselines::Budget>,
    /// Table 1 over this many seeds per model: vqface's stage 2 retrained on its stage 1
    /// (`RUN-s2seedN`), each baseline trained anew (`RUN/baselines/NAME-SPACE-seedN/`), from
    /// [`seeds_from`]; each seed's rows and the mean ± std.
    pub seeds: usize,
    pub quiet: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            samples: 10,
            save_samples: false,
            max_clips: None,
            flame: None,
            lips: None,
            upper: None,
            seed: 0,
            no_control: false,
            baselines: false,
            baseline_models: Vec::new(),
            baseline_preset: vqvae2::Preset::Quick,
            baseline_space: crate::baselines::SpaceChoice::Reference,
            baseline_budget: None,
            seeds: 1,
            quiet: false,
        }
    }
}

impl EvalOptions {
    /// Refuses options that cannot measure anything.
    pub fn check(&self) -> Result<()> {
        if !(1..=100).contains(&self.samples) {
            bail!(
                "--samples {}: 1 to 100 per clip (MEE, CE and Diversity need at least 2)",
                self.samples
            );
        }
        if !(1..=MAX_SEEDS).contains(&self.seeds) {
            bail!(
                "--seeds {}: 1 to {MAX_SEEDS} seeds per model (the own one and {:?})",
                self.seeds,
                EXTRA_SEEDS
            );
        }
        if self.max_clips == Some(0) {
            bail!("--max-clips 0: evaluate at least one clip");
        }
        if !self.baselines {
            let d = Self::default();
            let unread = [
                (
                    "--baseline-models",
                    self.baseline_models != d.baseline_models,
                ),
                (
                    "--baseline-preset",
                    self.baseline_preset != d.baseline_preset,
                ),
                ("--baseline-space", self.baseline_space != d.baseline_space),
                ("--baseline-budget", self.baseline_budget.is_some()),
            ];
            crate::run::refuse_unread(&unread, "without --baselines")?;
        }
        Ok(())
    }
}

/// What `table1` measured and wrote.
pub struct Table1 {
    /// Published rows, then the measured ones.
    pub rows: Vec<Row>,
    pub measured: Measured,
    /// The controllability report as markdown (absent with `no_control`).
    pub control_markdown: Option<String>,
}

/// Table 1 of `run`: measures it, writes `table1.md/json`, `per_clip.json`, `lip_sync.json`,
/// `controllability.md/json`, `silence.json` and Figure 3 into the run directory.
pub fn table1(run: &Path, a: &EvalOptions) -> Result<Table1> {
    a.check()?;
    let m = measure(run, a, true, true)?;
    let mut rows = published_table1();
    rows.extend(m.rows.iter().cloned());
    if a.seeds > 1 {
        let own = RunConfig::read(&run.join("run.json"))?.train2.seed;
        let vqface_seeds = seeds_from(own, a.seeds);
        for &s in &vqface_seeds[1..] {
            rows.extend(seeds::stage2_seed_rows(run, s, a)?);
        }
        let baseline_seeds = seeds_from(seeds::baseline_own_seed(), a.seeds);
        let means = seeds::mean_rows(&rows, &vqface_seeds, &baseline_seeds);
        rows.extend(means);
    }
    write_outputs(run, "table1", "Table 1", &rows)?;
    let write = |name: &str, bytes: Vec<u8>| -> Result<()> {
        let path = run.join(name);
        crate::assets::write_file(&path, &bytes)?;
        eprintln!("wrote {}", path.display());
        Ok(())
    };
    write("per_clip.json", serde_json::to_vec_pretty(&m.per_clip)?)?;
    write(
        "lip_sync.json",
        serde_json::to_vec_pretty(&serde_json::json!({"sync": m.sync, "codes": m.codes}))?,
    )?;
    let control_markdown = match &m.control {
        Some(c) => {
            let md = crate::control::markdown(c);
            write("controllability.md", md.clone().into_bytes())?;
            write("controllability.json", serde_json::to_vec_pretty(c)?)?;
            Some(md)
        }
        None => None,
    };
    if let Some(s) = &m.silence {
        write("silence.json", serde_json::to_vec_pretty(s)?)?;
    }
    figure3(run, &m, a.flame.as_deref())?;
    Ok(Table1 {
        rows,
        measured: m,
        control_markdown,
    })
}

/// The recordings study of `run` (real speech without 3D ground truth, [`recordings`]):
/// writes `recordings.json`, `recordings.md` and the frame strip `recordings.png`.
pub fn recordings(run: &Path, files: &[PathBuf], a: &EvalOptions) -> Result<Recordings> {
    a.check()?;
    let cx = EvalContext::load(run, a)?;
    let r = recordings::measure_recordings(&cx, files)?;
    let json = run.join("recordings.json");
    crate::assets::write_file(&json, &serde_json::to_vec_pretty(&r)?)?;
    crate::assets::write_file(&run.join("recordings.md"), recordings_text(&r).as_bytes())?;
    eprintln!("wrote {} and recordings.md", json.display());
    if let Some(i) = strip::pick(&r.recordings) {
        strip::write_strip(&cx, &r.recordings[i], &run.join("recordings.png"))?;
    }
    Ok(r)
}

/// What each codebook level of `run` carries ([`levels`]): writes `codes.json` and `codes.md`.
pub fn codes(run: &Path, a: &EvalOptions) -> Result<Levels> {
    a.check()?;
    let cx = EvalContext::load(run, a)?;
    let l = levels::levels(&cx)?;
    let json = run.join("codes.json");
    crate::assets::write_file(&json, &serde_json::to_vec_pretty(&l)?)?;
    crate::assets::write_file(&run.join("codes.md"), levels_text(&l).as_bytes())?;
    eprintln!("wrote {} and codes.md", json.display());
    Ok(l)
}
