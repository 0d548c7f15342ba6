//! `cli eval`: Table 1 and/or Table 2 of a run beside the published numbers.

use std::path::PathBuf;

use anyhow::{Result, bail};
use vqface::baselines::{BaselineKind, SpaceChoice};
use vqface::eval::{self, EvalOptions};
use vqface::run::refuse_unread;

use crate::args::RunArgs;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Print and write Table 1.
    #[arg(long)]
    table1: bool,
    /// Print and write Table 2 (the four ablation variants; trains missing ones).
    #[arg(long)]
    table2: bool,
    /// Measure how the jaw follows these recordings (real speech without 3D ground truth):
    /// audio files or folders of them (.wav, .flac, .mp3, .ogg, .m4a; a folder's files in name
    /// order). Writes RUN/recordings.json, .md and the frame strip recordings.png.
    #[arg(long, num_args = 1..)]
    recordings: Vec<PathBuf>,
    /// What each codebook level carries: stage 1's codes of the ground truth against emotion,
    /// intensity and subject, how long a code lasts, and the test clips decoded with a level
    /// held at one code. Writes RUN/codes.json and codes.md.
    #[arg(long)]
    codes: bool,
    #[command(flatten)]
    run: RunArgs,
    /// For --table2: run directories of the variants (each run.json names its variant).
    #[arg(long, num_args = 1..)]
    variant_runs: Vec<PathBuf>,
    /// For --table2: also retrain every variant's stage 2 from these seeds (comma-separated)
    /// on its own stage 1 and report each seed's rows, their means and the order on both.
    #[arg(long, value_delimiter = ',')]
    stage2_seeds: Vec<u64>,
    #[command(flatten)]
    options: EvalOptionArgs,
}

/// The options of `cli eval`; their defaults are `EvalOptions::default()` (a test checks).
#[derive(clap::Args, Clone, Debug)]
pub struct EvalOptionArgs {
    /// Sampled generations per test clip (MEE, CE and Diversity need ≥ 2; at most 100).
    #[arg(long, default_value_t = 10)]
    samples: usize,
    /// Also write each clip's samples as `RUN/eval_samples/CLIP.npy`, as `generate` writes
    /// params.npy: (T, 103) for one sample, (S, T, 103) for more.
    #[arg(long)]
    save_samples: bool,
    /// Evaluate only the first N test clips.
    #[arg(long)]
    max_clips: Option<usize>,
    /// FLAME model (default: the synthetic head in data/) and its region files.
    #[arg(long)]
    flame: Option<PathBuf>,
    /// The lip vertex list of --flame, one index a line, for LVE (default: the synthetic
    /// head's).
    #[arg(long)]
    lips: Option<PathBuf>,
    /// The upper-face vertex list of --flame, one index a line, for FDD (default: the
    /// synthetic head's).
    #[arg(long)]
    upper: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Skip the controllability measurement of --table1 (emotion and identity swaps).
    #[arg(long)]
    no_control: bool,
    /// Also measure Table 1's baselines (FaceFormer, CodeTalker, the benchmark's emotion-less
    /// B-FaceDiffuser, ProbTalk3D) on the same clips by the same protocol, training any that
    /// is missing beside the run (`RUN/baselines/NAME-SPACE/`) on the run's corpus, split and
    /// speech features.
    #[arg(long)]
    baselines: bool,
    /// Only these baselines (comma-separated; default: Table 1's four; `facediffuser` is
    /// ProbTalk3D's emotion-conditioned FaceDiffuser).
    #[arg(long, value_delimiter = ',')]
    baseline_models: Vec<BaselineKind>,
    /// Recipe for baselines trained by --baselines: `quick` (fits the 2-core machine) or
    /// `paper` (the reference's).
    #[arg(long, default_value = "quick")]
    baseline_preset: vqvae2::Preset,
    /// What the baselines predict: `reference` (each one's representation, BASELINES.md §0.7
    /// rule 1: vertices, ProbTalk3D's 53 scaled parameters; alias `vertices`), `params` (the
    /// 103-parameter port, rule 2) or `both`.
    #[arg(long, default_value = "reference")]
    baseline_space: SpaceChoice,
    /// Train each missing baseline under this time budget for all its stages instead of its
    /// recipe's epochs: minutes, or `run` (the run's own training time: equal budgets). Split
    /// between a prior and its model as the recipe's epochs are; recorded in timing.json.
    #[arg(long, value_name = "MINUTES|run")]
    baseline_budget: Option<vqface::baselines::Budget>,
    /// For --table1: every model over N seeds (the own one, then 7, 11, 13, …): vqface's
    /// stage 2 retrained on its stage 1 (`RUN-s2seedN`), each baseline of --baselines trained
    /// anew (`RUN/baselines/NAME-SPACE-seedN/`); each seed's rows and the mean ± std.
    #[arg(long, default_value_t = 1)]
    seeds: usize,
    #[arg(long)]
    quiet: bool,
}

