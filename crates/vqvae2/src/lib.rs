//! The conditional hierarchical VQ-VAE of "Emotion-controllable 3D Talking Face Generation with
//! Hierarchical Disentanglement-guided VQ-VAE" (Chen, Sun, Zhu), on burn.
//!
//! Stage 1 ([`Stage1`]) learns a two-level discrete prior of face motion, conditioned on
//! identity and text. The crate takes tensors — face parameters `(B, T, 103)`, valid lengths,
//! identity `(B, n_ids)`, text embedding `(B, text_dim)` — never files.

// Index loops read more clearly than iterator chains in the numeric code here.
#![allow(clippy::needless_range_loop)]

pub mod attention;
pub mod blocks;
pub mod config;
pub mod generator;
pub mod progress;
pub mod quantizer;
pub mod stage1;
pub mod stage2;
pub mod train;
pub mod train2;

pub use config::{Stage1Config, Variant};
pub use generator::{GenerateError, Generator, Request};
pub use quantizer::{CodeUsage, Quantizer};
pub use stage1::{Batch, Stage1, Stage1Output};
pub use stage2::{Stage2, Stage2Batch, Stage2Config};

/// The compute device named on a command line: `flex` (CPU, always built) or `wgpu` (GPU, with
/// the crate's `wgpu` feature).
pub fn device_from_name(name: &str) -> Result<burn::tensor::Device, String> {
    match name {
        "flex" | "cpu" => Ok(burn::tensor::Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(burn::tensor::Device::wgpu(Default::default())),
        #[cfg(not(feature = "wgpu"))]
        "wgpu" => {
            Err("this build has no wgpu backend: rebuild with `--features vqvae2/wgpu`".into())
        }
        other => Err(format!("unknown backend {other:?}: expected flex or wgpu")),
    }
}
