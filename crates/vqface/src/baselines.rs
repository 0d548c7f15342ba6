//! Table 1's baselines beside a vqface run: trained on the run's corpus, split and speech
//! features (`RUN/baselines/NAME/`), loaded for `eval`, measured by the same protocol.
//!
//! Built: FaceFormer, in parameter space (BASELINES.md §0.7 rule 2: the 103 FLAME parameters,
//! template 0) on the run's speech features at the frame rate (one audio key per frame in the
//! alignment mask). The vertex-space variant of rule 1 and the reference's wav2vec 2.0 front
//! end are not built yet; rows say what they are.

use std::path::{Path, PathBuf};
use std::time::Instant;

use baselines::train::{Clips, load_faceformer, train_faceformer};
use baselines::{FaceFormer, FaceFormerConfig};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, TrainConfig};

use crate::bail;
use crate::dataset::Prepared;
use crate::error::{Context, Result};
use crate::run::{RunConfig, identity_vector};

/// The baselines that can be trained here.
pub const BUILT: &[&str] = &["faceformer"];

/// Where a baseline of `run` lives.
pub fn dir(run: &Path, name: &str) -> PathBuf {
    run.join("baselines").join(name)
}

/// FaceFormer's recipe: `paper` is the reference's (Adam 1e-4 constant, one clip per step,
/// 100 epochs, last epoch evaluated); `quick` fits the 2-core machine's 10-minute budget
/// (25 epochs at 5e-4: a quarter of the epochs, so a larger constant rate).
pub fn faceformer_recipe(preset: &str) -> Result<TrainConfig> {
    let (epochs, batch, lr) = match preset {
        "paper" => (100, 1, 1e-4),
        "quick" => (60, 8, 1e-3),
        "tiny" => (2, 4, 1e-3),
        other => bail!("unknown preset {other:?} for a baseline: paper, quick or tiny"),
    };
    Ok(TrainConfig {
        epochs,
        batch_size: batch,
        lr_init: lr,
        lr_schedule: LrSchedule::Constant,
        log_every: 10,
        ..TrainConfig::default()
    })
}

/// FaceFormer's sizes for a run's data (3DMEAD benchmark sizes: d 64, 4 heads, period 25).
pub fn faceformer_config(data: &Prepared, cfg: &RunConfig, preset: &str) -> FaceFormerConfig {
    FaceFormerConfig {
        // `quick`: the incremental loop for training (see FaceFormerConfig).
        incremental_training: preset != "paper",
        ..FaceFormerConfig::new(data.speech_dim, 1, cfg.stage1.n_ids, corpus::FRAME_DIM)
    }
}

/// What `train` did.
pub struct Trained {
    pub dir: PathBuf,
    pub seconds: f64,
}

/// Trains baseline `name` beside `run` on the run's prepared data, continuing a run already
/// started there (exact resume). Writes
/// `timing.json` (wall-clock training seconds of this call) and the loss curve.
pub fn train(
    run: &Path,
    name: &str,
    preset: &str,
    data: &Prepared,
    cfg: &RunConfig,
    device: &Device,
    quiet: bool,
) -> Result<Trained> {
    if name != "faceformer" {
        bail!(
            "baseline {name:?} is not built: {} (CodeTalker, FaceDiffuser and ProbTalk3D are specified in BASELINES.md and not yet written)",
            BUILT.join(", ")
        );
    }
    let out = dir(run, name);
    let config = faceformer_config(data, cfg, preset);
    let recipe = faceformer_recipe(preset)?;
    let identity: Vec<Vec<f32>> = data
        .corpus
        .clips()
        .iter()
        .map(|m| identity_vector(cfg, Some(&m.subject)))
        .collect();
    let clips = Clips {
        speech: &data.speech,
        speech_dim: data.speech_dim,
        motion: &data.faces,
        motion_dim: corpus::FRAME_DIM,
        frames: &data.frames,
        identity: &identity,
        train: &data.split.train,
        val: &data.split.val,
    };
    let started = Instant::now();
    let opts = RunOptions {
        quiet,
        ..RunOptions::default()
    };
    let run_dir = RunDir::new(&out);
    train_faceformer(&run_dir, &config, &recipe, &clips, device, true, &opts)?;
    let seconds = started.elapsed().as_secs_f64();
    let previous = read_timing(&out).unwrap_or(0.0);
    crate::assets::write_file(
        &out.join("timing.json"),
        &serde_json::to_vec_pretty(&serde_json::json!({
            "train_seconds": previous + seconds,
            "preset": preset,
        }))?,
    )?;
    crate::plot::loss_curve(&out, "FaceFormer loss")?;
    Ok(Trained { dir: out, seconds })
}

