//! FaceFormer: BASELINES.md §0.6's shape walk-through, the KV cache against the reference's
//! autoregressive loop, its zero-initialised output, where the gradient goes, and training
//! through the shared trainer with exact resume.

use baselines::train::{Clips, load_faceformer, train_faceformer, validate_faceformer};
use baselines::{FaceFormer, FaceFormerConfig};
use burn::module::Module;
use burn::nn::LinearConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, TrainConfig};

mod common;
use common::{max_abs_diff, seeded};

fn tiny(speech_dim: usize, ratio: usize, motion: usize) -> FaceFormerConfig {
    FaceFormerConfig {
        feature_dim: 16,
        ..FaceFormerConfig::new(speech_dim, ratio, 3, motion)
    }
}

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| r.gen_range(-1.0..1.0)).collect()
}

fn t3(v: Vec<f32>, s: [usize; 3], d: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, s), d)
}

fn one_hot(i: usize, n: usize, d: &Device) -> Tensor<2> {
    let mut v = vec![0.0; n];
    v[i] = 1.0;
    Tensor::from_data(TensorData::new(v, [1, n]), d)
}

/// A model whose output map is random (the zero initialisation would make every comparison
/// trivially equal).
fn with_random_output(c: &FaceFormerConfig, device: &Device) -> FaceFormer {
    device.seed(7);
    let mut m = c.init(device);
    m.vertice_map_r = LinearConfig::new(c.feature_dim, c.motion_dim).init(device);
    m
}

#[test]
fn a_3_s_clip_walks_through_the_shapes_of_the_spec() {
    let _guard = seeded();
    // BASELINES §0.6: 48,000 samples → 149 features at 50 Hz → 148 (even) → 74 frames.
    let device = Device::flex();
    let c = tiny(12, 2, 103);
    let m = with_random_output(&c, &device).valid();
    let speech = t3(random(148 * 12, 1), [1, 148, 12], &device);
    let out = m.generate(speech.clone(), one_hot(1, 3, &device), 74);
    assert_eq!(out.len(), 74 * 103);
    let ar = m.forward_autoregressive(speech, one_hot(1, 3, &device), 74);
    assert_eq!(ar.dims(), [1, 74, 103]);
}

#[test]
fn the_kv_cache_gives_the_autoregressive_loop_and_any_length_works() {
    let _guard = seeded();
    let device = Device::flex();
    for (ratio, frames) in [(1, 40), (2, 31)] {
        let c = tiny(8, ratio, 10);
        let m = with_random_output(&c, &device).valid();
        let speech = t3(
            random(frames * ratio * 8, 2),
            [1, frames * ratio, 8],
            &device,
        );
        let cached = m.generate(speech.clone(), one_hot(2, 3, &device), frames);
        let full = vqvae2::host(m.forward_autoregressive(speech, one_hot(2, 3, &device), frames));
        let worst = max_abs_diff(&cached, &full);
        let scale = full.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        assert!(scale > 0.1, "outputs are not trivial ({scale})");
        assert!(
            worst < 1e-5 * scale.max(1.0),
            "ratio {ratio}: cache differs by {worst}"
        );
    }
    // Past the reference's 600-frame cap (its precomputed bias and PPE end there).
    let c = tiny(4, 1, 6);
    let m = with_random_output(&c, &device).valid();
    let out = m.generate(
        t3(random(650 * 4, 3), [1, 650, 4], &device),
        one_hot(0, 3, &device),
        650,
    );
    assert_eq!(out.len(), 650 * 6);
    assert!(out.iter().all(|x| x.is_finite()));
}

