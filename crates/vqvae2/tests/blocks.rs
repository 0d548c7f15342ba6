//! Building blocks against the NumPy reference in `tools/vqvae_reference.py`: the Rust side
//! runs padded batches, the reference runs the unpadded clip.

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use vqvae2::blocks::{DownBlock, Mask, NormOver, UpBlock};
use vqvae2::quantizer::codebook_from;

mod common;
use common::{host, host_codes, max_abs_diff};

fn fixture() -> serde_json::Value {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/blocks.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn flat(v: &serde_json::Value) -> Vec<f32> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(flat).collect(),
        x => vec![x.as_f64().unwrap() as f32],
    }
}

/// A fixture's array as a parameter of `shape`.
fn param<const D: usize>(
    v: &serde_json::Value,
    shape: [usize; D],
    device: &Device,
) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(flat(v), shape), device))
}

/// (C, L) values padded to (1, C, T) with `fill` in the padding.
fn padded(x: &[f32], c: usize, l: usize, t: usize, fill: f32, device: &Device) -> Tensor<3> {
    let mut v = vec![fill; c * t];
    for ci in 0..c {
        v[ci * t..ci * t + l].copy_from_slice(&x[ci * l..(ci + 1) * l]);
    }
    Tensor::from_data(TensorData::new(v, [1, c, t]), device)
}

fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let worst = max_abs_diff(got, want);
    assert!(
        worst < tol,
        "{what}: max deviation {worst} from the NumPy reference"
    );
}

#[test]
fn down_block_matches_unpadded_reference_whatever_the_padding() {
    let f = fixture();
    let d = &f["down"];
    let device = Device::flex();
    let (t, l) = (
        d["T"].as_u64().unwrap() as usize,
        d["L"].as_u64().unwrap() as usize,
    );
    let mut block = DownBlock::new(5, 4, &device);
    block.conv.weight = param(&d["w"], [4, 5, 3], &device);
    block.conv.bias = Some(param(&d["b"], [4], &device));
    block.norm.gamma = param(&d["gamma"], [4], &device);
    block.norm.beta = param(&d["beta"], [4], &device);
    let mask = Mask::new(&[l], t, &device);
    let want = flat(&d["out"]); // (4, ceil(L/2))
    let lo = l.div_ceil(2);
    // The host pass (`forward` on flex) and burn's operations, each against NumPy.
    for (fill, reference) in [(0.0, false), (7.5, false), (-3.0, false), (7.5, true)] {
        let x = padded(&flat(&d["x"]), 5, l, t, fill, &device);
        let y = host(if reference {
            block.forward_reference(x, &mask)
        } else {
            block.forward(x, &mask)
        });
        let got: Vec<f32> = (0..4)
            .flat_map(|c| y[c * t / 2..c * t / 2 + lo].to_vec())
            .collect();
        assert_close(&got, &want, 1e-4, "down block");
    }
}

#[test]
fn up_block_matches_unpadded_reference() {
    let f = fixture();
    let u = &f["up"];
    let device = Device::flex();
    let l = u["L"].as_u64().unwrap() as usize;
    let t = 8;
    let mut block = UpBlock::new(4, 3, &device);
    block.conv.weight = param(&u["w"], [4, 3, 3], &device);
    block.conv.bias = Some(param(&u["b"], [3], &device));
    block.norm.gamma = param(&u["gamma"], [3], &device);
    block.norm.beta = param(&u["beta"], [3], &device);
    let (m_in, m_out) = (
        Mask::new(&[l], t, &device),
        Mask::new(&[2 * l], 2 * t, &device),
    );
    let want = flat(&u["out"]); // (3, 2L)
    for (fill, reference) in [(0.0, false), (4.0, false), (4.0, true)] {
        let x = padded(&flat(&u["x"]), 4, l, t, fill, &device);
        let y = host(if reference {
            block.forward_reference(x, &m_in, &m_out)
        } else {
            block.forward(x, &m_in, &m_out)
        });
        let got: Vec<f32> = (0..3)
            .flat_map(|c| y[c * 2 * t..c * 2 * t + 2 * l].to_vec())
            .collect();
        assert_close(&got, &want, 1e-4, "up block");
    }
}

