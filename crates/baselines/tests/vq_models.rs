//! CodeTalker and ProbTalk3D and the pieces they share: the §0.4 block and front against an
//! independent NumPy reference, the two code-row layouts, BASELINES.md §0.6's shape
//! walk-through, where the gradient goes in the second stages, and training through the
//! shared trainer with exact resume.

use baselines::l2l::{Position, StackConfig};
use baselines::objectives::{
    CodeTalkerObjective, Frozen, PriorLoss, PriorObjective, ProbTalk3DObjective,
};
use baselines::probtalk3d::Params;
use baselines::train::{Clips, Objective, load_module};
use baselines::vq::{Layout, from_rows, to_rows};
use baselines::{CodeTalkerConfig, ProbTalk3DConfig};
use burn::module::{Module, Param};
use burn::nn::LinearConfig;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vqvae2::trainer::RunDir;

mod common;
use common::{fit, max_abs_diff, recipe, seeded};

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| r.gen_range(-1.0..1.0)).collect()
}

fn t3(v: Vec<f32>, s: [usize; 3], d: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, s), d)
}

fn tiny_stack(position: Position) -> StackConfig {
    StackConfig {
        hidden: 16,
        heads: 2,
        ff: 24,
        layers: 1,
        position,
        dropout: 0.1,
    }
}

#[test]
fn the_block_and_front_match_the_numpy_reference() {
    let fx: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/l2l_block.json")).unwrap();
    let v = |k: &str| -> Vec<f32> {
        fx[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect()
    };
    let n = |k: &str| fx[k].as_u64().unwrap() as usize;
    let (t, d, h, ff) = (n("T"), n("D"), n("H"), n("FF"));
    let device = Device::flex();
    let cfg = StackConfig {
        hidden: d,
        heads: h,
        ff,
        layers: 1,
        position: Position::Sinusoid,
        dropout: 0.0,
    };
    let p2 = |k: &str, s: [usize; 2]| {
        Param::from_tensor(Tensor::<2>::from_data(TensorData::new(v(k), s), &device))
    };
    let p1 = |k: &str| {
        Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(v(k), [v(k).len()]),
            &device,
        ))
    };
    let mut front = cfg.init_front(&device);
    front.conv.weight = Param::from_tensor(Tensor::<3>::from_data(
        TensorData::new(v("conv_w"), [d, d, 5]),
        &device,
    ));
    front.conv.bias = Some(p1("conv_b"));
    front.linear.weight = p2("lin_w", [d, d]);
    front.linear.bias = Some(p1("lin_b"));
    let mut stack = cfg.init_stack(&device);
    let b = &mut stack.blocks[0];
    b.attn.qkv.weight = p2("qkv_w", [d, 3 * d]);
    b.attn.proj.weight = p2("proj_w", [d, d]);
    b.attn.proj.bias = Some(p1("proj_b"));
    b.fc1.weight = p2("fc1_w", [d, ff]);
    b.fc1.bias = Some(p1("fc1_b"));
    b.fc2.weight = p2("fc2_w", [ff, d]);
    b.fc2.bias = Some(p1("fc2_b"));
    let x = t3(v("x"), [1, t, d], &device);
    let f = front.valid().forward(x);
    let got_front = vqvae2::host(f.clone());
    assert!(
        max_abs_diff(&got_front, &v("front")) < 1e-4,
        "front {}",
        max_abs_diff(&got_front, &v("front"))
    );
    let got = vqvae2::host(stack.valid().forward(f));
    assert!(
        max_abs_diff(&got, &v("block")) < 1e-4,
        "block {}",
        max_abs_diff(&got, &v("block"))
    );
    // The head-width scale (the usual one) would be a different function: the check bites.
    let usual = v("block");
    assert!(usual.iter().map(|x| x.abs()).fold(0.0f32, f32::max) > 0.5);
}

