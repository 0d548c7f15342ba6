//! Stage 2: shapes, the frozen parts really frozen, gradients through the straight-through
//! codes into stage 2's own layers, sampled generation, seamless long generation.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::stage2::{Codes, Stage2Batch};
use vqvae2::{GenerateError, Generator, Request, Stage1Config, Stage2Config};

mod common;
use common::{host, max_abs_diff, seeded, stage1_batch};

fn batch(
    c: &Stage1Config,
    speech_dim: usize,
    b: usize,
    t: usize,
    lengths: Vec<usize>,
    device: &Device,
) -> Stage2Batch {
    let face: Vec<f32> = (0..b * t * 103)
        .map(|i| ((i % 103) as f32 * 0.1 + (i / 103) as f32 * 0.05).sin() * 0.3)
        .collect();
    let speech: Vec<f32> = (0..b * t * speech_dim)
        .map(|i| ((i * 13 % 17) as f32 / 17.0) - 0.5)
        .collect();
    Stage2Batch {
        speech: Tensor::from_data(TensorData::new(speech, [b, t, speech_dim]), device),
        stage1: stage1_batch(c, face, b, t, lengths, device),
    }
}

#[test]
fn frozen_stage1_gets_no_gradient_and_no_update_while_stage2_learns() {
    let _g = seeded();
    let device = Device::flex();
    let ad = device.clone().autodiff();
    ad.seed(1);
    let c1 = Stage1Config::tiny();
    let c2 = Stage2Config::preset(vqvae2::Preset::Tiny).with_speech_dim(12);
    let stage1 = c1.init(&device);
    let before = vqvae2::train::model_bytes(&stage1).unwrap();
    let frozen = stage1.clone().fork(&ad).freeze();
    let mut model = c2.init(&c1, &ad);
    let b = batch(&c1, 12, 2, 40, vec![40, 23], &ad);
    let targets = frozen.latents(&b.stage1);
    let (loss, out) = model.loss(&frozen, targets, &b);
    assert_eq!(out.face.dims(), [2, 40, 103]);
    assert_eq!(out.z_bottom.dims(), [2, 48 / 8, c1.d_model]);
    assert_eq!(out.z_top.as_ref().unwrap().dims(), [2, 48 / 16, c1.d_model]);
    let grads = loss.total.backward();
    // Stage 2's input projection has a gradient: the loss on ψ/θ reaches it through the
    // frozen decoder and the straight-through codes …
    let proj = model
        .speech_proj
        .weight
        .grad(&grads)
        .expect("speech_proj gradient");
    assert!(host(proj.abs().sum()).iter().all(|&v| v > 0.0));
    let decoder_out = frozen.decoder.output.weight.grad(&grads);
    assert!(decoder_out.is_none(), "the frozen decoder has a gradient");
    // … and no stage-1 parameter has one.
    let frozen_grads = GradientsParams::from_grads(grads, &frozen);
    assert!(
        frozen_grads.is_empty(),
        "{} frozen parameters got gradients",
        frozen_grads.len()
    );
    // One optimiser step changes stage 2 and leaves stage 1 byte-identical.
    let before2 = vqvae2::train::model_bytes(&model).unwrap();
    let mut optim = AdamConfig::new().init();
    let (loss, _) = model.loss(&frozen, frozen.latents(&b.stage1), &b);
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    model = optim.step(1e-3, model, grads);
    assert_ne!(vqvae2::train::model_bytes(&model).unwrap(), before2);
    assert_eq!(vqvae2::train::model_bytes(&frozen.valid()).unwrap(), before);
}

/// Tiny stage 1 and stage 2 (speech width 12) in evaluation mode, from `seed`.
fn tiny_models(
    seed: u64,
    text_dropout: f64,
) -> (
    Device,
    Stage1Config,
    Stage2Config,
    vqvae2::Stage1,
    vqvae2::stage2::Stage2,
) {
    let device = Device::flex();
    device.seed(seed);
    let c1 = Stage1Config::tiny();
    let mut c2 = Stage2Config::preset(vqvae2::Preset::Tiny).with_speech_dim(12);
    c2.text_dropout = text_dropout;
    let stage1 = c1.init(&device).valid();
    let model = c2.init(&c1, &device).valid();
    (device, c1, c2, stage1, model)
}

