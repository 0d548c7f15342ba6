//! FaceDiffuser: the cosine schedule's check values (BASELINES.md §3.3), the samplers against
//! an oracle denoiser, the Huber loss, the §0.6 shapes, the zero-initialised output and
//! training with exact resume.

use baselines::diffusion::{Sampler, Schedule};
use baselines::facediffuser::{FaceDiffuserConfig, StylePlacement, gaussian};
use baselines::objectives::{FaceDiffuserObjective, huber};
use baselines::train::{Clips, load_module};
use burn::module::Module;
use burn::nn::LinearConfig;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::trainer::RunDir;

mod common;
use common::{fit, max_abs_diff, recipe, seeded};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

#[test]
fn the_cosine_schedule_gives_the_spec_check_values() {
    let s = Schedule::cosine(1000);
    assert!(close(s.betas[0], 4.128e-5, 1e-3), "β0 {}", s.betas[0]);
    assert!(
        close(s.alpha_bar[0], 0.999959, 1e-6),
        "ᾱ0 {}",
        s.alpha_bar[0]
    );
    assert!(
        close(s.alpha_bar[99], 0.972093, 1e-6),
        "ᾱ99 {}",
        s.alpha_bar[99]
    );
    assert!(
        close(s.alpha_bar[499], 0.4938, 1e-3),
        "ᾱ499 {}",
        s.alpha_bar[499]
    );
    assert_eq!(s.betas[999], 0.999);
    assert!(close((1.0 - s.alpha_bar[99]).sqrt(), 0.1671, 1e-3));
    let s500 = Schedule::cosine(500);
    assert!(
        close(s500.alpha_bar[99], 0.898706, 1e-6),
        "{}",
        s500.alpha_bar[99]
    );
    // The clipped log variance: entry 0 is entry 1's.
    assert_eq!(s.posterior_log_variance[0], s.posterior_log_variance[1]);
}

/// A DDPM step at t > 0 against the posterior computed here from the definitions (the cosine
/// ᾱ of Nichol & Dhariwal, `β_t = 1 − ᾱ_t/ᾱ_{t−1}` clipped at 0.999):
/// `x_{t−1} = β_t√ᾱ_{t−1}/(1−ᾱ_t)·x̂₀ + (1−ᾱ_{t−1})√α_t/(1−ᾱ_t)·x_t + √β̃_t·z`,
/// `β̃_t = β_t(1−ᾱ_{t−1})/(1−ᾱ_t)`. (At t = 0 both samplers return x̂₀ whatever the
/// coefficients, so the oracle test below cannot see a wrong one.)
#[test]
fn a_ddpm_step_is_the_posterior_of_the_definitions() {
    let n = 1000;
    let abar = |u: f64| {
        ((u + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
            .cos()
            .powi(2)
    };
    let betas: Vec<f64> = (0..n)
        .map(|i| (1.0 - abar((i + 1) as f64 / n as f64) / abar(i as f64 / n as f64)).min(0.999))
        .collect();
    let cumulative = |t: usize| betas[..=t].iter().map(|b| 1.0 - b).product::<f64>();
    let s = Schedule::cosine(n);
    let d = Device::flex();
    let fill = |v: f32| Tensor::<3>::from_data(TensorData::new(vec![v; 4], [1, 2, 2]), &d);
    let (x_t, x0, z) = (0.8f64, -0.3f64, 0.6f64);
    for t in [1usize, 250, 500, 998] {
        let (ab, abp, beta) = (cumulative(t), cumulative(t - 1), betas[t]);
        let c1 = beta * abp.sqrt() / (1.0 - ab);
        let c2 = (1.0 - abp) * (1.0 - beta).sqrt() / (1.0 - ab);
        let var = beta * (1.0 - abp) / (1.0 - ab);
        let want = c1 * x0 + c2 * x_t + var.sqrt() * z;
        let got = vqvae2::host(s.ddpm_step(fill(x_t as f32), fill(x0 as f32), t, fill(z as f32)));
        assert!(
            close(got[0] as f64, want, 1e-5),
            "t = {t}: {} vs {want}",
            got[0]
        );
    }
}

#[test]
fn both_samplers_reach_x0_with_an_oracle_denoiser() {
    let s = Schedule::cosine(1000);
    let d = Device::flex();
    let t = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 8, 8]), &d);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x0v: Vec<f32> = gaussian(&mut rng, 64, 0.1);
    for sampler in [Sampler::Ddim { start: 99 }, Sampler::Ddpm] {
        let (plan, scale) = sampler.plan(&s);
        let mut x = t(gaussian(&mut rng, 64, scale));
        for &step in &plan {
            x = match sampler {
                Sampler::Ddim { .. } => s.ddim_step(x, t(x0v.clone()), step),
                Sampler::Ddpm => {
                    s.ddpm_step(x, t(x0v.clone()), step, t(gaussian(&mut rng, 64, 1.0)))
                }
            };
        }
        let x = vqvae2::host(x);
        let worst = max_abs_diff(&x, &x0v);
        assert!(worst < 1e-5, "{sampler:?}: {worst}");
        assert_eq!(
            plan.len(),
            if sampler == Sampler::Ddpm { 1000 } else { 100 }
        );
    }
    // DDIM from "skip 900" starts at √(1−ᾱ99)·z.
    assert!(close(Sampler::Ddim { start: 99 }.plan(&s).1, 0.1671, 1e-3));
    // A DDIM step with a wrong x̂0 does not return it: the x_t term carries through, by
    // √(1−ᾱ_{t−1})/(√ᾱ_t·√(1/ᾱ_t − 1)).
    let step = vqvae2::host(s.ddim_step(t(vec![1.0; 64]), t(vec![0.0; 64]), 50));
    let (ab, abp) = (s.alpha_bar[50], s.alpha_bar_prev[50]);
    let want = (1.0 - abp).sqrt() / (ab.sqrt() * (1.0 / ab - 1.0).sqrt());
    assert!(close(step[0] as f64, want, 1e-5), "{} vs {want}", step[0]);
    // The forward process: √ᾱ_t·x₀ + √(1−ᾱ_t)·ε, one step per clip.
    let two = |v: f32| Tensor::<3>::from_data(TensorData::new(vec![v; 2], [2, 1, 1]), &d);
    let q = vqvae2::host(s.q_sample(two(1.0), &[0, 999], two(2.0)));
    assert!(close(
        q[0] as f64,
        s.alpha_bar[0].sqrt() + 2.0 * (1.0 - s.alpha_bar[0]).sqrt(),
        1e-5
    ));
    assert!(close(
        q[1] as f64,
        s.alpha_bar[999].sqrt() + 2.0 * (1.0 - s.alpha_bar[999]).sqrt(),
        1e-5
    ));
}