#[test]
fn code_rows_follow_each_reference_layout() {
    let device = Device::flex();
    // z[t, c] = 1000·c + t: a row's values say which channel and frames it holds.
    for (t, d, c) in [(130, 256, 128), (74, 256, 128), (5, 8, 4)] {
        let z: Vec<f32> = (0..t)
            .flat_map(|ti| (0..d).map(move |ci| (1000 * ci + ti) as f32))
            .collect();
        let zt = t3(z.clone(), [1, t, d], &device);
        let rows = vqvae2::host(to_rows(zt.clone(), Layout::ChannelMajor, c));
        assert_eq!(rows.len(), t * d);
        // Channel-major: the flat (D, T) buffer cut into rows of c.
        for (r, row) in rows.chunks(c).enumerate() {
            for (k, x) in row.iter().enumerate() {
                let flat = r * c + k;
                let (ch, ti) = (flat / t, flat % t);
                assert_eq!(*x, (1000 * ch + ti) as f32);
            }
        }
        if t >= c {
            // The first row is c consecutive time steps of channel 0.
            let first: Vec<f32> = (0..c).map(|k| k as f32).collect();
            assert_eq!(&rows[..c], &first[..]);
        }
        let frame = vqvae2::host(to_rows(zt.clone(), Layout::FrameMajor, c));
        assert_eq!(
            frame, z,
            "frame-major rows are each frame's consecutive chunks"
        );
        for layout in [Layout::ChannelMajor, Layout::FrameMajor] {
            let back = from_rows(to_rows(zt.clone(), layout, c), layout, [1, t, d]);
            assert_eq!(vqvae2::host(back), z, "{layout:?} round trip");
        }
    }
}