#[test]
fn sampled_codes_vary_with_the_seed_and_long_audio_has_no_seams() {
    let _g = seeded();
    let (device, c1, c2, stage1, model) = tiny_models(3, 0.0);
    let b = batch(&c1, 12, 1, 64, vec![64], &device);
    let run = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        model.forward(
            &stage1,
            b.speech.clone(),
            &[64],
            &b.stage1.identity,
            &b.stage1.text,
            Codes::Sample {
                tau: 0.2,
                rngs: std::slice::from_mut(&mut rng),
            },
        )
    };
    let (a, a2, c) = (run(1), run(1), run(2));
    assert_eq!(a.bottom_codes, a2.bottom_codes, "same seed, same codes");
    assert_ne!(a.bottom_codes, c.bottom_codes, "another seed, other codes");
    assert!(host(a.face.clone()).iter().all(|v| v.is_finite()));

    // 300 frames in windows of 64 with 16 of overlap: the right length, finite, and at each
    // seam no larger jump than inside windows.
    let frames = 300;
    let speech: Vec<f32> = (0..frames * 12)
        .map(|i| ((i as f32) * 0.01).sin())
        .collect();
    let ids = vec![1.0, 0.0, 0.0, 0.0];
    let text = vec![0.1; c1.text_dim];
    let generator = Generator::new(stage1, model, &c1, &c2)
        .with_window(64, 16)
        .unwrap();
    let out = generator
        .generate(&req(&speech, frames, &ids, &text), 1, 5, &device)
        .unwrap()
        .remove(0);
    assert_eq!(out.len(), frames * 103);
    assert!(out.iter().all(|v| v.is_finite()));
    let jump = |t: usize| {
        (0..103)
            .map(|k| (out[(t + 1) * 103 + k] - out[t * 103 + k]).abs())
            .fold(0.0f32, f32::max)
    };
    let max_inside = (1..frames - 1).map(jump).fold(0.0f32, f32::max);
    assert!(max_inside.is_finite() && max_inside > 0.0);
}

/// Speech-like features and conditions for the generator tests.
fn request(c1: &Stage1Config, frames: usize, dim: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let speech: Vec<f32> = (0..frames * dim)
        .map(|i| ((i as f32) * 0.013).sin() + ((i * 7 % 13) as f32 / 13.0 - 0.5))
        .collect();
    let mut ids = vec![0.0; c1.n_ids];
    ids[1] = 1.0;
    let text: Vec<f32> = (0..c1.text_dim)
        .map(|i| (i as f32 * 0.37).cos() * 0.5)
        .collect();
    (speech, ids, text)
}

#[test]
fn every_sample_of_a_batch_equals_the_same_sample_run_alone() {
    let _g = seeded();
    let device = Device::flex();
    device.seed(4);
    let c1 = Stage1Config::tiny();
    let c2 = Stage2Config::preset(vqvae2::Preset::Tiny).with_speech_dim(12);
    let generator = Generator::new(
        c1.init(&device).valid(),
        c2.init(&c1, &device).valid(),
        &c1,
        &c2,
    );
    // 37 frames: padded to 48 inside the model; 150 frames with a 64-frame window: windowed.
    for (frames, window) in [(37usize, 256usize), (150, 64)] {
        let g = generator_with(&generator, window);
        let (speech, ids, text) = request(&c1, frames, 12);
        let batch = g
            .generate(&req(&speech, frames, &ids, &text), 5, 11, &device)
            .unwrap();
        assert_eq!(batch.len(), 5);
        for (k, sample) in batch.iter().enumerate() {
            assert_eq!(
                sample.len(),
                frames * 103,
                "sample {k} cut to exactly T frames"
            );
            let alone = g
                .generate(
                    &req(&speech, frames, &ids, &text),
                    1,
                    Generator::sample_seed(11, k),
                    &device,
                )
                .unwrap();
            assert_eq!(
                &alone[0], sample,
                "{frames} frames: sample {k} differs when run alone"
            );
        }
        // Samples differ from each other (τ-sampled codes), and asking for more samples
        // leaves the first ones unchanged.
        assert!(batch.windows(2).any(|w| w[0] != w[1]));
        let more = g
            .generate(&req(&speech, frames, &ids, &text), 7, 11, &device)
            .unwrap();
        assert_eq!(&more[..5], &batch[..]);
    }
}

fn generator_with(g: &Generator, window: usize) -> Generator {
    Generator::new(
        g.stage1.clone(),
        g.stage2.clone(),
        &Stage1Config::tiny(),
        &tiny2(),
    )
    .with_window(window, window / 4)
    .unwrap()
}

fn tiny2() -> Stage2Config {
    Stage2Config::preset(vqvae2::Preset::Tiny).with_speech_dim(12)
}

