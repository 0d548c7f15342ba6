//! `cli train`: stage 1 then stage 2 on a prepared corpus (the synthetic one by default).

use anyhow::Result;
use vqface::train::TrainRequest;

#[derive(clap::Args, Clone)]
pub struct TrainArgs {
    #[command(flatten)]
    request: TrainRequest,
}

pub fn run(a: TrainArgs) -> Result<()> {
    vqface::train::train(&a.request)?;
    Ok(())
}