impl From<EvalOptionArgs> for EvalOptions {
    fn from(a: EvalOptionArgs) -> Self {
        Self {
            samples: a.samples,
            save_samples: a.save_samples,
            max_clips: a.max_clips,
            flame: a.flame,
            lips: a.lips,
            upper: a.upper,
            seed: a.seed,
            no_control: a.no_control,
            baselines: a.baselines,
            baseline_models: a.baseline_models,
            baseline_preset: a.baseline_preset,
            baseline_space: a.baseline_space,
            baseline_budget: a.baseline_budget,
            seeds: a.seeds,
            quiet: a.quiet,
        }
    }
}

pub fn run(a: EvalArgs) -> Result<()> {
    if !a.table1 && !a.table2 && !a.codes && a.recordings.is_empty() {
        bail!("say what to evaluate: --table1, --table2, --codes and/or --recordings FILE...");
    }
    // Each table's options without it would be taken and not used.
    let o = &a.options;
    if !a.table1 {
        let t1 = [
            ("--baselines", o.baselines),
            ("--no-control", o.no_control),
            ("--seeds", o.seeds != 1),
        ];
        refuse_unread(&t1, "without --table1 (its options)")?;
    }
    if !a.table2 {
        let t2 = [
            ("--variant-runs", !a.variant_runs.is_empty()),
            ("--stage2-seeds", !a.stage2_seeds.is_empty()),
        ];
        refuse_unread(&t2, "without --table2 (its options)")?;
    }
    let options = EvalOptions::from(a.options);
    options.check()?;
    // Checked before the run is looked for and loaded.
    let recordings = audio_files(&a.recordings)?;
    let run = vqface::run::RunChoice::from(a.run).resolve()?;
    if a.table1 {
        let t = eval::table1(&run, &options)?;
        print!("{}", eval::table_text("Table 1", &t.rows));
        print!("\n{}", eval::sync_text(&t.measured));
        if let Some(md) = &t.control_markdown {
            println!("\n{md}");
        }
        if let Some(s) = &t.measured.silence {
            println!("\n{}", eval::silence_text(s));
        }
    }
    if a.table2 {
        let t = eval::table2(&run, &a.variant_runs, &a.stage2_seeds, &options)?;
        print!("{}", eval::table_text("Table 2 (ablations)", &t.rows));
        println!("\n{}", t.order);
        if let Some(s) = &t.seeds_order {
            println!("\n{s}");
        }
    }
    if a.codes {
        print!("\n{}", eval::levels_text(&eval::codes(&run, &options)?));
    }
    if !recordings.is_empty() {
        let r = eval::recordings(&run, &recordings, &options)?;
        print!("\n{}", eval::recordings_text(&r));
    }
    Ok(())
}

/// Audio extensions a folder given to --recordings is searched for.
const AUDIO_EXTENSIONS: [&str; 6] = ["wav", "flac", "mp3", "ogg", "m4a", "mp4"];

/// Files as given; a folder's audio files (by extension) in name order.
fn audio_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in paths {
        if !p.is_dir() {
            if !p.is_file() {
                bail!("--recordings {}: no such file or folder", p.display());
            }
            files.push(p.clone());
            continue;
        }
        let entries = std::fs::read_dir(p)
            .map_err(|e| anyhow::anyhow!("--recordings {}: {e}", p.display()))?;
        let mut found: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| {
                let ext = f.extension().and_then(|e| e.to_str()).unwrap_or("");
                AUDIO_EXTENSIONS.contains(&ext.to_ascii_lowercase().as_str())
            })
            .collect();
        if found.is_empty() {
            bail!(
                "--recordings {}: the folder has no audio files",
                p.display()
            );
        }
        found.sort();
        files.extend(found);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::parse;

    /// The flags' defaults and the library's are one set of values.
    #[test]
    fn no_options_are_the_default_options() {
        assert_eq!(
            EvalOptions::from(parse::<EvalOptionArgs>(&["eval"])),
            EvalOptions::default()
        );
    }
}
