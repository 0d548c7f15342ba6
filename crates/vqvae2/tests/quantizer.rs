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