/// Training seconds a run directory's `timing.json` records.
pub fn read_timing(dir: &Path) -> Option<f64> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("timing.json")).ok()?).ok()?;
    v.get("train_seconds")?.as_f64()
}

/// Whether baseline `name` of `run` has finished training.
pub fn is_trained(run: &Path, name: &str) -> bool {
    let state = dir(run, name).join("state.json");
    let Ok(bytes) = std::fs::read(&state) else {
        return false;
    };
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes) else {
        return false;
    };
    let cfg: Option<serde_json::Value> = std::fs::read(dir(run, name).join("config.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let epochs = cfg
        .as_ref()
        .and_then(|c| c["train"]["epochs"].as_u64())
        .unwrap_or(u64::MAX);
    v["epoch"].as_u64().is_some_and(|e| e >= epochs)
}

/// A trained FaceFormer of `run`, in evaluation mode; the reference evaluates the last epoch.
pub struct FaceFormerModel {
    pub model: FaceFormer,
    pub config: FaceFormerConfig,
    device: Device,
}

impl FaceFormerModel {
    pub fn load(run: &Path, data: &Prepared, device: &Device) -> Result<Self> {
        let d = dir(run, "faceformer");
        // The sizes as trained (config.json), whatever the preset was.
        let saved: serde_json::Value = serde_json::from_slice(
            &std::fs::read(d.join("config.json"))
                .with_context(|| format!("{}: FaceFormer is not trained", d.display()))?,
        )?;
        let config: FaceFormerConfig = serde_json::from_value(saved["faceformer"].clone())
            .with_context(|| {
                format!(
                    "{}: not a FaceFormer config",
                    d.join("config.json").display()
                )
            })?;
        if config.speech_dim != data.speech_dim {
            bail!(
                "{}: FaceFormer was trained on {}-d speech features, the run gives {}",
                d.display(),
                config.speech_dim,
                data.speech_dim
            );
        }
        let path = d.join("last.bpk");
        let model = load_faceformer(&path, &config, device)
            .with_context(|| format!("loading FaceFormer from {}", path.display()))?
            .valid();
        Ok(Self {
            model,
            config,
            device: device.clone(),
        })
    }

    /// The motion `(frames, 103)` for a request (its text is not an input: FaceFormer has
    /// no emotion condition). Deterministic.
    pub fn generate(&self, request: &vqvae2::Request) -> Result<Vec<f32>> {
        let dim = self.config.speech_dim;
        if request.speech.len() < request.frames * dim {
            bail!(
                "FaceFormer: {} speech values for {} frames of {dim}",
                request.speech.len(),
                request.frames
            );
        }
        let s = request.speech.len() / dim;
        let speech = Tensor::<3>::from_data(
            TensorData::new(request.speech[..s * dim].to_vec(), [1, s, dim]),
            &self.device,
        );
        let n = self.config.n_ids.max(1);
        let mut id = request.identity.to_vec();
        id.resize(n, 0.0);
        let id = Tensor::<2>::from_data(TensorData::new(id, [1, n]), &self.device);
        Ok(self.model.generate(speech, id, request.frames))
    }
}
