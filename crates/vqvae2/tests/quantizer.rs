//! Quantizer sampling and usage statistics.

use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::quantizer::{codebook_from, usage};

mod common;
use common::{host, host_codes};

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
    let nearest = host_codes(q.nearest(z.clone()));
    assert_eq!(q.sample(z, 1e-4, &mut rng), nearest);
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
    use vqvae2::Backend;
    assert_eq!("flex".parse::<Backend>(), Ok(Backend::Flex));
    assert_eq!("cpu".parse::<Backend>(), Ok(Backend::Flex));
    assert!(Backend::Flex.device().is_ok());
    let e = "tpu".parse::<Backend>().unwrap_err();
    assert!(e.contains("flex or wgpu"), "{e}");
    #[cfg(not(feature = "wgpu"))]
    assert!(Backend::Wgpu.device().unwrap_err().contains("features"));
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
    let v = host(q.codebook.val());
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

/// An EMA quantizer with given codes (one dimension each) and counts.
fn ema_quantizer(codes: &[f32], counts: &[f32], device: &Device) -> vqvae2::quantizer::Quantizer {
    use burn::module::Param;
    let k = codes.len();
    let mut q = vqvae2::quantizer::Quantizer::new_ema(k, 1, device);
    q.codebook = Param::from_tensor(Tensor::from_data(
        TensorData::new(codes.to_vec(), [k, 1]),
        device,
    ));
    let sums: Vec<f32> = codes.iter().zip(counts).map(|(c, n)| c * n).collect();
    q.ema = Some(vqvae2::quantizer::Ema {
        count: Param::from_tensor(Tensor::from_data(
            TensorData::new(counts.to_vec(), [k]),
            device,
        )),
        sum: Param::from_tensor(Tensor::from_data(TensorData::new(sums, [k, 1]), device)),
    });
    q
}

#[test]
fn ema_update_follows_the_vq_vae_2_formula() {
    let device = Device::flex();
    // Codes 0 and 10 with one frame each; rows 2, 4 → code 0 and 12 → code 1; γ = 0.5:
    // count = [1.5, 1], sum = [3, 11] → codes [2, 11] (Laplace smoothing moves them < 1e-4).
    let mut q = ema_quantizer(&[0.0, 10.0], &[1.0, 1.0], &device);
    let id = q.codebook.id;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let step = q.ema_update(&[2.0, 4.0, 12.0], &[0, 0, 1], 0.5, 0.0, &mut rng);
    assert_eq!(step.restarted, 0);
    assert_eq!(q.codebook.id, id, "the parameter keeps its id");
    let c = host(q.codebook.val());
    assert!(
        (c[0] - 2.0).abs() < 1e-4 && (c[1] - 11.0).abs() < 1e-4,
        "{c:?}"
    );
    let n = host(q.ema.as_ref().unwrap().count.val());
    assert!(
        (n[0] - 1.5).abs() < 1e-6 && (n[1] - 1.0).abs() < 1e-6,
        "{n:?}"
    );
}

#[test]
fn ema_restarts_a_code_that_falls_below_its_share() {
    let device = Device::flex();
    // Code 1 is never chosen: its count decays 0.5 per step while code 0 takes 4 rows a
    // step. With restart share 0.2 it must be moved onto one of the batch's rows.
    let mut q = ema_quantizer(&[0.0, 50.0], &[1.0, 1.0], &device);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let rows = [1.0, 2.0, 3.0, 4.0];
    let mut restarted = 0;
    for _ in 0..6 {
        restarted += q
            .ema_update(&rows, &[0, 0, 0, 0], 0.5, 0.2, &mut rng)
            .restarted;
    }
    assert!(restarted >= 1);
    let c = host(q.codebook.val());
    assert!(
        rows.contains(&c[1]) || (c[1] - 2.5).abs() < 1.6,
        "code 1 = {}",
        c[1]
    );
    assert!(c[1] < 10.0, "code 1 left its dead position: {c:?}");
}

