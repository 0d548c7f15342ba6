//! What the stage-1 and stage-2 tests share.

#![allow(dead_code, unused_imports)]

use burn::tensor::{Device, Tensor, TensorData};
use vqvae2::{Batch, Stage1Config};

pub use testkit::{max_abs_diff, seeded};
pub use vqvae2::{host, host_codes};

/// A stage-1 batch of `face` (`b × t × 103`) with `lengths`, clip `i` of subject `i mod n_ids`
/// and a fixed text vector pattern.
pub fn stage1_batch(
    c: &Stage1Config,
    face: Vec<f32>,
    b: usize,
    t: usize,
    lengths: Vec<usize>,
    device: &Device,
) -> Batch {
    let mut ids = vec![0.0f32; b * c.n_ids];
    for i in 0..b {
        ids[i * c.n_ids + i % c.n_ids] = 1.0;
    }
    let text: Vec<f32> = (0..b * c.text_dim)
        .map(|i| ((i * 7 % 11) as f32 / 11.0) - 0.3)
        .collect();
    Batch {
        face: Tensor::from_data(TensorData::new(face, [b, t, 103]), device),
        lengths,
        identity: Tensor::from_data(TensorData::new(ids, [b, c.n_ids]), device),
        text: Tensor::from_data(TensorData::new(text, [b, c.text_dim]), device),
    }
}