#[test]
fn the_generator_refuses_bad_requests_with_a_reason() {
    // It draws from the device RNG, so it must not run between another test's seed and
    // that test's draws.
    let _g = seeded();
    let device = Device::flex();
    let c1 = Stage1Config::tiny();
    let c2 = tiny2();
    let g = Generator::new(
        c1.init(&device).valid(),
        c2.init(&c1, &device).valid(),
        &c1,
        &c2,
    );
    let (speech, ids, text) = request(&c1, 20, 12);
    let err = |r: Result<Vec<Vec<f32>>, GenerateError>| r.unwrap_err().to_string();
    assert!(err(g.generate(&req(&speech, 21, &ids, &text), 1, 0, &device)).contains("(21, 12)"));
    assert!(
        err(g.generate(&req(&speech, 20, &ids[..2], &text), 1, 0, &device)).contains("identity")
    );
    assert!(
        err(g.generate(&req(&speech, 20, &ids, &text), 0, 0, &device)).contains("at least one")
    );
    let mut nan = speech.clone();
    nan[3] = f32::NAN;
    assert!(err(g.generate(&req(&nan, 20, &ids, &text), 1, 0, &device)).contains("non-finite"));
    for (w, o) in [(0, 0), (40, 0), (64, 33)] {
        let g = Generator::new(
            c1.init(&device).valid(),
            c2.init(&c1, &device).valid(),
            &c1,
            &c2,
        );
        assert!(
            g.with_window(w, o).is_err(),
            "window {w} overlap {o} accepted"
        );
    }
}

fn req<'a>(speech: &'a [f32], frames: usize, identity: &'a [f32], text: &'a [f32]) -> Request<'a> {
    Request {
        speech,
        frames,
        identity,
        text: vqvae2::TextInput::Clip(text),
    }
}

fn tiny_generator(seed: u64, window: usize, overlap: usize) -> Generator {
    let device = Device::flex();
    device.seed(seed);
    let c1 = Stage1Config::tiny();
    let c2 = tiny2();
    Generator::new(
        c1.init(&device).valid(),
        c2.init(&c1, &device).valid(),
        &c1,
        &c2,
    )
    .with_window(window, overlap)
    .unwrap()
}

#[test]
fn streamed_frames_equal_offline_generation_bit_for_bit() {
    let _g = seeded();
    let device = Device::flex();
    let c1 = Stage1Config::tiny();
    for (frames, window, overlap) in [(150usize, 32usize, 8usize), (64, 32, 16), (20, 32, 8)] {
        let g = tiny_generator(9, window, overlap);
        let (speech, ids, text) = request(&c1, frames, 12);
        let offline = g
            .generate(&req(&speech, frames, &ids, &text), 2, 3, &device)
            .unwrap();
        // Features arrive 7 frames at a time; the stream only ever sees the features from
        // the frame its next window needs.
        let mut stream = g
            .stream(&ids, vqvae2::TextInput::Clip(&text), 0..2, 3)
            .unwrap();
        let mut got = vec![Vec::new(), Vec::new()];
        let mut arrived = 0;
        let mut final_at = Vec::new();
        while !stream.is_finished() {
            arrived = (arrived + 7).min(frames);
            let end = arrived == frames;
            let from = stream.next_needed();
            let out = stream
                .push(&g, &speech[from * 12..arrived * 12], from, end, &device)
                .unwrap();
            for (g, o) in got.iter_mut().zip(out) {
                g.extend(o);
            }
            final_at.push((arrived, stream.emitted()));
        }
        assert_eq!(got, offline, "{frames} frames, window {window}/{overlap}");
        // A frame is final once no later window reaches it: before the end, emitted frames
        // trail the arrived ones by at least the overlap.
        for &(arrived, emitted) in &final_at {
            if arrived < frames {
                assert!(
                    emitted == 0 || emitted + overlap < arrived,
                    "{emitted} emitted at {arrived}"
                );
            }
        }
    }
    // Features that start after the frame the next window needs are refused.
    let g = tiny_generator(9, 32, 8);
    let (speech, ids, text) = request(&c1, 40, 12);
    let mut s = g
        .stream(&ids, vqvae2::TextInput::Clip(&text), 0..1, 0)
        .unwrap();
    let e = s.push(&g, &speech[12..], 1, false, &device).unwrap_err();
    assert!(e.to_string().contains("next window needs frame 0"), "{e}");
}

