//! The lip-vertex term (`losses::lip_loss`, `Stage1Config::w_lip`, stage 2's `weights.lip`):
//! its value against a direct host computation, its place in the total, its metric saved with
//! the weights, and the refusals when the metric is missing.

mod common;

use burn::tensor::{Device, Tensor, TensorData};
use common::{host, seeded, stage1_batch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vqvae2::losses::{LossWeights, lip_loss};
use vqvae2::train::{self, RunDir, RunOptions, Stage1Data, TrainConfig};
use vqvae2::{Batch, Stage1Config, Stage2Config};

const F: usize = 103;

/// A positive semi-definite `(103, 103)` metric `A Aᵀ / 103` from a seed.
fn metric(seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a: Vec<f64> = (0..F * F).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut m = vec![0.0f32; F * F];
    for i in 0..F {
        for j in 0..F {
            let dot: f64 = (0..F).map(|k| a[i * F + k] * a[j * F + k]).sum();
            m[i * F + j] = (dot / F as f64) as f32;
        }
    }
    m
}

/// `Σ dᵀ M d / count` over the valid frames, in f64 on the host.
fn quadratic_mean(m: &[f32], pred: &[f32], target: &[f32], valid: &[bool]) -> f64 {
    let mut sum = 0.0f64;
    let mut count = 0usize;
    for (f, &v) in valid.iter().enumerate() {
        if !v {
            continue;
        }
        let d: Vec<f64> = (0..F)
            .map(|k| (pred[f * F + k] - target[f * F + k]) as f64)
            .collect();
        for i in 0..F {
            for j in 0..F {
                sum += d[i] * m[i * F + j] as f64 * d[j];
            }
        }
        count += 1;
    }
    sum / count as f64
}

fn t3(v: Vec<f32>, shape: [usize; 3], device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

#[test]
fn lip_loss_is_the_mean_quadratic_form_over_valid_frames() {
    let device = Device::flex();
    let (b, t) = (2, 5);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect() };
    let (pred, target) = (draw(b * t * F), draw(b * t * F));
    // Lengths 5 and 3: the last two frames of item 1 are padding.
    let valid: Vec<bool> = (0..b * t).map(|i| i < t || i % t < 3).collect();
    let mask: Vec<f32> = valid.iter().map(|&v| f32::from(u8::from(v))).collect();
    let m = metric(2);
    let got = lip_loss(
        Tensor::from_data(TensorData::new(m.clone(), [F, F]), &device),
        t3(pred.clone(), [b, t, F], &device),
        t3(target.clone(), [b, t, F], &device),
        &t3(mask, [b, t, 1], &device),
    );
    let got = host(got)[0] as f64;
    let want = quadratic_mean(&m, &pred, &target, &valid);
    assert!(want > 0.1, "a non-trivial case ({want})");
    assert!((got - want).abs() < 1e-5 * want, "{got} against {want}");
}

#[test]
fn the_lip_term_enters_the_total_with_its_weight_and_is_saved_with_the_weights() {
    let _g = seeded();
    let device = Device::flex();
    let c = Stage1Config {
        w_lip: 0.5,
        ..Stage1Config::tiny()
    };
    let m = metric(3);
    let mut model = c.init(&device);
    model.set_lip_metric(&m);
    let t = 24;
    let face: Vec<f32> = (0..t * F)
        .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 0.2)
        .collect();
    let batch = stage1_batch(&c, face.clone(), 1, t, vec![t], &device);
    let out = model.forward(&batch);
    let l = &out.loss;
    let lip = host(l.lip.clone().expect("a lip term"))[0] as f64;
    let v = |x: &Tensor<1>| host(x.clone())[0] as f64;
    let rest = c.w_top * v(&l.top)
        + c.w_bottom * v(&l.bottom)
        + c.w_exp * v(&l.expression)
        + c.w_jaw * v(&l.jaw);
    let total = v(&l.total);
    assert!(
        ((total - rest) - 0.5 * lip).abs() < 1e-5 * total,
        "{total} − {rest} ≠ 0.5 · {lip}"
    );
    // The term is the quadratic form of the reconstruction's error, every frame valid.
    let want = quadratic_mean(&m, &host(out.recon.clone()), &face, &vec![true; t]);
    assert!((lip - want).abs() < 1e-4 * want, "{lip} against {want}");
    // The metric travels with the weights and is not trained (no gradient reaches it).
    let bytes = train::model_bytes(&model).unwrap();
    let mut other = c.init(&device);
    train::load_model_bytes(&mut other, bytes).unwrap();
    let saved = host(other.lip.as_ref().unwrap().metric.val());
    assert_eq!(saved, m);
    // Without the weight there is no metric and no term.
    let plain = Stage1Config::tiny().init(&device);
    assert!(plain.lip.is_none());
    assert!(plain.forward(&batch).loss.lip.is_none());
}

