//! Stage 1 end to end on the tiny config: shapes, masking, gradients, variants, checkpoints
//! and exact resume.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use vqvae2::stage1::Batch;
use vqvae2::train::{self, LrSchedule, RunDir, RunOptions, Stage1Data, TrainConfig};
use vqvae2::{Stage1Config, Variant};

mod common;
use common::{host, seeded, stage1_batch};

/// Smooth deterministic face-like sequences.
fn face(b: usize, t: usize, seed: f32) -> Vec<f32> {
    let mut v = vec![0.0f32; b * t * 103];
    for i in 0..b {
        for f in 0..t {
            for c in 0..103 {
                let x = f as f32 / 10.0 + c as f32 * 0.37 + i as f32 * 1.3 + seed;
                v[(i * t + f) * 103 + c] = 0.5 * x.sin() + 0.2 * (2.3 * x).cos();
            }
        }
    }
    v
}

fn batch(c: &Stage1Config, b: usize, t: usize, lengths: Vec<usize>, device: &Device) -> Batch {
    stage1_batch(c, face(b, t, 0.0), b, t, lengths, device)
}

#[test]
fn shapes_for_any_length_and_every_variant() {
    let _rng = seeded();
    let device = Device::flex();
    for variant in Variant::ALL {
        let c = Stage1Config::tiny().with_variant(variant);
        let m = c.init(&device);
        for t in [32, 37, 5] {
            let out = m.forward(&batch(
                &c,
                2,
                t,
                vec![t, t.saturating_sub(3).max(1)],
                &device,
            ));
            assert_eq!(out.recon.dims(), [2, t, 103], "{variant:?} T={t}");
            let tp = t.div_ceil(16) * 16;
            assert_eq!(out.z_bottom.dims(), [2, tp / 8, 16]);
            assert_eq!(
                out.z_top.as_ref().map(|z| z.dims()),
                variant.uses_top().then_some([2, tp / 16, 16])
            );
            assert!(host(out.loss.total)[0].is_finite());
        }
    }
}

/// Decoding the forward pass's own arg-min codes gives its reconstruction; other codes give
/// another face (what `eval --codes` ablates a level with).
#[test]
fn decoding_the_argmin_codes_is_the_reconstruction() {
    let _rng = seeded();
    let device = Device::flex();
    for variant in [Variant::Full, Variant::NoQtop] {
        let c = Stage1Config::tiny().with_variant(variant);
        let m = c.init(&device);
        let b = batch(&c, 2, 37, vec![37, 30], &device);
        let out = m.forward(&b);
        let again = m.decode_codes(&b, out.top_codes.clone(), out.bottom_codes.clone());
        let (want, got) = (host(out.recon), host(again));
        let diff = want
            .iter()
            .zip(&got)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff <= 1e-5, "{variant:?}: {diff}");
        let zeros = out.bottom_codes.clone().zeros_like();
        let other = host(m.decode_codes(&b, out.top_codes.clone(), zeros));
        let moved = want
            .iter()
            .zip(&other)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(
            moved > 1e-3,
            "{variant:?}: one code everywhere changed nothing"
        );
    }
}

#[test]
fn valid_frames_do_not_depend_on_padding() {
    let _rng = seeded();
    let device = Device::flex();
    let c = Stage1Config::tiny();
    let m = c.init(&device);
    // Item 0 has 21 valid frames of 40; its padding holds zeros in one batch, noise in the other.
    let mut b1 = batch(&c, 2, 40, vec![21, 40], &device);
    let mut f2 = host(b1.face.clone());
    for f in 21..40 {
        for k in 0..103 {
            f2[f * 103 + k] = ((f * 31 + k * 17) % 13) as f32 - 6.0;
        }
    }
    let mut f1 = host(b1.face.clone());
    for x in &mut f1[21 * 103..40 * 103] {
        *x = 0.0;
    }
    b1.face = Tensor::from_data(TensorData::new(f1, [2, 40, 103]), &device);
    let mut b2 = b1.clone();
    b2.face = Tensor::from_data(TensorData::new(f2, [2, 40, 103]), &device);
    let (o1, o2) = (m.forward(&b1), m.forward(&b2));
    let (r1, r2) = (host(o1.recon), host(o2.recon));
    let worst = (0..21 * 103)
        .map(|i| (r1[i] - r2[i]).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 1e-5,
        "valid frames moved by {worst} when only padding changed"
    );
    assert_eq!(
        host(o1.loss.total),
        host(o2.loss.total),
        "the loss ignores padding"
    );
    // And an unpadded clip of 32 frames equals the same clip padded to 48 beside a longer one.
    let alone = m.forward(&batch(&c, 1, 32, vec![32], &device));
    let mut two = batch(&c, 2, 48, vec![32, 48], &device);
    let mut f = host(two.face.clone());
    f[..32 * 103].copy_from_slice(&face(1, 32, 0.0));
    two.face = Tensor::from_data(TensorData::new(f, [2, 48, 103]), &device);
    let ra = host(alone.recon);
    let rb = host(m.forward(&two).recon);
    let worst = (0..32 * 103)
        .map(|i| (ra[i] - rb[i]).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "padded and unpadded runs differ by {worst}");
}

