//! `cli device-check`: the model's three paths on a device against the CPU.

use std::path::PathBuf;

use anyhow::{Context, bail};
use vqvae2::device_check::{self, CheckConfig};
use vqvae2::{Backend, Preset};

#[derive(clap::Args)]
pub struct DeviceCheckArgs {
    /// The backend checked against flex (CPU): wgpu (a build with `--features vqvae2/wgpu`),
    /// or flex for the CPU self-test (every output then agrees exactly).
    #[arg(long, default_value = "wgpu")]
    backend: Backend,
    /// Model size: paper (the default: the size a GPU is for), quick or tiny.
    #[arg(long, default_value = "paper")]
    preset: Preset,
    /// Timed repetitions of each path after a warm-up (the median is printed).
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: DeviceCheckArgs) -> anyhow::Result<()> {
    let config = CheckConfig {
        preset: a.preset,
        rounds: a.rounds,
        seed: a.seed,
    };
    let report = device_check::run(a.backend, config).map_err(anyhow::Error::msg)?;
    println!("{report}");
    if let Some(path) = &a.json {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    if !report.passed() {
        bail!("{} disagrees with the CPU beyond the tolerance", a.backend);
    }
    Ok(())
}
