//! `cli eval --table1 / --table2`: the paper's tables, measured on a run's test split beside
//! the published rows, with Figure-3-style motion heatmaps.

use std::path::{Path, PathBuf};

use corpus::batch::Span;
use corpus::{FRAME_DIM, SplitKind};
use flame::FlameLayer;
use flame::npy::NpyArray;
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
mod measure;
mod published;
mod rows;
mod speed;
mod table2;
mod tables;

use baseline::*;
use codes::*;
use context::*;
use figure::*;
use measure::*;
use published::*;
use rows::*;
use speed::*;
use tables::*;

pub use measure::{ClipResult, CodeSummary, Measured, SyncSummary};
pub use rows::{Part, Row, RowKey, RowSource, Seeds, Speed, find};
pub use table2::{Table2, table2};
pub use tables::{sync_text, table_text};

/// How a run is measured: the `cli eval` options (the type doubles as their argument group).
#[derive(clap::Args, Clone, Debug)]
pub struct EvalOptions {
    /// Sampled generations per test clip (MEE, CE and Diversity need ≥ 2; at most 100).
    #[arg(long, default_value_t = 10)]
    pub samples: usize,
    /// Also write each clip's samples as `RUN/eval_samples/CLIP.npy` (S, T, 103).
    #[arg(long)]
    pub save_samples: bool,
    /// Evaluate only the first N test clips.
    #[arg(long)]
    pub max_clips: Option<usize>,
    /// FLAME model (default: the synthetic head in data/) and its region files.
    #[arg(long)]
    pub flame: Option<PathBuf>,
    /// The lip vertex list of --flame, one index a line, for LVE (default: the synthetic
    /// head's).
    #[arg(long)]
    pub lips: Option<PathBuf>,
    /// The upper-face vertex list of --flame, one index a line, for FDD (default: the
    /// synthetic head's).
    #[arg(long)]
    pub upper: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the controllability measurement of --table1 (emotion and identity swaps).
    #[arg(long)]
    pub no_control: bool,
    /// Also measure the baselines (FaceFormer, CodeTalker, FaceDiffuser, ProbTalk3D) on the
    /// same clips by the same protocol, training any that is missing beside the run
    /// (`RUN/baselines/NAME-SPACE/`) on the run's corpus, split and speech features.
    #[arg(long)]
    pub baselines: bool,
    /// Only these baselines (comma-separated; default: all four).
    #[arg(long, value_delimiter = ',')]
    pub baseline_models: Vec<crate::baselines::BaselineKind>,
    /// Recipe for baselines trained by --baselines: `quick` (fits the 2-core machine) or
    /// `paper` (the reference's).
    #[arg(long, default_value = "quick")]
    pub baseline_preset: vqvae2::Preset,
    /// What the baselines predict: `reference` (each one's representation, BASELINES.md §0.7
    /// rule 1: vertices, ProbTalk3D's 53 scaled parameters; alias `vertices`), `params` (the
    /// 103-parameter port, rule 2) or `both`.
    #[arg(long, default_value = "reference")]
    pub baseline_space: crate::baselines::SpaceChoice,
    #[arg(long)]
    pub quiet: bool,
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
        if self.max_clips == Some(0) {
            bail!("--max-clips 0: evaluate at least one clip");
        }
        if !self.baselines {
            let d: Self = crate::run::flag_defaults();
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
/// `controllability.md/json` and Figure 3 into the run directory.
pub fn table1(run: &Path, a: &EvalOptions) -> Result<Table1> {
    a.check()?;
    let m = measure(run, a, true, true)?;
    let mut rows = published_table1();
    rows.extend(m.rows.iter().cloned());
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
    figure3(run, &m, a.flame.as_deref())?;
    Ok(Table1 {
        rows,
        measured: m,
        control_markdown,
    })
}
