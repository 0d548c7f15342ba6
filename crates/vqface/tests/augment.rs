//! Training augmentation on the shipped corpus: a stretched, shifted item is the clip's own
//! frames interpolated at the drawn positions, and its speech is resampled at the same
//! positions (so lips and audio stay aligned); off, a batch is the clip's frames exactly.

use std::path::Path;

use burn::tensor::Device;
use corpus::FRAME_DIM;
use corpus::batch::{Augment, resample};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqface::dataset::Prepared;
use vqface::run::{RunConfig, train_configs};
use vqvae2::train::{Stage1Data, Stage2Data};
use vqvae2::{Stage1Config, Stage2Config};

fn config(augment: Augment) -> RunConfig {
    let (train1, train2) = train_configs(vqvae2::Preset::Tiny);
    RunConfig {
        corpus: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_talking_corpus"),
        synthetic: true,
        preset: vqvae2::Preset::Tiny,
        split: corpus::SplitKind::Sentence,
        split_seed: 42,
        max_clips: Some(40),
        speech: vqface::encoders::SpeechKind::Logmel,
        speech_weights: None,
        text: vqface::encoders::TextKind::Hashed,
        text_weights: None,
        text_seed: 0,
        text_variants: 1,
        backend: vqvae2::Backend::Flex,
        window: 256,
        subjects: Vec::new(),
        stage1: Stage1Config::preset(vqvae2::Preset::Tiny),
        stage2: Stage2Config::preset(vqvae2::Preset::Tiny),
        train1,
        train2,
        augment1: augment,
        augment2: augment,
        pauses: Default::default(),
        degrade: Default::default(),
        flame: None,
        lips: None,
    }
}