#[test]
fn huber_is_quadratic_below_one_and_linear_above() {
    let d = Device::flex();
    let t = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [1, 1, 4]), &d);
    let l = vqvae2::host(huber(t(vec![0.5, -2.0, 0.0, 3.0]), t(vec![0.0; 4])))[0];
    let expected = (0.125 + 1.5 + 0.0 + 2.5) / 4.0;
    assert!((l - expected).abs() < 1e-6, "{l}");
}

fn tiny(placement: StylePlacement) -> FaceDiffuserConfig {
    FaceDiffuserConfig {
        latent: 8,
        gru_width: 8,
        steps: 50,
        style_placement: placement,
        sampler: Sampler::Ddim { start: 9 },
        ..FaceDiffuserConfig::new(6, 2, 5, 30)
    }
}

#[test]
fn a_3_s_clip_walks_through_the_shapes_and_samples_differ_by_seed_only() {
    let _guard = seeded();
    let device = Device::flex();
    for placement in [StylePlacement::Tokens, StylePlacement::GruOutput] {
        let c = tiny(placement);
        c.validate().unwrap();
        device.seed(2);
        let mut m = c.init(&device);
        let speech = Tensor::<3>::from_data(
            TensorData::new(
                gaussian(&mut ChaCha8Rng::seed_from_u64(3), 148 * 6, 1.0),
                [1, 148, 6],
            ),
            &device,
        );
        let style = Tensor::<2>::from_data(
            TensorData::new(vec![0.0, 1.0, 0.0, 0.0, 1.0], [1, 5]),
            &device,
        );
        // Zero-initialised output: every x̂0 is the template (0), whatever the noise.
        let audio = m.audio_tokens(speech.clone(), style.clone(), 74);
        assert_eq!(audio.dims(), [1, 74, 8]);
        let xt = Tensor::<3>::ones([1, 74, 30], &device);
        let x0 = vqvae2::host(m.denoise(xt, &[7], audio, style.clone()));
        assert!(x0.iter().all(|x| *x == 0.0));
        m.out = LinearConfig::new(8, 30).init(&device);
        // A random tiny net can map every small input to ReLU's flat side (the motion path
        // then ignores x_t); a centred delta kernel and no bias keep the noise visible.
        let mut delta = vec![0.0f32; 9];
        delta[4] = 1.0;
        m.motion_conv.weight = burn::module::Param::from_tensor(Tensor::<3>::from_data(
            TensorData::new(delta, [1, 1, 9]),
            &device,
        ));
        m.motion_map.bias = None;
        let m = m.valid();
        let a = m.generate(c.sampler, speech.clone(), style.clone(), 74, 3, 11);
        let b = m.generate(c.sampler, speech.clone(), style.clone(), 74, 3, 11);
        let other = m.generate(c.sampler, speech.clone(), style.clone(), 74, 3, 12);
        assert_eq!(a.len(), 3);
        assert_eq!(a[0].len(), 74 * 30);
        assert!(a == b, "same seed, same samples");
        assert!(a[0] != a[1], "samples of one call differ");
        assert!(a[0] != other[0], "another seed gives another sample");
    }
    assert!(tiny(StylePlacement::GruOutput).validate().is_ok());
    let bad = FaceDiffuserConfig {
        gru_width: 4,
        ..tiny(StylePlacement::GruOutput)
    };
    assert!(bad.validate().unwrap_err().contains("gru_width"));
}