#[test]
fn straight_through_gradients_reach_the_encoder_and_not_the_codebook() {
    let _rng = seeded();
    let device = Device::flex().autodiff();
    let c = Stage1Config::tiny();
    let m = c.init(&device);
    let out = m.forward(&batch(&c, 2, 32, vec![32, 30], &device));
    // Reconstruction terms only: the codebook gets nothing, the encoder gets gradients
    // through the straight-through estimator.
    let grads = (out.loss.expression.clone() + out.loss.jaw.clone()).backward();
    let enc = m.encoder.down[0]
        .conv
        .weight
        .grad(&grads)
        .expect("encoder gradient");
    assert!(host(enc.abs().sum())[0] > 0.0);
    let cb = m.quantizers.bottom.codebook.grad(&grads);
    assert!(
        cb.is_none_or(|g| host(g.abs().sum())[0] == 0.0),
        "codebook moved by the reconstruction loss"
    );
    // The quantizer loss moves the codebook.
    let out = m.forward(&batch(&c, 2, 32, vec![32, 30], &device));
    let grads = out.loss.bottom.backward();
    let cb = m
        .quantizers
        .bottom
        .codebook
        .grad(&grads)
        .expect("codebook gradient");
    assert!(host(cb.abs().sum())[0] > 0.0);
}

#[test]
fn save_load_gives_identical_outputs() {
    let _rng = seeded();
    let device = Device::flex();
    let c = Stage1Config::tiny();
    let m = c.init(&device);
    let bytes = train::model_bytes(&m).unwrap();
    let mut other = c.init(&device);
    let b = batch(&c, 1, 20, vec![20], &device);
    assert_ne!(host(other.forward(&b).recon), host(m.forward(&b).recon));
    train::load_model_bytes(&mut other, bytes).unwrap();
    assert_eq!(host(other.forward(&b).recon), host(m.forward(&b).recon));
}

/// A few fixed clips of varying length, randomly cropped to 32 frames.
struct Toy {
    c: Stage1Config,
    clips: Vec<Vec<f32>>,
}

impl Toy {
    fn new(c: &Stage1Config, n: usize) -> Self {
        Self {
            c: c.clone(),
            clips: (0..n).map(|i| face(1, 40 + 3 * i, i as f32)).collect(),
        }
    }
}

