//! Checkpoints written with the first module layout (flat `down_bottom`, `quantizer_top`, …,
//! `output` fields) load into today's grouped models through the key-remapping table and give
//! the same outputs (to float rounding; codes exactly). The fixtures were written by the first layout's code on the
//! tiny configuration with every optional part on (face statistics, 4-d lookup, EMA), seed 7.

use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;
use vqvae2::stage2::Codes;
use vqvae2::{Batch, Stage1Config, Stage2Config};

mod common;
use common::{host, max_abs_diff, seeded};

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn outputs() -> Value {
    serde_json::from_slice(&std::fs::read(fixture("v1_tiny_outputs.json")).expect("fixture"))
        .expect("json")
}

/// The fixture writer's stage-1 and stage-2 configurations.
fn configs(expected: &Value) -> (Stage1Config, Stage2Config) {
    let c1 = serde_json::from_value(expected["stage1_config"].clone()).expect("stage-1 config");
    let c2 = serde_json::from_value(expected["stage2_config"].clone()).expect("stage-2 config");
    (c1, c2)
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number") as f32)
        .collect()
}

/// Equal to float rounding: the fixtures were written before the AVX-512 gemm kernels and the
/// fused attention's vector `exp`, which round differently (a wrong key mapping moves outputs
/// by orders of magnitude more).
fn assert_close(got: Vec<f32>, want: Vec<f32>, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-6);
    let err = max_abs_diff(&got, &want);
    assert!(err <= 1e-5 * scale, "{what}: max error {err} of {scale}");
}

fn batch(device: &Device) -> Batch {
    let (b, t) = (2, 40);
    let face: Vec<f32> = (0..b * t * 103)
        .map(|i| ((i % 103) as f32 * 0.1 + (i / 103) as f32 * 0.05).sin() * 0.3)
        .collect();
    let ids = vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let text: Vec<f32> = (0..b * 8)
        .map(|i| ((i * 7 % 11) as f32 / 11.0) - 0.3)
        .collect();
    Batch {
        face: Tensor::from_data(TensorData::new(face, [b, t, 103]), device),
        lengths: vec![40, 23],
        identity: Tensor::from_data(TensorData::new(ids, [b, 4]), device),
        text: Tensor::from_data(TensorData::new(text, [b, 8]), device),
    }
}

/// Stage 1's reconstruction (to float rounding) and bottom codes (exactly) as the fixture's.
fn assert_stage1(out: vqvae2::Stage1Output, expected: &Value) {
    assert_close(
        host(out.recon),
        floats(&expected["stage1_recon"]),
        "stage-1 recon",
    );
    assert_eq!(
        host(out.bottom_codes.float()),
        floats(&expected["stage1_bottom_codes"])
    );
}

#[test]
fn first_layout_checkpoints_load_and_give_the_same_outputs() {
    let _g = seeded();
    let device = Device::flex();
    let expected = outputs();
    // The stage-2 config of the first layout holds its loss weights as an array.
    assert!(expected["stage2_config"]["weights"].is_array());
    let (c1, c2) = configs(&expected);
    assert_eq!(c2.weights.expression, 6.0);
    let mut s1 = c1.init(&device);
    let bytes = std::fs::read(fixture("v1_tiny_stage1.bpk")).unwrap();
    vqvae2::loader::load_model_bytes(&mut s1, bytes).expect("first-layout stage 1 loads");
    let mut s2 = c2.init(&c1, &device);
    let bytes = std::fs::read(fixture("v1_tiny_stage2.bpk")).unwrap();
    vqvae2::loader::load_model_bytes(&mut s2, bytes).expect("first-layout stage 2 loads");

    let batch = batch(&device);
    let out = s1.forward(&batch);
    let total = out.loss.total.clone();
    assert_stage1(out, &expected);
    assert_close(
        host(total),
        vec![expected["stage1_total"].as_f64().unwrap() as f32],
        "stage-1 loss",
    );
    let speech: Vec<f32> = (0..2 * 40 * 12)
        .map(|i| ((i * 13 % 17) as f32 / 17.0) - 0.5)
        .collect();
    let speech = Tensor::<3>::from_data(TensorData::new(speech, [2, 40, 12]), &device);
    let o2 = s2.forward::<rand_chacha::ChaCha8Rng>(
        &s1,
        speech,
        &batch.lengths,
        &batch.identity,
        &batch.text,
        Codes::ArgMin,
    );
    assert_close(
        host(o2.face),
        floats(&expected["stage2_face"]),
        "stage-2 face",
    );
    let codes: Vec<usize> =
        serde_json::from_value(expected["stage2_bottom_codes"].clone()).unwrap();
    assert_eq!(o2.bottom_codes, codes);
}