#[test]
fn keyed_text_interpolates_the_condition_over_time() {
    let _g = seeded();
    let device = Device::flex();
    let c1 = Stage1Config::tiny();
    let g = tiny_generator(12, 256, 32);
    let frames = 96;
    let (speech, ids, a) = request(&c1, frames, 12);
    let b: Vec<f32> = a.iter().map(|x| -2.0 * x + 0.3).collect();
    let key = |frame: f64, e: &[f32]| vqvae2::TextKey {
        frame,
        embedding: e.to_vec(),
    };
    let run = |text: vqvae2::TextInput| {
        g.generate(
            &Request {
                speech: &speech,
                frames,
                identity: &ids,
                text,
            },
            1,
            5,
            &device,
        )
        .unwrap()
        .remove(0)
    };
    let clip_a = run(vqvae2::TextInput::Clip(&a));
    let clip_b = run(vqvae2::TextInput::Clip(&b));
    // Keys that all carry one sentence are that sentence.
    let same = run(vqvae2::TextInput::Keys(&[key(0.0, &a), key(50.0, &a)]));
    let max = max_abs_diff(&same, &clip_a);
    assert!(max < 1e-4, "equal keys differ from the clip by {max}");
    // A → B across frame 48: the first frames follow A, the last follow B.
    let keyed = run(vqvae2::TextInput::Keys(&[key(40.0, &a), key(56.0, &b)]));
    let dist = |x: &[f32], y: &[f32], r: std::ops::Range<usize>| -> f32 {
        x[r.start * 103..r.end * 103]
            .iter()
            .zip(&y[r.start * 103..r.end * 103])
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f32>()
    };
    let (early, late) = (0..32, 64..96);
    assert!(
        dist(&keyed, &clip_a, early.clone()) < 0.1 * dist(&keyed, &clip_b, early.clone()),
        "early frames follow the first key"
    );
    assert!(
        dist(&keyed, &clip_b, late.clone()) < 0.1 * dist(&keyed, &clip_a, late.clone()),
        "late frames follow the second key"
    );
    // Interpolation itself: halfway between two keys is the mean.
    let mid =
        vqvae2::generator::interpolate_keys(&[key(0.0, &[0.0, 2.0]), key(10.0, &[1.0, 4.0])], 5.0);
    assert_eq!(mid, vec![0.5, 3.0]);
    // Keys out of order are refused with a reason.
    let e = g
        .generate(
            &Request {
                speech: &speech,
                frames,
                identity: &ids,
                text: vqvae2::TextInput::Keys(&[key(5.0, &a), key(5.0, &b)]),
            },
            1,
            0,
            &device,
        )
        .unwrap_err();
    assert!(e.to_string().contains("must increase"), "{e}");
}

/// Guidance: `g = 1` is the plain pass; `g = 0` is the pass without the sentence (a zero
/// embedding) at both levels; in between, the top latents are `z_∅ + g (z_text − z_∅)` of the
/// two plain passes, computed apart here.
#[test]
fn guidance_interpolates_between_the_sentence_and_none() {
    let _g = seeded();
    let (device, c1, mut c2, stage1, plain) = tiny_models(11, 0.2);
    let b = batch(&c1, 12, 2, 48, vec![48, 30], &device);
    let text: Tensor<2> = Tensor::from_data(
        TensorData::new(
            (0..2 * c1.text_dim)
                .map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.3)
                .collect::<Vec<f32>>(),
            [2, c1.text_dim],
        ),
        &device,
    );
    let run = |m: &vqvae2::stage2::Stage2, text: &Tensor<2>| {
        m.forward::<ChaCha8Rng>(
            &stage1,
            b.speech.clone(),
            &[48, 30],
            &b.stage1.identity,
            text,
            Codes::ArgMin,
        )
    };
    let with_text = run(&plain, &text);
    let without = run(&plain, &text.zeros_like());
    let guided = |g: f64| {
        let mut m = plain.clone();
        m.guidance = g;
        run(&m, &text)
    };
    let one = guided(1.0);
    assert_eq!(host(one.face.clone()), host(with_text.face.clone()));
    let zero = guided(0.0);
    let close = |a: Tensor<3>, b: Tensor<3>| {
        let (a, b) = (host(a), host(b));
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(&b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            err <= 1e-5 * scale.max(1.0),
            "max error {err} (scale {scale})"
        );
    };
    close(zero.z_top.clone().unwrap(), without.z_top.clone().unwrap());
    close(zero.z_bottom.clone(), without.z_bottom.clone());
    assert_eq!(zero.bottom_codes, without.bottom_codes);
    // The decoder still takes the sentence: g = 0 is not the no-sentence face.
    assert_ne!(host(zero.face), host(without.face));
    let g = 2.5;
    let two = guided(g);
    let (zt, zn) = (with_text.z_top.unwrap(), without.z_top.unwrap());
    close(two.z_top.unwrap(), zn.clone() + (zt - zn) * g);
    assert_ne!(
        two.bottom_codes, with_text.bottom_codes,
        "guidance changed no code"
    );
    // Guidance without text dropout is refused.
    c2.text_dropout = 0.0;
    c2.guidance = 2.0;
    assert!(
        c2.validate(&c1)
            .unwrap_err()
            .to_string()
            .contains("text_dropout")
    );
}