impl Stage1Data for Toy {
    fn train_len(&self) -> usize {
        self.clips.len()
    }
    fn train_batch(&self, items: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Batch {
        let t = 32;
        let mut faces = Vec::new();
        for &i in items {
            let clip = &self.clips[i];
            let frames = clip.len() / 103;
            let start = rng.gen_range(0..=frames - t);
            faces.extend_from_slice(&clip[start * 103..(start + t) * 103]);
        }
        let mut b = batch(&self.c, items.len(), t, vec![t; items.len()], device);
        b.face = Tensor::from_data(TensorData::new(faces, [items.len(), t, 103]), device);
        b
    }
    fn val_batches(&self, device: &Device) -> Vec<Batch> {
        vec![batch(&self.c, 1, 30, vec![30], device)]
    }
    fn face_stats(&self) -> Option<(Vec<f32>, Vec<f32>)> {
        let rows: Vec<&[f32]> = self.clips.iter().flat_map(|c| c.chunks(103)).collect();
        let n = rows.len() as f32;
        let mean: Vec<f32> = (0..103)
            .map(|k| rows.iter().map(|r| r[k]).sum::<f32>() / n)
            .collect();
        let std = (0..103)
            .map(|k| (rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f32>() / n).sqrt())
            .collect();
        Some((mean, std))
    }
}

/// The tiny model with the `quick` preset's codebook learning.
fn tiny_codebook_learning() -> Stage1Config {
    Stage1Config {
        beta: 0.02,
        ema_decay: Some(0.9),
        restart_share: 0.1,
        normalize: true,
        fusion_unit_init: true,
        code_dim: Some(4),
        ..Stage1Config::tiny()
    }
}

#[test]
fn codebook_learning_resumes_exactly_and_keeps_the_codebook_off_the_gradient() {
    let _rng = seeded();
    let device = Device::flex();
    let c = tiny_codebook_learning();
    let data = Toy::new(&c, 5);
    let tc = TrainConfig {
        kmeans_init: true,
        ..quick_train()
    };
    let r = Resumed::train(&c, &tc, &data, |_, _| ());
    assert_eq!(r.resumed, r.whole, "same final state");
    // EMA statistics and face statistics travel in the checkpoint: identical outputs.
    let run = RunDir::new(r.stopped_dir.path());
    assert_eq!(
        params(&run.last_model(), &c),
        params(&RunDir::new(r.whole_dir.path()).last_model(), &c)
    );
    let m = train::load_stage1(&run.last_model(), &c, &device).unwrap();
    let norm = m.norm.as_ref().expect("face statistics");
    let (mean, std) = data.face_stats().unwrap();
    let got_mean = host(norm.mean.val());
    let got_scale = host(norm.scale.val());
    for k in 0..103 {
        assert!((got_mean[k] - mean[k]).abs() < 1e-6);
        assert!((got_scale[k] - std[k].max(vqvae2::config::SCALE_FLOOR)).abs() < 1e-6);
    }
    // The EMA codebook takes no gradient from any loss term.
    let ad = Device::flex().autodiff();
    let m = c.init(&ad);
    let out = m.forward(&batch(&c, 2, 32, vec![32, 30], &ad));
    let grads = out.loss.total.backward();
    let cb = m.quantizers.bottom.codebook.grad(&grads);
    assert!(
        cb.is_none_or(|g| host(g.abs().sum())[0] == 0.0),
        "EMA codebook moved by a gradient"
    );
    assert!(
        m.quantizers
            .bottom
            .projection
            .as_ref()
            .unwrap()
            .to_code
            .weight
            .grad(&grads)
            .is_some()
    );
}

/// One uninterrupted training (in `whole_dir`) and one stopped after 5 steps, looked at by
/// `between`, then resumed (in `stopped_dir`).
struct Resumed {
    whole_dir: tempfile::TempDir,
    stopped_dir: tempfile::TempDir,
    whole: train::RunState,
    resumed: train::RunState,
}

impl Resumed {
    fn train(
        c: &Stage1Config,
        tc: &TrainConfig,
        data: &Toy,
        between: impl FnOnce(&RunDir, &train::RunState),
    ) -> Self {
        let device = Device::flex();
        let quiet = RunOptions::quiet();
        let stop = RunOptions {
            stop_after_steps: Some(5),
            ..RunOptions::quiet()
        };
        let whole_dir = tempfile::tempdir().unwrap();
        let whole = train_quietly(whole_dir.path(), c, tc, data);
        let stopped_dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(stopped_dir.path());
        let stopped = train::train_stage1(&run, c, tc, data, &device, &stop).unwrap();
        between(&run, &stopped);
        let resumed =
            train::train_stage1(&run, c, tc, data, &device, &quiet.resuming(true)).unwrap();
        Self {
            whole_dir,
            stopped_dir,
            whole,
            resumed,
        }
    }
}

/// A fresh stage-1 training in `dir`, without progress output.
fn train_quietly(
    dir: &std::path::Path,
    c: &Stage1Config,
    tc: &TrainConfig,
    data: &Toy,
) -> train::RunState {
    let quiet = RunOptions::quiet();
    let run = RunDir::new(dir);
    train::train_stage1(&run, c, tc, data, &Device::flex(), &quiet).unwrap()
}

/// The error of a quiet stage-1 training that must fail.
fn train_error(
    run: &RunDir,
    c: &Stage1Config,
    tc: &TrainConfig,
    data: &Toy,
    resume: bool,
) -> String {
    let quiet = RunOptions::quiet();
    train::train_stage1(run, c, tc, data, &Device::flex(), &quiet.resuming(resume))
        .unwrap_err()
        .to_string()
}

/// Column `col` of the step rows of a run's log.csv (3: learning rate, 4: total loss).
fn step_column(run: &std::path::Path, col: usize) -> Vec<f64> {
    std::fs::read_to_string(run.join("log.csv"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("step,"))
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect()
}

fn quick_train() -> TrainConfig {
    TrainConfig {
        epochs: 3,
        batch_size: 2,
        lr_init: 2.0,
        warmup: 20,
        log_every: 1,
        ..TrainConfig::default()
    }
}

#[test]
fn tiny_model_overfits_one_batch() {
    let _rng = seeded();
    let c = Stage1Config {
        dropout: 0.0,
        ..Stage1Config::tiny()
    };
    let data = Toy::new(&c, 1);
    let dir = tempfile::tempdir().unwrap();
    let tc = TrainConfig {
        epochs: 150,
        batch_size: 1,
        lr_init: 3.0,
        warmup: 30,
        log_every: 1,
        ..TrainConfig::default()
    };
    train_quietly(dir.path(), &c, &tc, &data);
    let losses = step_column(dir.path(), 4);
    let first = losses[0];
    let last = losses[losses.len() - 5..].iter().sum::<f64>() / 5.0;
    assert!(last < first / 10.0, "loss fell from {first} only to {last}");
}

#[test]
fn every_variant_trains_a_step_and_decodes() {
    let _rng = seeded();
    let device = Device::flex();
    for v in Variant::ALL {
        let c = Stage1Config::tiny().with_variant(v);
        let data = Toy::new(&c, 2);
        let dir = tempfile::tempdir().unwrap();
        let tc = TrainConfig {
            epochs: 1,
            ..quick_train()
        };
        let s = train_quietly(dir.path(), &c, &tc, &data);
        assert_eq!((s.epoch, s.step), (1, 1));
        let m = train::load_stage1(&dir.path().join("last.bpk"), &c, &device).unwrap();
        let out = m.forward(&data.val_batches(&device)[0]);
        assert_eq!(out.recon.dims(), [1, 30, 103]);
    }
}

fn params(path: &std::path::Path, c: &Stage1Config) -> Vec<f32> {
    let m = train::load_stage1(path, c, &Device::flex()).unwrap();
    let b = batch(c, 1, 24, vec![24], &Device::flex());
    let mut v = host(m.forward(&b).recon);
    v.extend(host(m.quantizers.bottom.codebook.val()));
    v.push(m.num_params() as f32);
    v
}

#[test]
fn resume_after_interruption_matches_an_uninterrupted_run() {
    let _rng = seeded();
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 5); // 3 steps per epoch
    let tc = quick_train();
    let r = Resumed::train(&c, &tc, &data, |run, s| {
        assert_eq!(s.step, 5);
        let saved: train::RunState =
            serde_json::from_slice(&std::fs::read(run.state()).unwrap()).unwrap();
        assert_eq!(
            (saved.epoch, saved.step),
            (1, 3),
            "only completed epochs are checkpointed"
        );
    });
    assert_eq!((r.whole.epoch, r.whole.step), (3, 9));
    assert_eq!(r.resumed, r.whole, "same final state");
    let run = RunDir::new(r.stopped_dir.path());
    assert_eq!(
        params(&run.last_model(), &c),
        params(&RunDir::new(r.whole_dir.path()).last_model(), &c)
    );
    // The log has no rows from the lost part of the epoch twice.
    let log = std::fs::read_to_string(run.log()).unwrap();
    let steps: Vec<u64> = log
        .lines()
        .filter(|l| l.starts_with("step,"))
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(steps, (1..=9).collect::<Vec<_>>());
    // A different model config refuses to resume.
    let other = Stage1Config {
        d_ff: 64,
        ..c.clone()
    };
    let e = train_error(&run, &other, &tc, &data, true);
    assert!(e.contains("configuration differs"), "{e}");
    assert!(e.contains("another Stage1Config"), "{e}");
    // A config.json written before a field existed (here `w_lip`, default 0) still
    // describes the same model: the entries are compared as configurations, not as JSON.
    let mut saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.config()).unwrap()).unwrap();
    saved["model"]
        .as_object_mut()
        .unwrap()
        .remove("w_lip")
        .unwrap();
    std::fs::write(run.config(), saved.to_string()).unwrap();
    let quiet = RunOptions::quiet();
    let again = train::train_stage1(&run, &c, &tc, &data, &Device::flex(), &quiet.resuming(true));
    assert_eq!(
        again.unwrap(),
        r.whole,
        "the finished run resumes as it was"
    );
}

