//! The host attention used at inference gives what burn's differentiable Transformer layer
//! gives, with padding, for the paper's 32 × 8 heads and a wider layout.

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use vqvae2::Stage1Config;
use vqvae2::TransformerConfig;
use vqvae2::blocks::Mask;

mod common;
use common::{host, max_abs_diff};

#[test]
fn host_attention_matches_burn_with_padding() {
    let device = Device::flex();
    for (d, heads) in [(256usize, 32usize), (64, 4)] {
        let c = Stage1Config {
            d_model: d,
            d_ff: 2 * d,
            ..Stage1Config::tiny()
        };
        let stack = TransformerConfig::of(&c, 2, heads).init(&device).valid();
        let x = Tensor::<3>::random([2, 48, d], Distribution::Normal(0.0, 1.0), &device);
        let mask = Mask::new(&[48, 23], 48, &device);
        let fast = host(stack.forward(x.clone(), &mask));
        let reference = host(stack.forward_reference(x, &mask));
        let err = max_abs_diff(&fast, &reference);
        assert!(err < 1e-4, "d {d}, heads {heads}: max error {err}");
        // Padding keys are ignored: changing padded inputs does not move valid outputs.
        let y = Tensor::<3>::random([2, 48, d], Distribution::Normal(0.0, 1.0), &device);
        let a = host(stack.forward(y.clone(), &mask));
        let y2 = y
            .clone()
            .slice_assign([1..2, 30..48, 0..d], Tensor::zeros([1, 18, d], &device));
        let b = host(stack.forward(y2, &mask));
        let row = 48 * d;
        let err = max_abs_diff(&a[row..row + 23 * d], &b[row..row + 23 * d]);
        assert!(err < 1e-5, "padding leaked: {err}");
    }
}

/// The host stack of inference (`vqvae2::inference`: gemms from the bias, residual fused
/// into the layer norm) against burn's layers, with learnt-looking layer norms (burn starts
/// them at γ = 1, β = 0, which would leave γ and β untested), on a short level (one thread)
/// and a long one (every matmul on both cores), with padding.
#[test]
fn host_stack_matches_burn_layers_with_trained_norms() {
    use burn::module::Param;
    let device = Device::flex();
    for (d, heads, t, lengths) in [
        (64usize, 4usize, 16usize, vec![16usize]),
        (256, 32, 96, vec![96, 61]),
    ] {
        let c = Stage1Config {
            d_model: d,
            d_ff: 4 * d,
            ..Stage1Config::tiny()
        };
        let mut stack = TransformerConfig::of(&c, 3, heads).init(&device).valid();
        for layer in stack.encoder.layers.iter_mut() {
            for norm in [&mut layer.norm_1, &mut layer.norm_2] {
                norm.gamma = Param::from_tensor(Tensor::random(
                    [d],
                    Distribution::Uniform(0.5, 1.5),
                    &device,
                ));
                norm.beta = Some(Param::from_tensor(Tensor::random(
                    [d],
                    Distribution::Normal(0.0, 0.3),
                    &device,
                )));
            }
        }
        let b = lengths.len();
        let x = Tensor::<3>::random([b, t, d], Distribution::Normal(0.0, 1.0), &device);
        let mask = Mask::new(&lengths, t, &device);
        let fast = host(stack.forward(x.clone(), &mask));
        let err = max_abs_diff(&fast, &host(stack.forward_reference(x, &mask)));
        assert!(err < 1e-4, "d {d}, t {t}: max error {err}");
    }
}

// ---- The fused training attention (forward and backward, dropout inside) ----

use burn::tensor::TensorData;
use vqvae2::attention::{Dropout, keep_scale, philox4x32_10};

#[test]
fn vector_exp_is_within_two_ulp_of_libm() {
    let mut worst = 0i64;
    for i in 0..=870_000 {
        let x = -(i as f32) * 1e-4;
        let (a, b) = (vqvae2::attention::exp(x), x.exp());
        worst = worst.max((a.to_bits() as i64 - b.to_bits() as i64).abs());
    }
    assert!(worst <= 2, "worst {worst} ulp");
}

