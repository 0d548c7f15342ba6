//! The host attention used at inference gives what burn's differentiable Transformer layer
//! gives, with padding, for the paper's 32 × 8 heads and a wider layout.

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use vqvae2::Stage1Config;
use vqvae2::Transformer;
use vqvae2::blocks::Mask;

fn host(t: Tensor<3>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

#[test]
fn host_attention_matches_burn_with_padding() {
    let device = Device::flex();
    for (d, heads) in [(256usize, 32usize), (64, 4)] {
        let c = Stage1Config {
            d_model: d,
            d_ff: 2 * d,
            ..Stage1Config::tiny()
        };
        let stack = Transformer::new(&c, 2, heads, &device).valid();
        let x = Tensor::<3>::random([2, 48, d], Distribution::Normal(0.0, 1.0), &device);
        let mask = Mask::new(&[48, 23], 48, &device);
        let fast = host(stack.forward(x.clone(), &mask));
        let reference = host(stack.forward_reference(x, &mask));
        let err = fast
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-4, "d {d}, heads {heads}: max error {err}");
        // Padding keys are ignored: changing padded inputs does not move valid outputs.
        let y = Tensor::<3>::random([2, 48, d], Distribution::Normal(0.0, 1.0), &device);
        let a = host(stack.forward(y.clone(), &mask));
        let y2 = y
            .clone()
            .slice_assign([1..2, 30..48, 0..d], Tensor::zeros([1, 18, d], &device));
        let b = host(stack.forward(y2, &mask));
        let row = 48 * d;
        let err = a[row..row + 23 * d]
            .iter()
            .zip(&b[row..row + 23 * d])
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 1e-5, "padding leaked: {err}");
    }
}