#[test]
fn kmeans_finds_separated_clusters() {
    let device = Device::flex();
    let mut rows = Vec::new();
    for centre in [-10.0f32, 0.0, 10.0] {
        for k in 0..20 {
            rows.push(centre + (k as f32 - 9.5) * 0.01);
            rows.push(2.0 * centre);
        }
    }
    let mut q = vqvae2::quantizer::Quantizer::new(3, 2, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let err = q.kmeans_init(&rows, 20.0, 10, &mut rng);
    let mut c: Vec<(f32, f32)> = host(q.codebook.val())
        .chunks(2)
        .map(|r| (r[0], r[1]))
        .collect();
    c.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (got, want) in c.iter().zip([-10.0f32, 0.0, 10.0]) {
        assert!(
            (got.0 - want).abs() < 1e-3 && (got.1 - 2.0 * want).abs() < 1e-3,
            "{c:?}"
        );
    }
    // Within-cluster spread: x offsets 0.01·(k − 9.5), k < 20, variance 1e-4·(20² − 1)/12,
    // none in y: per-dimension mean squared distance 1.6625e-3.
    assert!((err - 1.6625e-3).abs() < 1e-6, "{err}");
}

#[test]
fn normalised_lookup_has_distances_on_a_fixed_scale() {
    let device = Device::flex();
    let q = vqvae2::quantizer::Quantizer::build(8, 6, Some(3), false, &device);
    assert!(q.is_normalised());
    // Latents of very different sizes: plain distances to unit codes stay within [0, 2].
    let z = Tensor::<2>::random(
        [32, 6],
        burn::tensor::Distribution::Normal(0.0, 100.0),
        &device,
    );
    let d = host(q.squared_distances(z.clone()));
    assert!(
        d.iter().all(|&x| (-1e-4..=4.0 + 1e-4).contains(&x)),
        "{d:?}"
    );
    // Quantizing gives a d-wide latent equal to the projected-back nearest code.
    let z3 = z.reshape([1, 32, 6]);
    let valid = Tensor::<3>::ones([1, 32, 1], &device);
    let out = q.forward(z3, &valid, 0.25);
    assert_eq!(out.q.dims(), [1, 32, 6]);
    assert_eq!(out.z_code.dims(), [1, 32, 3]);
    let idx = out.indices.clone().reshape([32]);
    let expected = host(q.lookup(idx));
    let got = host(out.q);
    for (a, b) in got.iter().zip(&expected) {
        assert!((a - b).abs() < 1e-4);
    }
}

#[test]
fn ema_statistics_travel_in_a_checkpoint() {
    let device = Device::flex();
    let mut q = ema_quantizer(&[0.0, 10.0], &[1.0, 1.0], &device);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    q.ema_update(&[2.0, 4.0, 12.0], &[0, 0, 1], 0.5, 0.0, &mut rng);
    let bytes = vqvae2::train::model_bytes(&q).unwrap();
    let mut fresh = vqvae2::quantizer::Quantizer::new_ema(2, 1, &device);
    vqvae2::train::load_model_bytes(&mut fresh, bytes).unwrap();
    assert_eq!(host(fresh.codebook.val()), host(q.codebook.val()));
    assert_eq!(
        host(fresh.ema.as_ref().unwrap().count.val()),
        host(q.ema.as_ref().unwrap().count.val())
    );
    assert_eq!(
        host(fresh.ema.as_ref().unwrap().sum.val()),
        host(q.ema.as_ref().unwrap().sum.val())
    );
}

/// The fused host search finds the nearest code by exact (f64) distances on random data,
/// including a tail block shorter than its 256 rows, duplicate codes (first index wins) and
/// the quantizer's own path on flex (`nearest`, the tensor arg-min of `squared_distances`).
#[test]
fn host_nearest_code_search_is_the_exact_arg_min() {
    // 64 codes fill whole panels of 16 and 32; 37 and 12 leave a padded panel; the row counts
    // end in short tiles (of 6- and 12-row kernels) and 40 rows are a single short block.
    for (n, k, d) in [
        (1000usize, 64usize, 24usize),
        (515, 37, 16),
        (200, 12, 7),
        (40, 70, 5),
    ] {
        host_search_case(n, k, d);
    }
    // Ties everywhere: the first code wins; NaN never wins over a number.
    let d = 4;
    let c = vec![0.5f32; 20 * d];
    assert_eq!(vqvae2::quantizer::nearest_host(&[0.1; 4], &c, d), vec![0]);
    let mut c: Vec<f32> = (0..20 * d).map(|i| (i / d) as f32).collect();
    c[..d].fill(f32::NAN);
    for (name, search) in vqvae2::nearest::searches() {
        assert_eq!(search(&[0.1; 4], &[0.5f32; 80], d), vec![0], "{name}: ties");
        assert_eq!(search(&[0.0; 4], &c, d), vec![1], "{name}: NaN");
    }
    assert_eq!(vqvae2::quantizer::nearest_host(&[0.0; 4], &c, d), vec![1]);
}

fn host_search_case(n: usize, k: usize, d: usize) {
    use burn::tensor::Distribution;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    use rand::Rng;
    let z: Vec<f32> = (0..n * d).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let mut c: Vec<f32> = (0..k * d).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    // Code 9 duplicates code 3: never chosen.
    let dup: Vec<f32> = c[3 * d..4 * d].to_vec();
    c[9 * d..10 * d].copy_from_slice(&dup);
    let got = vqvae2::quantizer::nearest_host(&z, &c, d);
    // Every search this CPU runs (the hand-written kernels and the gemm form of CPUs without
    // them) agrees row for row wherever the nearest code is clear.
    let others: Vec<_> = vqvae2::nearest::searches()
        .into_iter()
        .map(|(name, search)| (name, search(&z, &c, d)))
        .collect();
    let mut checked = 0;
    for (i, &g) in got.iter().enumerate() {
        let dist: Vec<f64> = (0..k)
            .map(|j| {
                (0..d)
                    .map(|p| (z[i * d + p] as f64 - c[j * d + p] as f64).powi(2))
                    .sum()
            })
            .collect();
        let best = (0..k).fold(0, |b, j| if dist[j] < dist[b] { j } else { b });
        let mut sorted = dist.clone();
        sorted.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_ne!(g, 9, "row {i}: a duplicate code's second copy");
        // Rows whose two nearest codes are within float rounding may go either way.
        if sorted[1] - sorted[0] > 1e-4 {
            assert_eq!(g, best, "row {i}");
            for (name, other) in &others {
                assert_eq!(other[i], best, "row {i}, {name}");
            }
            checked += 1;
        }
    }
    assert!(
        checked * 100 > n * 85,
        "only {checked} of {n} rows had a clear nearest code"
    );
    // The quantizer's path on flex agrees with the tensor arg-min of its distances.
    let device = Device::flex();
    let q = codebook_from(c.clone(), k, d, &device);
    let zt = Tensor::<2>::random([300, d], Distribution::Normal(0.0, 1.0), &device);
    let fast = q
        .nearest(zt.clone())
        .into_data()
        .convert::<i64>()
        .try_to_vec::<i64>()
        .unwrap();
    let reference = q
        .squared_distances(zt)
        .argmin(1)
        .into_data()
        .convert::<i64>()
        .try_to_vec::<i64>()
        .unwrap();
    let same = fast.iter().zip(&reference).filter(|(a, b)| a == b).count();
    assert!(same >= 298, "{same} of 300 agree");
}