#[test]
fn noam_schedule_values() {
    let _rng = seeded();
    // Peak at the warmup step: init · d^-0.5 · warmup^-0.5.
    let peak = train::noam(5000, 256, 1.0, 5000);
    assert!((peak - 1.0 / 16.0 / 5000f64.sqrt()).abs() < 1e-12);
    assert!(train::noam(100, 256, 1.0, 5000) < peak && train::noam(20000, 256, 1.0, 5000) < peak);
    assert!((train::noam(1, 256, 1.0, 5000) - 1.0 / 16.0 * 5000f64.powf(-1.5)).abs() < 1e-15);
}

#[test]
fn cooldown_takes_the_rate_linearly_towards_zero_over_the_last_steps() {
    let _rng = seeded();
    // 10 steps, the last 4 cool down: factors 1 (×6), then 4/5, 3/5, 2/5, 1/5.
    let expect = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.8, 0.6, 0.4, 0.2];
    for (i, e) in expect.iter().enumerate() {
        let f = train::cooldown_factor(i as u64 + 1, 10, 0.4);
        assert!((f - e).abs() < 1e-12, "step {}: {f} vs {e}", i + 1);
    }
    assert_eq!(train::cooldown_factor(3, 10, 0.0), 1.0);

    // Through the trainer: the logged rates are Noam's times those factors.
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 4); // 2 steps per epoch
    let dir = tempfile::tempdir().unwrap();
    let tc = TrainConfig {
        epochs: 5,
        cooldown: 0.4,
        ..quick_train()
    };
    train_quietly(dir.path(), &c, &tc, &data);
    let lrs = step_column(dir.path(), 3);
    assert_eq!(lrs.len(), 10);
    for (i, (lr, e)) in lrs.iter().zip(expect).enumerate() {
        let want = train::noam(i as u64 + 1, c.d_model, tc.lr_init, tc.warmup) * e;
        assert!(
            (lr - want).abs() <= 1e-6 * want,
            "step {}: {lr} vs {want}",
            i + 1
        );
    }

    // Out of range is refused before any step.
    for bad in [1.0, -0.1, f64::NAN] {
        let tc = TrainConfig {
            cooldown: bad,
            ..quick_train()
        };
        let run = RunDir::new(dir.path().join(format!("bad{bad}")));
        let e = train_error(&run, &c, &tc, &data, false);
        assert!(e.contains("cooldown"), "{e}");
    }
}