#[test]
fn a_3_s_clip_walks_through_the_shapes_of_the_spec() {
    let _guard = seeded();
    // §0.6: 148 features at 50 Hz → 74 frames; ProbTalk3D 2·74 = 148 rows × 128, 53 outputs;
    // CodeTalker 74·16 = 1184 rows × 64.
    let device = Device::flex();
    let pt = ProbTalk3DConfig {
        predictor: StackConfig {
            layers: 1,
            ..ProbTalk3DConfig::new(12, 2, 43, Params::Reference53).predictor
        },
        ..ProbTalk3DConfig::new(12, 2, 43, Params::Reference53)
    };
    pt.validate().unwrap();
    let mut small_prior = pt.prior.clone();
    small_prior.stack.layers = 1;
    let prior = small_prior.init(&device).valid();
    let model = pt.init(&device).valid();
    let speech = t3(random(148 * 12, 1), [1, 148, 12], &device);
    let mut style = vec![0.0; 43];
    style[3] = 1.0;
    style[32 + 6] = 1.0;
    style[40 + 2] = 1.0;
    let style = Tensor::<2>::from_data(TensorData::new(style, [1, 43]), &device);
    let z = model.forward(speech.clone(), style.clone(), 74);
    assert_eq!(z.dims(), [1, 74, 256]);
    let q = prior.quantizer.quantize(z.clone());
    assert_eq!(q.codes.dims(), [148]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let out = model.generate(&prior, speech, style, 74, 0.2, Some(&mut rng));
    assert_eq!(out.dims(), [1, 74, 53]);

    let mut ct = CodeTalkerConfig::new(12, 2, 3, 300);
    ct.prior.stack.layers = 1;
    ct.layers = 1;
    ct.feature_dim = 64;
    ct.validate().unwrap();
    let prior = ct.prior.init(&device).valid();
    let z = prior.encode(t3(random(74 * 300, 2), [1, 74, 300], &device));
    assert_eq!(z.dims(), [1, 74, 1024]);
    assert_eq!(prior.quantizer.quantize(z).codes.dims(), [1184]);
}

#[test]
fn scaling_is_the_fixed_min_max_and_round_trips() {
    let mut frame = vec![0.0f32; 103];
    frame[0] = 3.0;
    frame[49] = -3.0;
    frame[50] = 1.5; // dropped by the 53-parameter model
    frame[100] = 0.5;
    frame[101] = -0.1;
    frame[102] = 0.2;
    let s = Params::Reference53.scale(&frame);
    assert_eq!(s.len(), 53);
    assert_eq!((s[0], s[49], s[50], s[51]), (1.0, 0.0, 1.0, 0.0));
    assert!((s[52] - 0.5).abs() < 1e-6);
    assert!((s[1] - 0.5).abs() < 1e-6, "ψ = 0 scales to 0.5");
    let back = Params::Reference53.unscale(&s);
    assert_eq!(back.len(), 103);
    assert_eq!(back[50], 0.0, "ψ[50:100] are zero after decoding");
    for i in (0..50).chain(100..103) {
        assert!((back[i] - frame[i]).abs() < 1e-5, "{i}");
    }
    let all = Params::All103.unscale(&Params::All103.scale(&frame));
    assert!((all[50] - 1.5).abs() < 1e-5);
}

#[test]
fn temperature_sampling_uses_squared_distances() {
    // Two codes whose squared distances differ by Δ: the second is drawn with probability
    // e^(−Δ/τ)/(1 + e^(−Δ/τ)) (§4.6: Δ = 0.46 at τ 0.2 gives a relative weight of 0.1).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let d = [1.0f32, 1.46];
    let n = 20000;
    let second = (0..n)
        .filter(|_| baselines::vq::sample_row(&d, 0.2, &mut rng) == 1)
        .count() as f64
        / n as f64;
    let expected = (-0.46f64 / 0.2).exp() / (1.0 + (-0.46f64 / 0.2).exp());
    assert!((second - expected).abs() < 0.01, "{second} vs {expected}");
}

/// A training set of `n` clips of `t` frames: speech drives the motion through a fixed map.
struct Data {
    speech: Vec<Vec<f32>>,
    motion: Vec<Vec<f32>>,
    frames: Vec<usize>,
    cond: Vec<Vec<f32>>,
    train: Vec<usize>,
    val: Vec<usize>,
}

fn data(n: usize, t: usize, sd: usize, md: usize, cd: usize) -> Data {
    let speech: Vec<Vec<f32>> = (0..n).map(|i| random(t * sd, 100 + i as u64)).collect();
    let motion = speech
        .iter()
        .map(|s| {
            s.chunks(sd)
                .flat_map(|f| (0..md).map(move |k| 0.5 + 0.3 * f[k % sd]))
                .collect()
        })
        .collect();
    let cond = (0..n)
        .map(|i| {
            let mut v = vec![0.0; cd];
            v[i % cd] = 1.0;
            v
        })
        .collect();
    Data {
        speech,
        motion,
        frames: vec![t; n],
        cond,
        train: (0..n - 2).collect(),
        val: vec![n - 2, n - 1],
    }
}

impl Data {
    fn clips(&self, sd: usize, md: usize) -> Clips<'_> {
        Clips {
            speech: &self.speech,
            speech_dim: sd,
            motion: &self.motion,
            motion_dim: md,
            frames: &self.frames,
            identity: &self.cond,
            train: &self.train,
            val: &self.val,
        }
    }
}

/// No gradient reaches the frozen prior's decoder or codebook.
fn assert_frozen(frozen: &baselines::objectives::Frozen, grads: &burn::tensor::Gradients) {
    let prior = &frozen.training;
    assert!(
        prior.decoder_out.weight.grad(grads).is_none(),
        "the prior's decoder is frozen"
    );
    assert!(
        prior.quantizer.embedding.grad(grads).is_none(),
        "the codebook is frozen"
    );
}

fn tiny_probtalk3d() -> ProbTalk3DConfig {
    let mut c = ProbTalk3DConfig::new(4, 1, 5, Params::Reference53);
    c.prior.stack = tiny_stack(Position::Sinusoid);
    c.prior.codes = 16;
    c.prior.code_width = 8;
    c.predictor = tiny_stack(Position::Sinusoid);
    c
}