#[test]
fn the_untrained_model_predicts_the_template_and_speech_and_identity_matter_once_trained() {
    let _guard = seeded();
    let device = Device::flex();
    let c = tiny(8, 1, 10);
    let fresh = c.init(&device).valid();
    let speech = t3(random(20 * 8, 4), [1, 20, 8], &device);
    let out = fresh.generate(speech.clone(), one_hot(0, 3, &device), 20);
    assert!(
        out.iter().all(|&x| x == 0.0),
        "zero-initialised vertice_map_r"
    );
    let m = with_random_output(&c, &device).valid();
    let a = m.generate(speech.clone(), one_hot(0, 3, &device), 20);
    let b = m.generate(speech, one_hot(1, 3, &device), 20);
    let other = m.generate(
        t3(random(20 * 8, 5), [1, 20, 8], &device),
        one_hot(0, 3, &device),
        20,
    );
    let diff = |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f32>();
    assert!(
        diff(&a, &b) > 1e-3,
        "the style embedding changes the output"
    );
    assert!(diff(&a, &other) > 1e-3, "the speech changes the output");
}

#[test]
fn end_padding_leaves_the_valid_frames_unchanged_in_a_batch() {
    let _guard = seeded();
    // Causal self-attention and one audio key per frame: a short clip padded to a longer
    // one's length gives the same valid frames as alone, in both loops.
    let device = Device::flex();
    let c = tiny(8, 1, 10);
    let m = with_random_output(&c, &device).valid();
    let (ta, tb) = (9, 15);
    let (sa, sb) = (random(ta * 8, 21), random(tb * 8, 22));
    let mut padded = sa.clone();
    padded.resize(tb * 8, 0.0);
    let batch_speech = t3([padded, sb.clone()].concat(), [2, tb, 8], &device);
    let ids = Tensor::<2>::from_data(
        TensorData::new(vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0], [2, 3]),
        &device,
    );
    for incremental in [true, false] {
        let both =
            vqvae2::host(m.forward_train(batch_speech.clone(), ids.clone(), tb, incremental));
        let alone = vqvae2::host(m.forward_train(
            t3(sa.clone(), [1, ta, 8], &device),
            one_hot(0, 3, &device),
            ta,
            incremental,
        ));
        let long = vqvae2::host(m.forward_train(
            t3(sb.clone(), [1, tb, 8], &device),
            one_hot(2, 3, &device),
            tb,
            incremental,
        ));
        let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-5);
        assert!(
            close(&both[..ta * 10], &alone),
            "incremental {incremental}: the padded clip"
        );
        assert!(
            close(&both[tb * 10..], &long),
            "incremental {incremental}: the other clip"
        );
    }
}

/// Every weight tensor of the model, flattened, by name.
fn weights(m: &FaceFormer) -> Vec<(&'static str, Vec<f32>)> {
    let l = &m.transformer_decoder;
    vec![
        (
            "audio_feature_map",
            vqvae2::host(m.audio_feature_map.weight.val()),
        ),
        ("vertice_map", vqvae2::host(m.vertice_map.weight.val())),
        ("vertice_map_r", vqvae2::host(m.vertice_map_r.weight.val())),
        ("obj_vector", vqvae2::host(m.obj_vector.weight.val())),
        ("self_attn.q", vqvae2::host(l.self_attn.q.weight.val())),
        ("self_attn.k", vqvae2::host(l.self_attn.k.weight.val())),
        (
            "multihead_attn.v",
            vqvae2::host(l.multihead_attn.v.weight.val()),
        ),
        ("linear1", vqvae2::host(l.linear1.weight.val())),
        ("norm3", vqvae2::host(l.norm3.gamma.val())),
    ]
}

#[test]
fn the_gradient_reaches_every_part_through_the_autoregressive_chain() {
    let _guard = seeded();
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let c = tiny(8, 1, 10);
    // At initialisation only the output map learns (its zero weights block the rest), as in
    // the reference; with a non-zero output map every part gets a gradient.
    for (random_out, expect_all, incremental) in [
        (false, false, false),
        (true, true, false),
        (true, true, true),
    ] {
        let m = if random_out {
            with_random_output(&c, &ad)
        } else {
            c.init(&ad)
        };
        let before = weights(&m.valid());
        let speech = t3(random(12 * 8, 6), [1, 12, 8], &ad);
        let target = t3(random(12 * 10, 7), [1, 12, 10], &ad);
        let pred = m.forward_train(speech, one_hot(1, 3, &ad), 12, incremental);
        let loss = (pred - target).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        let mut optim = AdamConfig::new().init();
        let m = optim.step(1e-2, m, grads);
        for ((name, a), (_, b)) in before.iter().zip(weights(&m.valid())) {
            let moved = a.iter().zip(&b).any(|(x, y)| x != y);
            let must = expect_all || *name == "vertice_map_r";
            assert_eq!(moved, must, "{name} (random output map: {random_out})");
        }
    }
}

