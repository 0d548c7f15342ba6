//! The test-set numbers are exactly what the per-clip numbers add up to, and the sample
//! metrics react to a one-frame shift between samples as their definitions say.

use metrics::Evaluator;

/// Two vertices (both lips and upper face), template at the origin.
fn evaluator() -> Evaluator {
    Evaluator::new(vec![0.0; 6], vec![0, 1], vec![0, 1], 3).unwrap()
}

/// `(T, 2, 3)`: vertex 0 moves along x with `f(t)`, vertex 1 along y with `0.5 f(t)`.
fn track(f: impl Fn(usize) -> f32, t: usize) -> Vec<f32> {
    (0..t)
        .flat_map(|i| [f(i), 0.0, 0.0, 0.0, 0.5 * f(i), 0.0])
        .collect()
}

#[test]
fn aggregates_are_recomputed_from_per_clip_values() {
    let mut e = evaluator();
    let mut per_clip = Vec::new();
    for (k, t) in [7usize, 12, 30].into_iter().enumerate() {
        let gt = track(|i| (i as f32 * 0.4 + k as f32).sin() * 0.01, t);
        let samples: Vec<Vec<f32>> = (0..4)
            .map(|s| {
                track(
                    |i| (i as f32 * 0.4 + k as f32 + 0.1 * s as f32).sin() * 0.011,
                    t,
                )
            })
            .collect();
        let refs: Vec<&[f32]> = samples.iter().map(Vec::as_slice).collect();
        per_clip.push(e.add_clip(&gt, &refs).unwrap());
    }
    let r = e.finish().unwrap();
    let frames: usize = per_clip.iter().map(|c| c.frames).sum();
    assert_eq!((r.clips, r.frames, r.samples), (3, frames, 4));
    let by_frames = |f: &dyn Fn(&metrics::ClipMetrics) -> f64| {
        per_clip.iter().map(|c| f(c) * c.frames as f64).sum::<f64>() / frames as f64
    };
    let by_clip = |f: &dyn Fn(&metrics::ClipMetrics) -> f64| {
        per_clip.iter().map(f).sum::<f64>() / per_clip.len() as f64
    };
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs().max(1e-30),
            "{what}: {a} vs {b}"
        )
    };
    // Pooled over frames: MVE, LVE, MEE. Averaged over clips: CE, Diversity, sequence FDD.
    close(r.mve, by_frames(&|c| c.mve), "MVE");
    close(r.lve, by_frames(&|c| c.lve), "LVE");
    close(r.mee.unwrap(), by_frames(&|c| c.mee.unwrap()), "MEE");
    close(r.ce.unwrap(), by_clip(&|c| c.ce.unwrap()), "CE");
    close(
        r.diversity.unwrap(),
        by_clip(&|c| c.diversity.unwrap()),
        "Diversity",
    );
    close(
        r.fdd_sequence,
        by_clip(&|c| c.fdd_sequence),
        "FDD (sequence)",
    );
}

#[test]
fn a_one_frame_shift_between_samples_moves_diversity_ce_and_mee_as_defined() {
    let e = evaluator();
    let t = 40;
    let f = |i: usize| (i as f32 * 0.3).sin() * 0.01;
    let gt = track(f, t);
    let same = track(f, t);
    let shifted = track(|i| f(i.saturating_sub(1)), t);
    // Identical samples: no diversity, CE = the clip's LVE = 0 here.
    let c = e.clip(0, &gt, &[&same, &same]).unwrap();
    assert_eq!(c.diversity.unwrap(), 0.0);
    assert_eq!(c.ce.unwrap(), 0.0);
    // One sample one frame late: computed here from the definitions, in f64.
    let c = e.clip(0, &gt, &[&same, &shifted]).unwrap();
    let step = |i: usize| (f(i) as f64 - f(i.saturating_sub(1)) as f64).abs();
    // Diversity: one pair; vertex 0 apart by |Δf|, vertex 1 by |Δf| / 2; mean over 2 vertices.
    let diversity = (0..t).map(|i| 0.75 * step(i)).sum::<f64>() / t as f64;
    assert!(
        (c.diversity.unwrap() - diversity).abs() < 1e-9,
        "{} vs {diversity}",
        c.diversity.unwrap()
    );
    // CE: the better sample is exact.
    assert_eq!(c.ce.unwrap(), 0.0);
    // MEE: the mean of the samples is off by Δf / 2 at vertex 0 (the lip maximum).
    let mee = (0..t).map(|i| (step(i) / 2.0).powi(2)).sum::<f64>() / t as f64;
    assert!(
        (c.mee.unwrap() - mee).abs() < 1e-12,
        "{} vs {mee}",
        c.mee.unwrap()
    );
    // Both samples shifted, one each way: CE is now the smaller of their LVEs, not 0.
    let early = track(|i| f((i + 1).min(t - 1)), t);
    let c = e.clip(0, &gt, &[&early, &shifted]).unwrap();
    let lve = |g: &dyn Fn(usize) -> f32| {
        (0..t)
            .map(|i| (f(i) as f64 - g(i) as f64).powi(2))
            .sum::<f64>()
            / t as f64
    };
    let ce = lve(&|i| f((i + 1).min(t - 1))).min(lve(&|i| f(i.saturating_sub(1))));
    assert!(
        ce > 0.0 && (c.ce.unwrap() - ce).abs() < 1e-12,
        "{} vs {ce}",
        c.ce.unwrap()
    );
}
