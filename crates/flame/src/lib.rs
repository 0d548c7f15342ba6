//! The FLAME head model (Li et al. 2017, 2020 release) as a vertex layer.
//!
//! [`FlameModel`] holds the arrays, [`loader`] reads the official `generic_model.pkl` or a
//! converted `.npz`, [`FlameLayer`] runs FLAME's linear blend skinning on any burn device, and
//! [`synthetic`] builds the synthetic FLAME-layout head that ships in `data/` so everything
//! works without the license-gated model.

// Index loops read more clearly than iterator chains in the numeric kernels here.
#![allow(clippy::needless_range_loop)]

pub mod layer;
pub mod lip_metric;
pub mod loader;
pub mod mesh;
pub mod model;
/// `.npy`/`.npz` and the safe pickle reader live in [`formats`], shared with the other crates.
pub use formats::{npy, pickle};
pub mod regions;
pub mod rig;
pub mod synthetic;

pub use layer::{FlameLayer, rodrigues, to_vec};
pub use loader::{LoadOptions, load, load_npz, load_pkl, load_with, save_npz};
pub use model::{EXPR_DIM, FRAME_DIM, FlameError, FlameModel, JAW_DIM, JAW_JOINT, JOINT_NAMES};
pub use regions::{LIPS, Regions, UPPER_FACE};