#[test]
fn facediffuser_trains_with_exact_resume_and_learns() {
    let _guard = seeded();
    let device = Device::flex();
    let c = FaceDiffuserConfig {
        audio_ratio: 1,
        ..tiny(StylePlacement::Tokens)
    };
    let n = 6;
    let t = 10;
    let speech: Vec<Vec<f32>> = (0..n)
        .map(|i| gaussian(&mut ChaCha8Rng::seed_from_u64(i as u64), t * 6, 1.0))
        .collect();
    let motion: Vec<Vec<f32>> = speech
        .iter()
        .map(|s| {
            s.chunks(6)
                .flat_map(|f| (0..30).map(move |k| 0.05 * f[k % 6]))
                .collect()
        })
        .collect();
    let cond: Vec<Vec<f32>> = (0..n)
        .map(|i| {
            let mut v = vec![0.0; 5];
            v[i % 5] = 1.0;
            v
        })
        .collect();
    let frames = vec![t; n];
    let (train, val) = ((0..4).collect::<Vec<_>>(), vec![4, 5]);
    let clips = Clips {
        speech: &speech,
        speech_dim: 6,
        motion: &motion,
        motion_dim: 30,
        frames: &frames,
        identity: &cond,
        train: &train,
        val: &val,
    };
    let obj = || FaceDiffuserObjective {
        config: c.clone(),
        with: Schedule::cosine(c.steps),
        crop: Some(8),
    };
    let init = || {
        let ad = device.clone().autodiff();
        ad.seed(4);
        c.init(&ad)
    };
    let tmp = tempfile::tempdir().unwrap();
    let straight = RunDir::new(tmp.path().join("a"));
    let s = fit(&straight, obj(), init(), &recipe(4, 3e-3), &clips, false).unwrap();
    let again = RunDir::new(tmp.path().join("c"));
    fit(&again, obj(), init(), &recipe(4, 3e-3), &clips, false).unwrap();
    let resumed = RunDir::new(tmp.path().join("b"));
    fit(&resumed, obj(), init(), &recipe(2, 3e-3), &clips, false).unwrap();
    fit(&resumed, obj(), init(), &recipe(4, 3e-3), &clips, true).unwrap();
    let load = |r: &RunDir| load_module(&r.root.join("last.bpk"), c.init(&device)).unwrap();
    let w = |r: &RunDir| vqvae2::host(load(r).out.weight.val());
    assert!(w(&straight) == w(&again), "two straight runs agree");
    assert!(w(&straight) == w(&resumed), "resumed = straight");
    assert!(
        w(&straight).iter().any(|x| *x != 0.0),
        "the zero output layer trained"
    );
    assert_eq!(s.epoch, 4);
}

/// The GRU starts as PyTorch's does, every weight and bias U(±1/√width) (burn's default is
/// Xavier normal); configurations from before keep theirs.
#[test]
fn the_gru_is_initialised_as_pytorch_does() {
    let _guard = seeded();
    let device = Device::flex();
    let c = FaceDiffuserConfig {
        latent: 16,
        gru_width: 64,
        ..FaceDiffuserConfig::new(6, 1, 5, 30)
    };
    let m = c.init(&device);
    let k = 1.0 / 8.0; // 1/√64
    for layer in &m.gru {
        for gate in [&layer.update_gate, &layer.reset_gate, &layer.new_gate] {
            for lin in [&gate.input_transform, &gate.hidden_transform] {
                let mut v = vqvae2::host(lin.weight.val());
                v.extend(vqvae2::host(lin.bias.as_ref().expect("bias").val()));
                assert!(v.iter().all(|x| x.abs() <= k), "outside ±1/√width");
                let std = (v.iter().map(|x| x * x).sum::<f32>() / v.len() as f32).sqrt();
                // U(−k, k): std k/√3.
                assert!((std - k / 3f32.sqrt()).abs() < 0.1 * k, "std {std}");
            }
        }
    }
    let mut v = serde_json::to_value(&c).unwrap();
    v.as_object_mut().unwrap().remove("gru_torch_init");
    let old: FaceDiffuserConfig = serde_json::from_value(v).unwrap();
    assert!(!old.gru_torch_init);
}