/// Two constant clips; the metric the data supplies, if any.
struct Data {
    c: Stage1Config,
    metric: Option<Vec<f32>>,
}

impl Stage1Data for Data {
    fn train_len(&self) -> usize {
        2
    }
    fn train_batch(&self, items: &[usize], _rng: &mut ChaCha8Rng, device: &Device) -> Batch {
        let n = items.len();
        stage1_batch(&self.c, vec![0.1; n * 16 * F], n, 16, vec![16; n], device)
    }
    fn val_batches(&self, device: &Device) -> Vec<Batch> {
        vec![self.train_batch(&[0], &mut ChaCha8Rng::seed_from_u64(0), device)]
    }
    fn lip_metric(&self) -> Option<Vec<f32>> {
        self.metric.clone()
    }
}

#[test]
fn training_with_the_lip_term_needs_the_data_s_metric() {
    let _g = seeded();
    let c = Stage1Config {
        w_lip: 0.01,
        ..Stage1Config::tiny()
    };
    let tc = TrainConfig {
        epochs: 1,
        batch_size: 2,
        ..TrainConfig::default()
    };
    let quiet = RunOptions::quiet();
    let dir = tempfile::tempdir().unwrap();
    let fit = |metric: Option<Vec<f32>>, name: &str| {
        let data = Data {
            c: c.clone(),
            metric,
        };
        let run = RunDir::new(dir.path().join(name));
        train::train_stage1(&run, &c, &tc, &data, &Device::flex(), &quiet)
    };
    let e = fit(None, "none").unwrap_err().to_string();
    assert!(e.contains("lip-vertex metric"), "{e}");
    let e = fit(Some(vec![0.0; 10]), "short").unwrap_err().to_string();
    assert!(e.contains("10 values"), "{e}");
    fit(Some(metric(4)), "good").expect("trains with a metric");
}

#[test]
fn stage2_lip_weight_needs_a_stage1_with_the_metric() {
    let s2 = Stage2Config {
        weights: LossWeights {
            lip: 0.01,
            ..Stage2Config::default().weights
        },
        ..Stage2Config::preset(vqvae2::Preset::Tiny)
    };
    let plain = Stage1Config::tiny();
    let e = s2.validate(&plain).unwrap_err();
    assert_eq!(e, vqvae2::ConfigError::LipWithoutMetric(0.01));
    assert!(e.to_string().contains("w_lip"), "{e}");
    let with = Stage1Config {
        w_lip: 0.01,
        ..plain
    };
    s2.validate(&with).unwrap();
    // `quick` trains stage 1 with it (stage 2 without).
    assert!(Stage1Config::quick().w_lip > 0.0);
    assert_eq!(Stage2Config::preset(vqvae2::Preset::Quick).weights.lip, 0.0);
    Stage2Config::preset(vqvae2::Preset::Quick)
        .validate(&Stage1Config::quick())
        .unwrap();
}

#[test]
fn loss_weights_written_before_the_lip_term_read_it_as_zero() {
    let named: LossWeights =
        serde_json::from_str(r#"{"top": 1, "bottom": 2, "expression": 3, "jaw": 4}"#).unwrap();
    let positional: LossWeights = serde_json::from_str("[1, 2, 3, 4]").unwrap();
    assert_eq!(named, positional);
    assert_eq!(named.lip, 0.0);
    let with: LossWeights =
        serde_json::from_str(r#"{"top": 1, "bottom": 2, "expression": 3, "jaw": 4, "lip": 0.5}"#)
            .unwrap();
    assert_eq!(with.lip, 0.5);
    let back: LossWeights = serde_json::from_str(&serde_json::to_string(&with).unwrap()).unwrap();
    assert_eq!(back, with);
}