#[test]
fn probtalk3d_trains_both_stages_with_exact_resume_and_a_frozen_prior() {
    let _guard = seeded();
    let device = Device::flex();
    let c = tiny_probtalk3d();
    c.validate().unwrap();
    let d = data(6, 12, 4, 53, 5);
    let clips = d.clips(4, 53);
    let prior_obj = || PriorObjective {
        config: c.prior.clone(),
        with: PriorLoss::ProbTalk3D { expressions: 50 },
        crop: Some(8),
    };
    let tmp = tempfile::tempdir().unwrap();
    // Stage 1: 2 epochs straight vs 1 + resume to 2.
    let init = |seed: u64| {
        let ad = device.clone().autodiff();
        ad.seed(seed);
        c.prior.init(&ad)
    };
    let train_to = |run: &RunDir, epochs: usize, resume: bool| {
        fit(
            run,
            prior_obj(),
            init(1),
            &recipe(epochs, 1e-3),
            &clips,
            resume,
        )
        .unwrap();
    };
    let straight = RunDir::new(tmp.path().join("straight"));
    train_to(&straight, 2, false);
    let resumed = RunDir::new(tmp.path().join("resumed"));
    train_to(&resumed, 1, false);
    train_to(&resumed, 2, true);
    let load = |r: &RunDir| load_module(&r.root.join("last.bpk"), c.prior.init(&device)).unwrap();
    let (a, b) = (load(&straight), load(&resumed));
    let w = |m: &baselines::MotionPrior| vqvae2::host(m.decoder_out.weight.val());
    assert_eq!(w(&a), w(&b), "resumed weights equal the straight run's");
    let fresh = c.prior.init(&device);
    assert_ne!(w(&a), w(&fresh));

    // Stage 2: gradient reaches the predictor, not the frozen prior.
    let frozen = Frozen::new(&a, &device);
    let obj = ProbTalk3DObjective {
        config: c.clone(),
        with: frozen,
        crop: Some(8),
    };
    let ad = device.clone().autodiff();
    let model = c.init(&ad);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let batch = clips.crops(&[0, 1], 1, Some(8), &mut rng, &ad);
    let loss = obj.loss(&model, &batch, &mut rng, true);
    let grads = loss.total.backward();
    let g = model
        .audio_map
        .weight
        .grad(&grads)
        .expect("the predictor trains");
    assert!(vqvae2::host(g).iter().any(|x| *x != 0.0));
    assert_frozen(&obj.with, &grads);
    let run = RunDir::new(tmp.path().join("stage2"));
    fit(&run, obj, c.init(&ad), &recipe(1, 1e-3), &clips, false).unwrap();
    assert!(run.root.join("last.bpk").exists());
}

