//! `cli eval`: Table 1 and/or Table 2 of a run beside the published numbers.

use std::path::PathBuf;

use anyhow::{Result, bail};
use vqface::eval::{self, EvalOptions};
use vqface::run::{RunChoice, refuse_unread};

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Print and write Table 1.
    #[arg(long)]
    table1: bool,
    /// Print and write Table 2 (the four ablation variants; trains missing ones).
    #[arg(long)]
    table2: bool,
    #[command(flatten)]
    run: RunChoice,
    /// For --table2: run directories of the variants (each run.json names its variant).
    #[arg(long, num_args = 1..)]
    variant_runs: Vec<PathBuf>,
    /// For --table2: also retrain every variant's stage 2 from these seeds (comma-separated)
    /// on its own stage 1 and report each seed's rows, their means and the order on both.
    #[arg(long, value_delimiter = ',')]
    stage2_seeds: Vec<u64>,
    #[command(flatten)]
    options: EvalOptions,
}

pub fn run(a: EvalArgs) -> Result<()> {
    if !a.table1 && !a.table2 {
        bail!("say what to evaluate: --table1 and/or --table2");
    }
    // Each table's options without it would be taken and not used.
    let o = &a.options;
    if !a.table1 {
        let t1 = [("--baselines", o.baselines), ("--no-control", o.no_control)];
        refuse_unread(&t1, "without --table1 (its options)")?;
    }
    if !a.table2 {
        let t2 = [
            ("--variant-runs", !a.variant_runs.is_empty()),
            ("--stage2-seeds", !a.stage2_seeds.is_empty()),
        ];
        refuse_unread(&t2, "without --table2 (its options)")?;
    }
    a.options.check()?;
    let run = a.run.resolve()?;
    if a.table1 {
        let t = eval::table1(&run, &a.options)?;
        print!("{}", eval::table_text("Table 1", &t.rows));
        print!("\n{}", eval::sync_text(&t.measured));
        if let Some(md) = &t.control_markdown {
            println!("\n{md}");
        }
    }
    if a.table2 {
        let t = eval::table2(&run, &a.variant_runs, &a.stage2_seeds, &a.options)?;
        print!("{}", eval::table_text("Table 2 (ablations)", &t.rows));
        println!("\n{}", t.order);
        if let Some(s) = &t.seeds_order {
            println!("\n{s}");
        }
    }
    Ok(())
}
