use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use flame::Regions;
use flame::npy::NpyArray;
use metrics::Evaluator;

#[derive(clap::Args)]
pub struct MetricsArgs {
    /// Ground-truth vertices (T, V, 3).
    #[arg(long)]
    gt: PathBuf,
    /// Predicted vertices (S, T, V, 3), or (T, V, 3) for one sample. Sample 0 is used for MVE,
    /// LVE and FDD; MEE, CE and Diversity need S ≥ 2.
    #[arg(long)]
    pred: PathBuf,
    /// Template vertices (V, 3) that FDD measures motion against.
    #[arg(long)]
    template: PathBuf,
    /// Lip vertex indices, one per line.
    #[arg(long)]
    lip: PathBuf,
    /// Upper-face vertex indices, one per line.
    #[arg(long)]
    upper: PathBuf,
    /// Seed of Diversity's random halves.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn floats(a: &NpyArray, p: &Path) -> Result<Vec<f32>> {
    a.to_f32()
        .with_context(|| format!("{}: expected numbers, got {}", p.display(), a.dtype_name()))
}

pub fn run(a: MetricsArgs) -> Result<()> {
    let template = NpyArray::read(&a.template)?;
    template.expect_shape(&a.template, &[None, Some(3)])?;
    let v = template.shape[0];
    let gt = NpyArray::read(&a.gt)?;
    gt.expect_shape(&a.gt, &[None, Some(v), Some(3)])?;
    if gt.shape[0] == 0 {
        bail!("{}: no frames", a.gt.display());
    }
    let pred = NpyArray::read(&a.pred)?;
    let (s, t) = match pred.shape.len() {
        3 => (1, pred.shape[0]),
        4 => (pred.shape[0], pred.shape[1]),
        _ => bail!(
            "{}: expected (S, T, {v}, 3) or (T, {v}, 3), got {:?}",
            a.pred.display(),
            pred.shape
        ),
    };
    if pred.shape[pred.shape.len() - 2..] != [v, 3] || t != gt.shape[0] || s == 0 {
        bail!(
            "{}: shape {:?} does not match ground truth {} of shape {:?}",
            a.pred.display(),
            pred.shape,
            a.gt.display(),
            gt.shape
        );
    }
    let lips = Regions::read_index_file(&a.lip, v)?;
    let upper = Regions::read_index_file(&a.upper, v)?;
    let mut e = Evaluator::new(floats(&template, &a.template)?, lips, upper, a.seed)
        .with_context(|| format!("{}", a.template.display()))?;
    let gtv = floats(&gt, &a.gt)?;
    let pv = floats(&pred, &a.pred)?;
    let per = pv.len() / s;
    let samples: Vec<&[f32]> = pv.chunks(per).collect();
    e.add_clip(&gtv, &samples)
        .with_context(|| format!("{} vs {}", a.gt.display(), a.pred.display()))?;
    let r = e.finish()?;
    println!("{}", serde_json::to_string_pretty(&r)?);
    Ok(())
}