/// Values in [-1, 1) from a fixed linear congruential sequence.
fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn tensor3(v: Vec<f32>, dims: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, dims), device)
}

/// The host passes of the down block, the up block and the decoder's output convolution on
/// a padded batch of three lengths, at the model's width (so the gemms run on both cores),
/// with learnt-looking norms: equal to burn's operations on every frame, padding included.
#[test]
fn host_conv_blocks_match_burn_on_a_padded_batch() {
    for over in [NormOver::Time, NormOver::Frame] {
        host_conv_blocks_match_burn(over);
    }
}

fn host_conv_blocks_match_burn(over: NormOver) {
    let device = Device::flex();
    let (b, c, t) = (3, 96, 32);
    let lengths = [32, 19, 1];
    let mut down = DownBlock::new(c, c, &device);
    let mut up = UpBlock::new(c, c, &device);
    for (i, norm) in [&mut down.norm, &mut up.norm].into_iter().enumerate() {
        norm.over = over;
        let g: Vec<f32> = noise(c, 10 + i as u64)
            .iter()
            .map(|v| 1.0 + 0.5 * v)
            .collect();
        norm.gamma = Param::from_tensor(Tensor::from_data(TensorData::new(g, [c]), &device));
        norm.beta = Param::from_tensor(Tensor::from_data(
            TensorData::new(noise(c, 20 + i as u64), [c]),
            &device,
        ));
    }
    let x = tensor3(noise(b * c * t, 1), [b, c, t], &device);
    let mask = Mask::new(&lengths, t, &device);
    let half = mask.halve(&device);
    let worst = |a: Tensor<3>, r: Tensor<3>| {
        assert_eq!(a.dims(), r.dims());
        let (a, r) = (host(a), host(r));
        max_abs_diff(&a, &r)
    };
    let e = worst(
        down.forward(x.clone(), &mask),
        down.forward_reference(x.clone(), &mask),
    );
    assert!(e < 1e-4, "down block ({over:?}): host against burn {e}");
    let xh = tensor3(noise(b * c * t / 2, 2), [b, c, t / 2], &device);
    let e = worst(
        up.forward(xh.clone(), &half, &mask),
        up.forward_reference(xh, &half, &mask),
    );
    assert!(e < 1e-4, "up block ({over:?}): host against burn {e}");
    let conv = burn::nn::conv::Conv1dConfig::new(c, 7, 3).init(&device);
    let host_out = vqvae2::inference::output_conv(&conv, x.clone(), &mask).expect("on flex");
    let burn_out = conv.forward(vqvae2::blocks::replicate_pad(mask.fill_padding(x)));
    let e = worst(host_out, burn_out);
    assert!(e < 1e-4, "output conv: host against burn {e}");
}

#[test]
fn quantizer_codes_distances_and_loss_match() {
    let f = fixture();
    let q = &f["quant"];
    let device = Device::flex();
    let quant = codebook_from(flat(&q["codebook"]), 5, 4, &device);
    let z = Tensor::<2>::from_data(TensorData::new(flat(&q["z"]), [7, 4]), &device);
    assert_close(
        &host(quant.squared_distances(z.clone())),
        &flat(&q["d2"]),
        1e-4,
        "distances",
    );
    let idx = host_codes(quant.nearest(z.clone()));
    let want: Vec<usize> = q["indices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(idx, want);
    let valid = Tensor::<3>::from_data(TensorData::new(flat(&q["valid"]), [1, 7, 1]), &device);
    let out = quant.forward(z.reshape([1, 7, 4]), &valid, 0.25);
    let loss = host(out.loss)[0];
    let want = q["loss"].as_f64().unwrap() as f32;
    assert!(
        (loss - want).abs() < 1e-5 * want.max(1.0),
        "loss {loss} vs {want}"
    );
}