#[test]
fn the_step_schedule_halves_the_rate_every_few_epochs() {
    let _rng = seeded();
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 4); // 2 steps per epoch
    let dir = tempfile::tempdir().unwrap();
    let tc = TrainConfig {
        epochs: 5,
        lr_init: 1e-3,
        lr_schedule: LrSchedule::Step {
            every: 2,
            gamma: 0.5,
        },
        ..quick_train()
    };
    train_quietly(dir.path(), &c, &tc, &data);
    // Epochs 0–1 at 1e-3, 2–3 at 5e-4, 4 at 2.5e-4, two steps each (PyTorch's StepLR
    // stepped once an epoch).
    let want = [
        1e-3, 1e-3, 1e-3, 1e-3, 5e-4, 5e-4, 5e-4, 5e-4, 2.5e-4, 2.5e-4,
    ];
    let lrs = step_column(dir.path(), 3);
    assert_eq!(lrs.len(), want.len());
    for (i, (lr, w)) in lrs.iter().zip(want).enumerate() {
        assert!((lr - w).abs() <= 1e-9, "step {}: {lr} vs {w}", i + 1);
    }
    for bad in [
        LrSchedule::Step {
            every: 0,
            gamma: 0.5,
        },
        LrSchedule::Step {
            every: 2,
            gamma: 1.5,
        },
    ] {
        let tc = TrainConfig {
            lr_schedule: bad,
            ..quick_train()
        };
        let run = RunDir::new(dir.path().join("bad"));
        let e = train_error(&run, &c, &tc, &data, false);
        assert!(e.contains("step schedule"), "{e}");
    }
}