fn host(t: burn::tensor::Tensor<3>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// The prepared subset with "speech" features that are the face frames themselves, so that
/// alignment can be read off exactly.
fn prepared(augment: Augment, device: &Device) -> Prepared {
    let dir = tempfile::tempdir().unwrap();
    let mut data = Prepared::load(&config(augment), dir.path(), device, false, true).unwrap();
    data.speech = data.faces.clone();
    data.speech_dim = FRAME_DIM;
    data
}

#[test]
fn augmented_items_are_the_clip_resampled_with_speech_at_the_same_positions() {
    let device = Device::flex();
    let aug = Augment {
        stretch: 0.2,
        shift: 6,
    };
    let data = prepared(aug, &device);
    let items: Vec<usize> = (0..data.split.train.len().min(8)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut replay = rng.clone();
    let b = Stage2Data::train_batch(&data, &items, &mut rng, &device);
    let [n, tp, _] = b.stage1.face.dims();
    assert_eq!(n, items.len());
    let face = host(b.stage1.face);
    let speech = host(b.speech);
    assert_eq!(face, speech, "speech must follow the faces' positions");
    let mut changed = 0;
    for (k, &i) in items.iter().enumerate() {
        let c = data.split.train[i];
        let p = aug.positions(data.frames[c], data.window, &mut replay);
        assert_eq!(b.stage1.lengths[k], p.len());
        let want = resample(&data.faces[c], FRAME_DIM, &p);
        let got = &face[k * tp * FRAME_DIM..][..p.len() * FRAME_DIM];
        assert_eq!(got, &want[..]);
        // Padding stays zero.
        assert!(
            face[k * tp * FRAME_DIM..(k + 1) * tp * FRAME_DIM][p.len() * FRAME_DIM..]
                .iter()
                .all(|&v| v == 0.0)
        );
        changed += usize::from(p.len() != data.frames[c] || p[0] != 0.0);
    }
    assert!(changed >= items.len() / 2, "only {changed} items augmented");
}

/// With pauses, a stage-2 item that takes its clip's paused copy is that copy: the face held at
/// the clip's first frame for `lead` frames and at its last for `trail`, the copy's own speech
/// at the same positions; stage 1's items never take one, and none is drawn when pauses are off.
#[test]
fn paused_items_are_the_clip_held_at_its_ends_with_the_copy_s_speech() {
    use corpus::pauses::{Pauses, pad_face};
    let device = Device::flex();
    let mut data = prepared(Augment::default(), &device);
    let items: Vec<usize> = (0..data.split.train.len().min(8)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let plain = Stage2Data::train_batch(&data, &items, &mut rng.clone(), &device);
    data.pauses = Pauses {
        share: 1.0,
        ..Pauses::default()
    };
    data.paused = vec![None; data.frames.len()];
    for (k, &c) in data.split.train.clone().iter().enumerate() {
        let (lead, trail) = (k % 5, 2 * k % 7);
        // "Speech" = the padded face, so alignment can be read off.
        let speech = pad_face(&data.faces[c], lead, trail);
        data.paused[c] = Some(vqface::dataset::Paused {
            lead,
            trail,
            speech,
        });
    }
    let b = Stage2Data::train_batch(&data, &items, &mut rng, &device);
    let tp = b.stage1.face.dims()[1];
    let (face, speech) = (host(b.stage1.face), host(b.speech));
    assert_eq!(face, speech, "speech must follow the faces' positions");
    for (k, &i) in items.iter().enumerate() {
        let c = data.split.train[i];
        let p = data.paused[c].as_ref().unwrap();
        let t = data.frames[c];
        assert_eq!(b.stage1.lengths[k], p.lead + t + p.trail);
        let item = &face[k * tp * FRAME_DIM..];
        for f in 0..p.lead {
            assert_eq!(
                &item[f * FRAME_DIM..][..FRAME_DIM],
                &data.faces[c][..FRAME_DIM]
            );
        }
        assert_eq!(
            &item[p.lead * FRAME_DIM..][..t * FRAME_DIM],
            &data.faces[c][..]
        );
        let last = &data.faces[c][(t - 1) * FRAME_DIM..];
        for f in p.lead + t..p.lead + t + p.trail {
            assert_eq!(&item[f * FRAME_DIM..][..FRAME_DIM], last);
        }
    }
    // Stage 1 never takes a paused copy, and draws as without pauses.
    let s1 = Stage1Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(3), &device);
    assert_eq!(host(s1.face), host(plain.stage1.face));
    // Off: the same items and draws as before pauses existed.
    data.pauses.share = 0.0;
    let off = Stage2Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(3), &device);
    assert_eq!(host(off.speech), host(plain.speech));
}

/// With degraded copies, a stage-2 item that takes one has its clip's face and one of the
/// clip's copies' speech at the same positions; none are drawn in stage 1 or when off; a
/// paused item is never also degraded.
#[test]
fn degraded_items_take_one_of_their_clip_s_copies_at_the_clip_s_positions() {
    use corpus::degrade::Degrade;
    let device = Device::flex();
    let mut data = prepared(Augment::default(), &device);
    let items: Vec<usize> = (0..data.split.train.len().min(12)).collect();
    let plain = Stage2Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(4), &device);
    data.degrade = Degrade {
        share: 1.0,
        ..Degrade::default()
    };
    data.degraded = vec![Vec::new(); data.frames.len()];
    for &c in &data.split.train.clone() {
        // Copy k's "speech" is the face plus 1000 (k + 1): which copy was taken can be read off.
        let copy = |k: usize| {
            data.faces[c]
                .iter()
                .map(|x| x + 1000.0 * (k + 1) as f32)
                .collect()
        };
        data.degraded[c] = vec![copy(0), copy(1)];
    }
    let b = Stage2Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(4), &device);
    let tp = b.stage1.face.dims()[1];
    let (face, speech) = (host(b.stage1.face), host(b.speech));
    let mut taken = [0; 2];
    for (k, &i) in items.iter().enumerate() {
        let n = data.frames[data.split.train[i]] * FRAME_DIM;
        let (f, s) = (
            &face[k * tp * FRAME_DIM..][..n],
            &speech[k * tp * FRAME_DIM..][..n],
        );
        let offset = s[0] - f[0];
        let which = (offset / 1000.0).round() as usize - 1;
        taken[which] += 1;
        assert!(f.iter().zip(s).all(|(a, b)| (b - a - offset).abs() < 1e-3));
    }
    assert!(taken[0] > 0 && taken[1] > 0, "both copies drawn: {taken:?}");
    assert_eq!(b.stage1.lengths, plain.stage1.lengths);
    let s1 = Stage1Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(4), &device);
    assert_eq!(host(s1.face), host(plain.stage1.face));
    data.degrade.share = 0.0;
    let off = Stage2Data::train_batch(&data, &items, &mut ChaCha8Rng::seed_from_u64(4), &device);
    assert_eq!(host(off.speech), host(plain.speech));
}

