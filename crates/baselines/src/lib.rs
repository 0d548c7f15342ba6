//! The Table 1 baselines of `../shared/BASELINES.md`, written from its description (no
//! reference code is copied), each a `Config` → `Module` in the house style, trained through
//! [`vqvae2::trainer`].
//!
//! - FaceFormer (§1) — [`faceformer`];
//! - CodeTalker (§2) — [`codetalker`] (stage 2) on the motion prior of [`prior`];
//! - FaceDiffuser (§3) — [`facediffuser`] with the schedule and samplers of [`diffusion`];
//! - ProbTalk3D (§4) — [`probtalk3d`] (stage 2) on the motion prior of [`prior`].
//!
//! Shared pieces written once: the periodic ALiBi bias, PPE and alignment mask of §0.5
//! ([`periodic`]; FaceFormer, CodeTalker), the learning2listen block and convolutional front
//! of §0.4 ([`l2l`]; CodeTalker, ProbTalk3D), the quantiser with both code-row layouts
//! ([`vq`]) and the VQ motion prior both two-stage models train first ([`prior`]).

pub mod codetalker;
pub mod diffusion;
pub mod facediffuser;
pub mod faceformer;
pub mod l2l;
pub mod objectives;
pub mod periodic;
pub mod prior;
pub mod probtalk3d;
pub mod train;
pub mod vq;

pub use codetalker::{CodeTalker, CodeTalkerConfig};
pub use facediffuser::{FaceDiffuser, FaceDiffuserConfig};
pub use faceformer::{FaceFormer, FaceFormerConfig};
pub use prior::{MotionPrior, PriorConfig};
pub use probtalk3d::{ProbTalk3D, ProbTalk3DConfig};
pub use train::{Clips, train_faceformer};

#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
    #[error(transparent)]
    Train(#[from] vqvae2::trainer::TrainError),
}

/// The checks the configs' `validate` share, each naming the field it refuses.
pub(crate) mod check {
    /// `width` (named `what`) is a positive multiple of a positive `heads`.
    pub fn heads(what: &str, width: usize, heads: usize) -> Result<(), String> {
        if width == 0 || heads == 0 || !width.is_multiple_of(heads) {
            return Err(format!(
                "{what} {width} must be a positive multiple of heads {heads}"
            ));
        }
        Ok(())
    }

    /// Every named size is positive.
    pub fn positive(sizes: &[(&str, usize)]) -> Result<(), String> {
        match sizes.iter().find(|(_, v)| *v == 0) {
            Some((name, _)) => Err(format!("{name} must be positive")),
            None => Ok(()),
        }
    }

    /// A dropout probability in [0, 1).
    pub fn dropout(what: &str, p: f64) -> Result<(), String> {
        if !(0.0..1.0).contains(&p) {
            return Err(format!("{what} {p} is not in [0, 1)"));
        }
        Ok(())
    }
}