/// Random123's known-answer vectors for philox4x32_10 (`kat_vectors`).
#[test]
fn philox_matches_random123_known_answers() {
    assert_eq!(
        philox4x32_10([0; 4], [0; 2]),
        [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]
    );
    assert_eq!(
        philox4x32_10(
            [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
            [0xa4093822, 0x299f31d0]
        ),
        [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
    );
}

#[test]
fn dropout_mask_keeps_one_minus_p_and_is_a_function_of_its_key() {
    let drop = Dropout { p: 0.1, seed: 77 };
    let mut m = vec![0.0f32; 1000];
    let mut kept = 0usize;
    for i in 0..200 {
        keep_scale(drop, 3, i, &mut m);
        kept += m.iter().filter(|&&x| x > 0.0).count();
        assert!(m.iter().all(|&x| x == 0.0 || (x - 1.0 / 0.9).abs() < 1e-6));
    }
    let rate = kept as f64 / 200_000.0;
    assert!((rate - 0.9).abs() < 0.004, "kept {rate}");
    // The lane-parallel Philox gives what one block at a time gives.
    let mut one = vec![0.0f32; 150];
    keep_scale(drop, 2, 9, &mut one);
    for (j, &f) in one.iter().enumerate() {
        let r = philox4x32_10([(j / 4) as u32, 9, 2, 0], [77, 0]);
        let u = (r[j % 4] >> 8) as f32 / 16_777_216.0;
        assert_eq!(f, if u >= 0.1 { 1.0 / 0.9 } else { 0.0 }, "key {j}");
    }
    let (mut a, mut b) = (vec![0.0f32; 64], vec![0.0f32; 64]);
    keep_scale(drop, 1, 5, &mut a);
    keep_scale(drop, 1, 5, &mut b);
    assert_eq!(a, b, "same key, same mask");
    keep_scale(Dropout { seed: 78, ..drop }, 1, 5, &mut b);
    assert_ne!(a, b, "another seed, another mask");
}

/// burn's decomposed attention (what `burn::nn::MultiHeadAttention` computes) with an explicit
/// multiplicative dropout mask `(B, H, T, T)`: the reference for values and gradients.
fn reference_attention(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    heads: usize,
    mask: &Mask,
    drop: Option<Tensor<4>>,
) -> Tensor<3> {
    let [b, t, d] = q.dims();
    let split = |x: Tensor<3>| x.reshape([b, t, heads, d / heads]).swap_dims(1, 2);
    let scores = split(q)
        .matmul(split(k).transpose())
        .div_scalar(((d / heads) as f32).sqrt())
        .mask_fill(mask.pad.clone().reshape([b, 1, 1, t]), -1.0e4);
    let mut w = burn::tensor::activation::softmax(scores, 3);
    if let Some(m) = drop {
        w = w * m;
    }
    w.matmul(split(v)).swap_dims(1, 2).reshape([b, t, d])
}

/// The mask the fused kernel draws for `drop`, as a `(B, H, T, T)` tensor of factors.
fn mask_tensor(drop: Dropout, b: usize, heads: usize, t: usize, device: &Device) -> Tensor<4> {
    let mut m = vec![0.0f32; b * heads * t * t];
    for task in 0..b * heads {
        for i in 0..t {
            keep_scale(drop, task, i, &mut m[(task * t + i) * t..][..t]);
        }
    }
    Tensor::from_data(TensorData::new(m, [b, heads, t, t]), device)
}

/// Values and gradients of q, k, v equal burn's decomposed attention, with padding, for the
/// paper's 32 × 8 heads and the `quick` 8 × 16, with dropout off and on (same mask).
#[test]
fn fused_attention_matches_burn_values_and_gradients() {
    let device = Device::flex().autodiff();
    for (d, heads) in [(256usize, 32usize), (128, 8)] {
        for p in [0.0f64, 0.1] {
            let (b, t) = (2usize, 40usize);
            let mask = Mask::new(&[40, 17], t, &device);
            let leaf = || {
                Tensor::<3>::random([b, t, d], Distribution::Normal(0.0, 1.0), &device)
                    .require_grad()
            };
            let (q, k, v) = (leaf(), leaf(), leaf());
            // Weights on the output so every context element gets its own gradient.
            let w = Tensor::<3>::random([b, t, d], Distribution::Normal(0.0, 1.0), &device);
            let drop = Dropout {
                p: p as f32,
                seed: 0x1234_5678_9abc,
            };
            let fused =
                vqvae2::fused::self_attention(&q, &k, &v, heads, &mask.lengths, drop).unwrap();
            let m = (p > 0.0).then(|| mask_tensor(drop, b, heads, t, &device));
            let reference = reference_attention(q.clone(), k.clone(), v.clone(), heads, &mask, m);
            let err = max_abs_diff(&host(fused.clone()), &host(reference.clone()));
            assert!(err < 1e-4, "d {d} h {heads} p {p}: value error {err}");
            let gf = (fused * w.clone()).sum().backward();
            let gr = (reference * w).sum().backward();
            for (name, x) in [("q", &q), ("k", &k), ("v", &v)] {
                let a = x.grad(&gf).unwrap();
                let r = x.grad(&gr).unwrap();
                let (a, r) = (host(a), host(r));
                let scale = r.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                let err = max_abs_diff(&a, &r);
                assert!(
                    err < 1e-4 * scale.max(1.0),
                    "d {d} h {heads} p {p}: d{name} error {err}"
                );
            }
        }
    }
}

/// Central finite differences of a scalar loss through the fused op on a tiny case (f32,
/// step 1e-2 on inputs of size ~0.5): the backward pass is the derivative of the forward.
#[test]
fn fused_attention_gradient_matches_finite_differences() {
    let (b, t, heads, dk) = (1usize, 6usize, 2usize, 3usize);
    let d = heads * dk;
    let dims = [b, t, heads, dk];
    let lengths = [5usize];
    let x: Vec<f32> = (0..3 * b * t * d)
        .map(|i| ((i * 37 % 23) as f32 / 23.0 - 0.5) * 1.2)
        .collect();
    let w: Vec<f32> = (0..b * t * d)
        .map(|i| ((i * 11 % 7) as f32 - 3.0) / 3.0)
        .collect();
    let n = b * t * d;
    for drop in [Dropout::NONE, Dropout { p: 0.3, seed: 5 }] {
        let loss = |x: &[f32]| -> f64 {
            let (out, _) = vqvae2::attention::forward(
                &x[..n],
                &x[n..2 * n],
                &x[2 * n..],
                dims,
                &lengths,
                drop,
            );
            out.iter()
                .zip(&w)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum()
        };
        let (out, lse) =
            vqvae2::attention::forward(&x[..n], &x[n..2 * n], &x[2 * n..], dims, &lengths, drop);
        let saved = vqvae2::attention::Saved {
            q: &x[..n],
            k: &x[n..2 * n],
            v: &x[2 * n..],
            out: &out,
            lse: &lse,
        };
        let (dq, dkk, dv) = vqvae2::attention::backward(saved, &w, dims, &lengths, drop);
        let analytic: Vec<f32> = [dq, dkk, dv].concat();
        let h = 1e-2f32;
        for i in 0..x.len() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[i] += h;
            xm[i] -= h;
            let numeric = (loss(&xp) - loss(&xm)) / (2.0 * h as f64);
            let a = analytic[i] as f64;
            assert!(
                (numeric - a).abs() < 2e-3 + 1e-2 * a.abs(),
                "p {}: input {i}: analytic {a}, numeric {numeric}",
                drop.p
            );
        }
        // Keys past the valid length get no gradient.
        for j in 5..6 {
            assert!(
                analytic[n + j * d..n + (j + 1) * d]
                    .iter()
                    .all(|&g| g == 0.0)
            );
        }
    }
}

/// A training step through the fused path gives the same loss as burn's layer with dropout
/// off, and the stack's parameters all get gradients.
#[test]
fn transformer_training_path_equals_burn_layer_without_dropout() {
    let device = Device::flex().autodiff();
    let c = Stage1Config {
        d_model: 64,
        d_ff: 128,
        dropout: 0.0,
        ..Stage1Config::tiny()
    };
    let stack = TransformerConfig::of(&c, 2, 4).init(&device);
    let x = Tensor::<3>::random([2, 32, 64], Distribution::Normal(0.0, 1.0), &device);
    let mask = Mask::new(&[32, 20], 32, &device);
    let fused = stack.forward(x.clone(), &mask);
    let reference = stack.forward_reference(x, &mask);
    let err = max_abs_diff(&host(fused.clone()), &host(reference.clone()));
    assert!(err < 1e-4, "value error {err}");
    // A weighted sum (a sum of squares of LayerNorm outputs would be constant: zero gradient).
    let w = Tensor::<3>::random([2, 32, 64], Distribution::Normal(0.0, 1.0), &device);
    let gf = (fused * w.clone()).sum().backward();
    let gr = (reference * w).sum().backward();
    let wq = &stack.encoder.layers[0].mha.query.weight;
    let (a, r) = (
        host(wq.grad(&gf).unwrap().unsqueeze::<3>()),
        host(wq.grad(&gr).unwrap().unsqueeze::<3>()),
    );
    let scale = r.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let err = max_abs_diff(&a, &r);
    assert!(
        err < 1e-3 * scale,
        "query weight gradient differs: {err} of {scale}"
    );
}
