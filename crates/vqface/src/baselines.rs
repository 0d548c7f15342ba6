//! Table 1's baselines beside a vqface run: trained on the run's corpus, split and speech
//! features (`RUN/baselines/NAME-SPACE/`), loaded for `eval`, measured by the same protocol.
//!
//! Built: FaceFormer, in the reference's representation (BASELINES.md §0.7 rule 1: vertex
//! offsets from the clip's neutral face, decoded through the FLAME model `eval` uses) or as
//! the parameter-space port of rule 2 (the 103 FLAME parameters, template 0), on the run's
//! speech features at the frame rate (one audio key per frame in the alignment mask). The
//! reference's wav2vec 2.0 front end is the run's `--speech wav2vec2` when its weights are
//! given; rows say which.

use std::path::{Path, PathBuf};
use std::time::Instant;

use baselines::train::{Clips, load_faceformer, train_faceformer};
use baselines::{FaceFormer, FaceFormerConfig};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use flame::FlameLayer;
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, TrainConfig};

use crate::bail;
use crate::dataset::Prepared;
use crate::error::{Context, Result};
use crate::run::{RunConfig, identity_vector};

/// What a baseline predicts per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// Vertex offsets from the clip's neutral face, `3V` values (the reference's).
    Vertices,
    /// The 103 FLAME parameters (BASELINES.md §0.7 rule 2).
    Params,
}

impl Space {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "vertices" => Ok(Space::Vertices),
            "params" => Ok(Space::Params),
            other => bail!(
                "representation {other:?}: vertices (the reference's) or params (the 103-parameter port)"
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Space::Vertices => "vertices",
            Space::Params => "params",
        }
    }
}

/// The baselines that can be trained here.
pub const BUILT: &[&str] = &["faceformer"];

/// Where baseline `name` in `space` lives beside `run`.
pub fn dir(run: &Path, name: &str, space: Space) -> PathBuf {
    run.join("baselines")
        .join(format!("{name}-{}", space.name()))
}

/// The row name of a baseline.
pub fn label(name: &str, space: Space) -> String {
    let model = if name == "faceformer" {
        "FaceFormer"
    } else {
        name
    };
    match space {
        Space::Vertices => format!("{model}, vertex space"),
        Space::Params => format!("{model}, 103-param port"),
    }
}

/// FaceFormer's recipe: `paper` is the reference's (Adam 1e-4 constant, one clip per step,
/// 100 epochs, the reference loop, last epoch evaluated); `quick` fits the 2-core machine's
/// 10-minute budget: 8 clips per step (end-padded, exact), the incremental loop, 1e-3 (fewer,
/// larger steps, so a larger constant rate), 60 epochs in parameter space and 30 in vertex
/// space (a step there costs twice as much: the 14,529-wide output and loss).
pub fn faceformer_recipe(preset: &str, space: Space) -> Result<TrainConfig> {
    let (epochs, batch, lr) = match preset {
        "paper" => (100, 1, 1e-4),
        "quick" if space == Space::Vertices => (30, 8, 1e-3),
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
pub fn faceformer_config(
    data: &Prepared,
    cfg: &RunConfig,
    preset: &str,
    motion_dim: usize,
) -> FaceFormerConfig {
    FaceFormerConfig {
        // `quick`: the incremental loop for training (see FaceFormerConfig).
        incremental_training: preset != "paper",
        ..FaceFormerConfig::new(data.speech_dim, 1, cfg.stage1.n_ids, motion_dim)
    }
}

/// Per-frame motion of clip `c` in `space`: its parameters, or its vertices minus its
/// neutral face (FLAME with the clip's shape, zero expression and pose — §0.2's template).
pub fn clip_motion(
    data: &Prepared,
    layer: &FlameLayer,
    c: usize,
    space: Space,
) -> Result<Vec<f32>> {
    match space {
        Space::Params => Ok(data.faces[c].clone()),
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

/// What `train` did.
pub struct Trained {
    pub dir: PathBuf,
    pub seconds: f64,
}

/// Trains baseline `name` in `space` beside `run` on the run's prepared data (vertex space:
/// the clips decoded through `layer`, the FLAME model `eval` measures with), continuing a
/// run already started there (exact resume). Writes `timing.json` (wall-clock training
/// seconds, accumulated over calls) and the loss curve.
#[allow(clippy::too_many_arguments)]
pub fn train(
    run: &Path,
    name: &str,
    space: Space,
    preset: &str,
    data: &Prepared,
    cfg: &RunConfig,
    layer: &FlameLayer,
    device: &Device,
    quiet: bool,
) -> Result<Trained> {
    if name != "faceformer" {
        bail!(
            "baseline {name:?} is not built: {} (CodeTalker, FaceDiffuser and ProbTalk3D are specified in BASELINES.md and not yet written)",
            BUILT.join(", ")
        );
    }
    let started = Instant::now();
    let out = dir(run, name, space);
    let mut motion = vec![Vec::new(); data.faces.len()];
    for &c in data.split.train.iter().chain(&data.split.val) {
        motion[c] = clip_motion(data, layer, c, space)?;
    }
    let motion_dim = match space {
        Space::Params => corpus::FRAME_DIM,
        Space::Vertices => layer.n_verts() * 3,
    };
    let config = faceformer_config(data, cfg, preset, motion_dim);
    let recipe = faceformer_recipe(preset, space)?;
    let identity: Vec<Vec<f32>> = data
        .corpus
        .clips()
        .iter()
        .map(|m| identity_vector(cfg, Some(&m.subject)))
        .collect();
    let clips = Clips {
        speech: &data.speech,
        speech_dim: data.speech_dim,
        motion: &motion,
        motion_dim,
        frames: &data.frames,
        identity: &identity,
        train: &data.split.train,
        val: &data.split.val,
    };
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
            "space": space.name(),
        }))?,
    )?;
    crate::plot::loss_curve(&out, &format!("{} loss", label(name, space)))?;
    Ok(Trained { dir: out, seconds })
}

/// Training seconds a run directory's `timing.json` records.
pub fn read_timing(dir: &Path) -> Option<f64> {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("timing.json")).ok()?).ok()?;
    v.get("train_seconds")?.as_f64()
}

/// Whether baseline `name` in `space` beside `run` has finished training.
pub fn is_trained(run: &Path, name: &str, space: Space) -> bool {
    let state = dir(run, name, space).join("state.json");
    let Ok(bytes) = std::fs::read(&state) else {
        return false;
    };
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes) else {
        return false;
    };
    let cfg: Option<serde_json::Value> = std::fs::read(dir(run, name, space).join("config.json"))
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
    pub space: Space,
    device: Device,
}

impl FaceFormerModel {
    /// Loads baseline FaceFormer in `space` of `run`, checking it takes `speech_dim`-wide
    /// features (the run's).
    pub fn load(run: &Path, space: Space, speech_dim: usize, device: &Device) -> Result<Self> {
        let d = dir(run, "faceformer", space);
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
        if config.speech_dim != speech_dim {
            bail!(
                "{}: FaceFormer was trained on {}-d speech features, the run gives {}",
                d.display(),
                config.speech_dim,
                speech_dim
            );
        }
        let path = d.join("last.bpk");
        let model = load_faceformer(&path, &config, device)
            .with_context(|| format!("loading FaceFormer from {}", path.display()))?
            .valid();
        Ok(Self {
            model,
            config,
            space,
            device: device.clone(),
        })
    }

    /// The motion `(frames, motion_dim)` for a request — parameters, or vertex offsets from
    /// the neutral face (its text is not an input: FaceFormer has no emotion condition).
    /// Deterministic.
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
