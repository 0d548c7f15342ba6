//! The Table 1 baselines of `../shared/BASELINES.md`, written from its description (no
//! reference code is copied), each a `Config` → `Module` in the house style, trained through
//! [`vqvae2::trainer`] and generating from the same [`vqvae2::Request`] as vqface.
//!
//! Built: FaceFormer (§1) — [`faceformer`]. The shared pieces of §0.5 (periodic ALiBi bias,
//! PPE, the alignment mask) are in [`periodic`], written once for FaceFormer and, later,
//! CodeTalker's stage 2. CodeTalker, FaceDiffuser and ProbTalk3D are not built yet.

pub mod faceformer;
pub mod periodic;
pub mod train;

pub use faceformer::{FaceFormer, FaceFormerConfig};
pub use train::{Clips, train_faceformer};

#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
    #[error(transparent)]
    Train(#[from] vqvae2::trainer::TrainError),
}