struct Toy {
    speech: Vec<Vec<f32>>,
    motion: Vec<Vec<f32>>,
    frames: Vec<usize>,
    identity: Vec<Vec<f32>>,
}

/// Clips whose motion is a fixed linear map of their speech plus a per-subject offset.
fn toy() -> Toy {
    let (sd, md) = (6, 5);
    let map = random(sd * md, 11);
    let mut t = Toy {
        speech: vec![],
        motion: vec![],
        frames: vec![],
        identity: vec![],
    };
    for c in 0..6 {
        let frames = 10 + c;
        let s = random(frames * sd, 100 + c as u64);
        let subj = c % 3;
        let mut m = vec![0.0; frames * md];
        for f in 0..frames {
            for j in 0..md {
                m[f * md + j] = 0.3 * subj as f32
                    + (0..sd)
                        .map(|i| s[f * sd + i] * map[i * md + j])
                        .sum::<f32>()
                        * 0.5;
            }
        }
        let mut id = vec![0.0; 3];
        id[subj] = 1.0;
        t.speech.push(s);
        t.motion.push(m);
        t.frames.push(frames);
        t.identity.push(id);
    }
    t
}

#[test]
fn trains_through_the_shared_trainer_and_resumes_exactly() {
    let _guard = seeded();
    let device = Device::flex();
    let toy = toy();
    let (train, val) = (vec![0, 1, 2, 3], vec![4, 5]);
    let clips = Clips {
        speech: &toy.speech,
        speech_dim: 6,
        motion: &toy.motion,
        motion_dim: 5,
        frames: &toy.frames,
        identity: &toy.identity,
        train: &train,
        val: &val,
    };
    let c = tiny(6, 1, 5);
    let tc = TrainConfig {
        epochs: 6,
        batch_size: 1,
        lr_init: 3e-3,
        lr_schedule: LrSchedule::Constant,
        log_every: 1,
        ..TrainConfig::default()
    };
    let quiet = RunOptions::quiet();
    let dir = tempfile::tempdir().unwrap();
    let whole = RunDir::new(dir.path().join("whole"));
    let state = train_faceformer(&whole, &c, &tc, &clips, &device, &quiet).unwrap();
    assert_eq!(state.epoch, 6);
    let first_val = validate_faceformer(&c.init(&device), &clips, &device).unwrap();
    let trained = load_faceformer(&whole.last_model(), &c, &device).unwrap();
    let last_val = validate_faceformer(&trained, &clips, &device).unwrap();
    assert!(last_val < 0.7 * first_val, "val {first_val} → {last_val}");

    // Killed after 9 steps (mid-epoch 3), then resumed: the same weights bit for bit.
    let split = RunDir::new(dir.path().join("split"));
    let stop = RunOptions {
        stop_after_steps: Some(9),
        ..RunOptions::quiet()
    };
    train_faceformer(&split, &c, &tc, &clips, &device, &stop).unwrap();
    train_faceformer(&split, &c, &tc, &clips, &device, &quiet.resuming(true)).unwrap();
    let resumed = load_faceformer(&split.last_model(), &c, &device).unwrap();
    for ((name, a), (_, b)) in weights(&trained).iter().zip(weights(&resumed)) {
        assert_eq!(a, &b, "{name} differs after resume");
    }
    // Another configuration refuses to resume the run.
    let other = FaceFormerConfig {
        feature_dim: 8,
        ..tiny(6, 1, 5)
    };
    let e =
        train_faceformer(&whole, &other, &tc, &clips, &device, &quiet.resuming(true)).unwrap_err();
    assert!(e.to_string().contains("another FaceFormer"), "{e}");
}
