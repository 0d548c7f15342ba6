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
pub mod encoder;
pub mod fused;
pub mod generator;
pub mod inference;
pub mod loader;
pub mod losses;
pub mod nearest;
pub mod progress;
pub mod quantizer;
pub mod stage1;
pub mod stage2;
pub mod train;
pub mod trainer;
pub mod transformer;

pub use blocks::Text;
pub use config::{Stage1Config, Variant};
pub use encoder::{Decoder, Encoder};
pub use generator::{GenerateError, Generator, Request, Stream, TextInput, TextKey};
pub use losses::{LossWeights, Losses};
pub use quantizer::{CodeUsage, Quantizer};
pub use stage1::{Batch, Stage1, Stage1Output};
pub use stage2::{Stage2, Stage2Batch, Stage2Config};
pub use transformer::Transformer;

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

/// Whether `device` is flex (the CPU backend), with or without autodiff: where the host
/// kernels of this crate run instead of tensor ops.
pub fn on_flex(device: &burn::tensor::Device) -> bool {
    device.clone().without_autodiff() == burn::tensor::Device::flex()
}

/// Runs `f` on a thread of rayon's pool, or inline when already on one.
///
/// The host kernels and flex split their work with rayon. Called from a thread outside the
/// pool, every parallel region injects its job, wakes the pool's threads and puts the caller
/// to sleep until they are done: two futex round trips per region, each a wake-up of a halted
/// vCPU on a virtual machine. From inside the pool the caller works on one half itself while
/// the other thread, usually still spinning from the last region, takes the other. Measured on
/// the B = 1 stage-1 forward of the paper's size (`strace -c -f`): 321 futex calls per
/// forward outside the pool, 25 inside. The inference entry points ([`Stage1::forward`],
/// [`Generator::generate`], [`Stream::push`]) go through this; a caller already on the pool
/// pays nothing.
pub fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::scope(|_| f())
    }
}

/// A tensor's values on the host as `f32` (every float tensor of the model converts).
pub fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensor converts to f32")
}

/// An integer tensor's values on the host as `usize` (codes, indices: never negative).
pub fn host_codes<const D: usize>(t: burn::tensor::Tensor<D, burn::tensor::Int>) -> Vec<usize> {
    t.into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .expect("int tensor converts to i64")
        .into_iter()
        .map(|v| v as usize)
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn in_pool_runs_on_a_pool_thread_and_returns_the_value() {
        // From outside the pool it moves there; from inside it stays on the same thread.
        assert_eq!(rayon::current_thread_index(), None);
        let (index, nested) = super::in_pool(|| {
            let here = rayon::current_thread_index();
            (here, super::in_pool(rayon::current_thread_index))
        });
        assert!(index.is_some());
        assert_eq!(nested, index);
        assert_eq!(super::in_pool(|| 6 * 7), 42);
    }
}