#[test]
fn codetalker_feedback_window_and_teacher_forcing_agree_where_they_must() {
    let _guard = seeded();
    let device = Device::flex();
    let mut c = CodeTalkerConfig::new(4, 1, 3, 20);
    c.prior.stack = tiny_stack(Position::Constant);
    c.prior.codes = 16;
    c.prior.code_width = 4;
    c.feature_dim = 16;
    c.layers = 2;
    c.validate().unwrap();
    device.seed(5);
    let prior = c.prior.init(&device).valid();
    let mut model = c.init(&device);
    // A non-zero head (the zero init makes every feature 0).
    model.feat_map = LinearConfig::new(16, 16).with_bias(false).init(&device);
    let model = model.valid();
    let speech = t3(random(9 * 4, 4), [1, 9, 4], &device);
    let id = Tensor::<2>::from_data(TensorData::new(vec![0.0, 1.0, 0.0], [1, 3]), &device);
    let full = vqvae2::host(model.generate(&prior, speech.clone(), id.clone(), 9));
    assert_eq!(full.len(), 9 * 20);
    // A window as long as the clip is the reference loop.
    let mut windowed = model.clone();
    windowed.feedback_window = 9;
    assert_eq!(
        full,
        vqvae2::host(windowed.generate(&prior, speech.clone(), id.clone(), 9))
    );
    // A 2-frame window is a different (approximate) function.
    windowed.feedback_window = 2;
    let approx = vqvae2::host(windowed.generate(&prior, speech.clone(), id.clone(), 9));
    assert!(max_abs_diff(&full, &approx) > 0.0);

    // CodeTalker-ND: at a temperature far below any gap between codes every draw is the
    // nearest code (the deterministic loop); warm, draws differ by seed and repeat with it.
    let sampled = |tau: f64, seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let inputs = (speech.clone(), id.clone());
        vqvae2::host(model.generate_sampled(&prior, inputs, 9, tau, &mut rng))
    };
    assert_eq!(sampled(1e-12, 1), full);
    let (a, b) = (sampled(10.0, 1), sampled(10.0, 2));
    assert_eq!(a, sampled(10.0, 1));
    assert!(max_abs_diff(&a, &b) > 0.0 && max_abs_diff(&a, &full) > 0.0);

    // Stage 2 trains through the shared trainer against the frozen prior: the gradient
    // reaches the predictor (through the straight-through codes and the frozen decoder), not
    // the prior.
    let d = data(5, 10, 4, 20, 3);
    let clips = d.clips(4, 20);
    let obj = CodeTalkerObjective {
        config: c.clone(),
        with: Frozen::new(&prior, &device),
        crop: None,
    };
    {
        let ad = device.clone().autodiff();
        let mut m = c.init(&ad);
        m.feat_map = LinearConfig::new(16, 16).with_bias(false).init(&ad);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let batch = clips.crops(&[0, 1], 1, None, &mut rng, &ad);
        let grads = obj.loss(&m, &batch, &mut rng, true).total.backward();
        for (what, g) in [
            ("feat_map", m.feat_map.weight.grad(&grads)),
            ("audio_feature_map", m.audio_feature_map.weight.grad(&grads)),
            ("vertice_mapping", m.vertice_mapping.weight.grad(&grads)),
        ] {
            let g = g.unwrap_or_else(|| panic!("{what} gets no gradient"));
            assert!(vqvae2::host(g).iter().any(|x| *x != 0.0), "{what}");
        }
        assert_frozen(&obj.with, &grads);
    }
    let tmp = tempfile::tempdir().unwrap();
    let run = RunDir::new(tmp.path().join("ct"));
    let ad = device.clone().autodiff();
    let state = fit(&run, obj, c.init(&ad), &recipe(2, 1e-3), &clips, false).unwrap();
    assert_eq!(state.epoch, 2);
}

#[test]
fn bad_clips_are_named_before_training() {
    let _guard = seeded();
    let device = Device::flex();
    let c = tiny_probtalk3d();
    let mut d = data(5, 10, 4, 53, 5);
    d.speech[3].truncate(10);
    let clips = d.clips(4, 53);
    let obj = PriorObjective {
        config: c.prior.clone(),
        with: PriorLoss::ProbTalk3D { expressions: 50 },
        crop: None,
    };
    let tmp = tempfile::tempdir().unwrap();
    let ad = device.clone().autodiff();
    let err = fit(
        &RunDir::new(tmp.path()),
        obj,
        c.prior.init(&ad),
        &recipe(1, 1e-3),
        &clips,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("clip 3") && err.contains("speech"), "{err}");
}

/// CodeTalker's style embedding draws N(0, 1), as the reference's `nn.Embedding` does (a
/// Linear's U(±1/√n) init is about 10× smaller); configurations from before keep theirs.
#[test]
fn codetalker_style_is_initialised_as_an_embedding() {
    let _guard = seeded();
    let device = Device::flex();
    let std_of = |c: &CodeTalkerConfig| {
        device.seed(3);
        let w = vqvae2::host(c.init(&device).learnable_style_emb.weight.val());
        let mean = w.iter().sum::<f32>() / w.len() as f32;
        (w.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / w.len() as f32).sqrt()
    };
    let c = CodeTalkerConfig::new(4, 1, 8, 20);
    let normal = std_of(&c);
    assert!((normal - 1.0).abs() < 0.05, "N(0, 1) std {normal}");
    let old: CodeTalkerConfig = {
        let mut v = serde_json::to_value(&c).unwrap();
        v.as_object_mut().unwrap().remove("style_normal_init");
        serde_json::from_value(v).unwrap()
    };
    assert!(!old.style_normal_init);
    // U(±1/√8): std 1/√24 ≈ 0.204.
    let uniform = std_of(&old);
    assert!((uniform - 24f32.powf(-0.5)).abs() < 0.02, "U std {uniform}");
}