#[test]
fn a_seed_draws_the_same_initial_model_as_the_first_layout() {
    // Grouping the modules must not change the order in which parameters are drawn: the
    // fresh model from the fixture writer's seed reproduces the first layout's outputs.
    let _g = seeded();
    let device = Device::flex();
    let expected = outputs();
    let (c1, c2) = configs(&expected);
    // As the writer did: both models built, then stage 1 run (burn draws some parameters
    // when first used).
    device.seed(7);
    let s1 = c1.init(&device);
    let _s2 = c2.init(&c1, &device);
    assert_close(
        host(s1.forward(&batch(&device)).recon),
        floats(&expected["stage1_recon"]),
        "fresh model's recon",
    );
}

/// Weights of another size (a run whose configuration was edited, or the wrong run's file)
/// are refused in a few lines that say how many tensors do not fit and show the first with
/// both shapes; the error once listed all ~200 mismatches, twice (as saved and remapped).
#[test]
fn weights_of_another_size_are_refused_with_a_short_error() {
    // It draws from the device RNG, so it must not run between another test's seed and
    // that test's draws.
    let _g = seeded();
    let device = Device::flex();
    let small = Stage1Config::tiny();
    let mut big = small.clone();
    big.d_model *= 2;
    big.d_ff *= 2;
    let bytes = vqvae2::loader::model_bytes(&small.init(&device)).unwrap();
    let mut model = big.init(&device);
    let e = vqvae2::loader::load_model_bytes(&mut model, bytes.clone()).unwrap_err();
    assert!(e.len() < 600, "{} characters: {e}", e.len());
    let d = small.d_model;
    assert!(e.contains("tensors do not fit the model"), "{e}");
    assert!(
        e.contains(&format!(
            "'encoder.down.0.conv.weight': expected Shape {{ dims: [{}, 103, 3] }}, found \
             Shape {{ dims: [{d}, 103, 3] }}",
            2 * d
        )),
        "{e}"
    );
    // One size off: the one tensor is named.
    let mut codes = small.clone();
    codes.top_codes += 4;
    let mut model = codes.init(&device);
    let e = vqvae2::loader::load_model_bytes(&mut model, bytes.clone()).unwrap_err();
    assert!(e.starts_with("1 of "), "{e}");
    assert!(e.contains("quantizers.top.codebook"), "{e}");
    // And the right size still loads.
    let mut same = small.init(&device);
    vqvae2::loader::load_model_bytes(&mut same, bytes).unwrap();
}

/// A stage 1 written before the quantizer's EMA statistics and projection were modules of
/// their own (`ema_count`, `ema_sum`, `proj_in`, `proj_out` beside the codebook; every run of
/// `quick` has both) loads through the remapping table and gives the same outputs. Written by
/// commit c7526a1's code on the tiny configuration with EMA and a 4-d lookup, seed 11, on a
/// 2-core AMD EPYC (AVX2); on that machine the outputs are bit-identical.
#[test]
fn checkpoints_with_flat_quantizer_parts_load_and_give_the_same_outputs() {
    let _g = seeded();
    let device = Device::flex();
    let expected: Value =
        serde_json::from_slice(&std::fs::read(fixture("v2_tiny_outputs.json")).expect("fixture"))
            .expect("json");
    let c1: Stage1Config = serde_json::from_value(expected["stage1_config"].clone()).unwrap();
    assert!(c1.ema_decay.is_some() && c1.code_dim == Some(4));
    let bytes = std::fs::read(fixture("v2_tiny_stage1.bpk")).unwrap();
    // The file holds the flat names (burnpack's header lists them as UTF-8).
    let has = |name: &str| bytes.windows(name.len()).any(|w| w == name.as_bytes());
    assert!(has("quantizers.top.ema_count") && has("quantizers.bottom.proj_in.weight"));
    assert!(!has("projection"));
    let mut s1 = c1.init(&device);
    vqvae2::loader::load_model_bytes(&mut s1, bytes).expect("flat quantizer parts load");
    let out = s1.forward(&batch(&device));
    assert_stage1(out, &expected);
    // The remapping is what loads the projection (a fresh model draws other weights).
    let fresh = c1.init(&device);
    let proj = |m: &vqvae2::Stage1| {
        let p = m.quantizers.bottom.projection.as_ref().unwrap();
        host(p.to_code.weight.val())
    };
    assert_ne!(proj(&s1), proj(&fresh));
}
