//! Quantizer sampling and usage statistics.

use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::quantizer::{codebook_from, usage};

#[test]
fn sampling_is_seeded_and_follows_the_softmax_of_plain_distances() {
    let device = Device::flex();
    // Codes at 0, 1 and 3 on a line; z at 0.
    let q = codebook_from(vec![0.0, 1.0, 3.0], 3, 1, &device);
    let z = Tensor::<2>::from_data(TensorData::new(vec![0.0f32; 4000], [4000, 1]), &device);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let a = q.sample(z.clone(), 1.0, &mut rng);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    assert_eq!(
        a,
        q.sample(z.clone(), 1.0, &mut rng),
        "same seed, same codes"
    );
    // p ∝ exp(−d / τ) with d = 0, 1, 3 (not squared: 0, 1, 9).
    let w: Vec<f64> = [0.0f64, 1.0, 3.0].iter().map(|d| (-d).exp()).collect();
    let s: f64 = w.iter().sum();
    for (k, wk) in w.iter().enumerate() {
        let freq = a.iter().filter(|&&i| i == k).count() as f64 / a.len() as f64;
        assert!(
            (freq - wk / s).abs() < 0.03,
            "code {k}: {freq} vs {}",
            wk / s
        );
    }
    // A tiny temperature gives the nearest code.
    let z = Tensor::<2>::from_data(TensorData::new(vec![0.9f32, 2.6, -1.0], [3, 1]), &device);
    let nearest: Vec<i64> = q
        .nearest(z.clone())
        .into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .unwrap();
    let sampled = q.sample(z, 1e-4, &mut rng);
    assert_eq!(
        sampled.iter().map(|&i| i as i64).collect::<Vec<_>>(),
        nearest
    );
    assert_eq!(nearest, vec![1, 2, 0]);
}

#[test]
fn usage_statistics() {
    let u = usage(&[0, 0, 1, 1], 4);
    assert!((u.perplexity - 2.0).abs() < 1e-12);
    assert!((u.dead_share - 0.5).abs() < 1e-12);
    let u = usage(&[3; 10], 8);
    assert!((u.perplexity - 1.0).abs() < 1e-12 && (u.dead_share - 7.0 / 8.0).abs() < 1e-12);
}

#[test]
fn backends_are_chosen_by_name() {
    assert!(vqvae2::device_from_name("flex").is_ok());
    let e = vqvae2::device_from_name("tpu").unwrap_err();
    assert!(e.contains("flex or wgpu"), "{e}");
    #[cfg(not(feature = "wgpu"))]
    assert!(
        vqvae2::device_from_name("wgpu")
            .unwrap_err()
            .contains("features")
    );
}

#[test]
fn dead_codes_move_onto_latents_and_keep_their_parameter_id() {
    use rand::SeedableRng;
    let device = Device::flex();
    let mut q = vqvae2::quantizer::codebook_from((0..8).map(|v| v as f32).collect(), 4, 2, &device);
    let id = q.codebook.id;
    let candidates = vec![100.0, 101.0, 200.0, 201.0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let moved = q.reset_dead(&[1, 0, 2, 0], &candidates, &mut rng);
    assert_eq!(moved, 2);
    assert_eq!(q.codebook.id, id, "optimiser state stays attached");
    let v: Vec<f32> = q
        .codebook
        .val()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(&v[0..2], &[0.0, 1.0], "used codes stay");
    assert_eq!(&v[4..6], &[4.0, 5.0]);
    for code in [1usize, 3] {
        let row = &v[code * 2..code * 2 + 2];
        assert!(
            row == [100.0, 101.0] || row == [200.0, 201.0],
            "code {code} = {row:?}"
        );
    }
    assert_eq!(q.reset_dead(&[1, 1, 1, 1], &candidates, &mut rng), 0);
    assert_eq!(
        q.reset_dead(&[0, 0, 0, 0], &[], &mut rng),
        0,
        "no candidates, nothing moves"
    );
}
