//! Building blocks against the NumPy reference in `tools/vqvae_reference.py`: the Rust side
//! runs padded batches, the reference runs the unpadded clip.

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use vqvae2::blocks::{DownBlock, Mask, UpBlock};
use vqvae2::quantizer::codebook_from;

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

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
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
    let worst = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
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
    for fill in [0.0, 7.5, -3.0] {
        let y = host(block.forward(padded(&flat(&d["x"]), 5, l, t, fill, &device), &mask));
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
    for fill in [0.0, 4.0] {
        let y = host(block.forward(
            padded(&flat(&u["x"]), 4, l, t, fill, &device),
            &m_in,
            &m_out,
        ));
        let got: Vec<f32> = (0..3)
            .flat_map(|c| y[c * 2 * t..c * 2 * t + 2 * l].to_vec())
            .collect();
        assert_close(&got, &want, 1e-4, "up block");
    }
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
    let idx: Vec<i64> = quant
        .nearest(z.clone())
        .into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .unwrap();
    let want: Vec<i64> = q["indices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap())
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