#[test]
fn early_stopping_ends_a_run_patience_epochs_after_its_best() {
    let _rng = seeded();
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 2);
    // A zero learning rate: the weights do not move, so validation soon stops improving;
    // with patience 2 the run ends two epochs after its best, not at its cap of 10.
    let tc = TrainConfig {
        epochs: 10,
        lr_init: 0.0,
        lr_schedule: LrSchedule::Constant,
        patience: Some(2),
        ..quick_train()
    };
    let dir = tempfile::tempdir().unwrap();
    let s = train_quietly(dir.path(), &c, &tc, &data);
    let best = s.best_epoch.expect("a best epoch");
    assert!(s.stopped_early && best <= 2, "{s:?}");
    assert_eq!(s.epoch, best + 3, "{s:?}");
    // Resumed, it stays stopped: no epoch is added.
    let run = RunDir::new(dir.path());
    let quiet = RunOptions::quiet().resuming(true);
    let again = train::train_stage1(&run, &c, &tc, &data, &Device::flex(), &quiet).unwrap();
    assert_eq!(again, s);
    // Without patience every epoch is trained.
    assert!(!train::stops_early(None, 9, Some(0)));
    assert!(train::stops_early(Some(5), 5, Some(0)) && !train::stops_early(Some(5), 4, Some(0)));
}

#[test]
fn a_time_budget_ends_a_run_before_it_would_overrun() {
    let _rng = seeded();
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 2);
    // A budget of a few epochs' time under a cap the run cannot reach in it.
    let probe = TrainConfig {
        epochs: 2,
        ..quick_train()
    };
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    train_quietly(dir.path(), &c, &probe, &data);
    let per_epoch = t0.elapsed().as_secs_f64() / 2.0;
    let tc = TrainConfig {
        epochs: 10_000,
        time_budget_s: Some(6.0 * per_epoch),
        ..quick_train()
    };
    let dir = tempfile::tempdir().unwrap();
    let t0 = std::time::Instant::now();
    let s = train_quietly(dir.path(), &c, &tc, &data);
    let took = t0.elapsed().as_secs_f64();
    assert!(s.out_of_time && !s.stopped_early, "{s:?}");
    assert!((1..10_000).contains(&s.epoch), "{s:?}");
    // It stops before its mean epoch would pass the budget, so within it (plus loading).
    assert!(
        took < 6.0 * per_epoch + 2.0 * per_epoch + 1.0,
        "{took} s for {s:?}"
    );
    // Resumed, it stays stopped: no epoch is added.
    let run = RunDir::new(dir.path());
    let quiet = RunOptions::quiet().resuming(true);
    let again = train::train_stage1(&run, &c, &tc, &data, &Device::flex(), &quiet).unwrap();
    assert_eq!(again, s);
    // The rule: one more mean epoch must fit.
    assert!(train::out_of_time(Some(10.0), 8.5, 4) && !train::out_of_time(Some(10.0), 8.0, 8));
    assert!(!train::out_of_time(None, 1e9, 1));
    let bad = TrainConfig {
        time_budget_s: Some(0.0),
        ..quick_train()
    };
    let e = train_error(&RunDir::new(dir.path().join("bad")), &c, &bad, &data, false);
    assert!(e.contains("time_budget_s 0"), "{e}");
}

/// Σ w² over every float parameter of a module.
struct SquaredNorm(f64);

impl burn::module::ModuleVisitor for SquaredNorm {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        self.0 += host(param.val())
            .iter()
            .map(|x| (*x as f64).powi(2))
            .sum::<f64>();
    }
}

#[test]
fn adamw_decays_the_weights_adam_does_not() {
    let _rng = seeded();
    let c = Stage1Config::tiny();
    let data = Toy::new(&c, 2);
    // A learning rate far too small to move the weights by their gradients in 3 steps: what
    // changes them is AdamW's decoupled decay, −lr·λ·w per step.
    let base = TrainConfig {
        epochs: 3,
        batch_size: 2,
        lr_init: 1e-2,
        lr_schedule: LrSchedule::Constant,
        betas: [0.9, 0.98],
        eps: 1e-9,
        ..quick_train()
    };
    let norm = |tc: &TrainConfig| {
        let dir = tempfile::tempdir().unwrap();
        train_quietly(dir.path(), &c, tc, &data);
        let m = train::load_stage1(&dir.path().join("last.bpk"), &c, &Device::flex()).unwrap();
        let mut sq = SquaredNorm(0.0);
        m.visit(&mut sq);
        sq.0
    };
    let adam = norm(&base);
    let adamw = norm(&TrainConfig {
        weight_decay: Some(10.0),
        ..base.clone()
    });
    assert!(adamw < 0.9 * adam, "AdamW ‖w‖² {adamw} vs Adam {adam}");
}