#[test]
fn without_augmentation_a_training_item_is_its_clip_exactly() {
    let device = Device::flex();
    let data = prepared(Augment::default(), &device);
    let items: Vec<usize> = (0..data.split.train.len().min(6)).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let b = Stage1Data::train_batch(&data, &items, &mut rng, &device);
    let tp = b.face.dims()[1];
    let face = host(b.face);
    for (k, &i) in items.iter().enumerate() {
        let c = data.split.train[i];
        assert_eq!(b.lengths[k], data.frames[c]);
        assert_eq!(
            &face[k * tp * FRAME_DIM..][..data.frames[c] * FRAME_DIM],
            &data.faces[c][..]
        );
    }
}

#[test]
fn an_out_of_range_stretch_is_refused_naming_the_stage() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(Augment::default());
    cfg.augment2.stretch = 0.9;
    let e = Prepared::load(&cfg, dir.path(), &device, false, true)
        .err()
        .expect("a stretch of 0.9 must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains("stage 2") && msg.contains("stretch 0.9"),
        "{msg}"
    );
}

#[test]
fn a_run_file_with_out_of_range_settings_is_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    // The default configuration with `edit` applied, written as run.json: the read's error.
    let refusal = |edit: &dyn Fn(&mut RunConfig)| {
        let mut cfg = config(Augment::default());
        edit(&mut cfg);
        std::fs::write(&path, serde_json::to_string(&cfg).unwrap()).unwrap();
        RunConfig::read(&path).unwrap_err().to_string()
    };
    let msg = refusal(&|c| c.augment1.stretch = 0.7);
    assert!(
        msg.contains("run.json") && msg.contains("stage 1") && msg.contains("stretch 0.7"),
        "{msg}"
    );
    let msg = refusal(&|c| c.stage2.guidance = 2.0);
    assert!(
        msg.contains("run.json") && msg.contains("text_dropout"),
        "{msg}"
    );
    let msg = refusal(&|c| c.train2.cooldown = 1.5);
    assert!(
        msg.contains("run.json") && msg.contains("train2.cooldown") && msg.contains("1.5"),
        "{msg}"
    );
    let msg = refusal(&|c| c.pauses.share = -0.1);
    assert!(
        msg.contains("run.json") && msg.contains("pauses.share -0.1"),
        "{msg}"
    );
    let msg = refusal(&|c| c.degrade.copies = 9);
    assert!(
        msg.contains("run.json") && msg.contains("degrade.copies 9"),
        "{msg}"
    );
    // In range, it reads back as written; a run.json written before pauses and degraded
    // copies existed reads with them off.
    let mut old = serde_json::to_value(config(Augment::default())).unwrap();
    old.as_object_mut().unwrap().remove("pauses");
    old.as_object_mut().unwrap().remove("degrade");
    std::fs::write(&path, old.to_string()).unwrap();
    let read = RunConfig::read(&path).unwrap();
    assert!(read.pauses.is_off() && read.degrade.is_off());
    let cfg = config(Augment {
        stretch: 0.15,
        shift: 7,
    });
    std::fs::write(&path, serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(RunConfig::read(&path).unwrap(), cfg);
}
