//! Lip sync on parameter sequences: how the generated jaw opening follows the ground truth's
//! over time (Pearson correlation) and with what amplitude (ratio of standard deviations).

/// One channel of a `(T, dim)` row-major sequence.
pub fn channel(seq: &[f32], dim: usize, index: usize) -> Vec<f64> {
    seq.chunks_exact(dim.max(1))
        .filter_map(|row| row.get(index).map(|&x| x as f64))
        .collect()
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len().max(1) as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// Population standard deviation over time.
pub fn std(x: &[f64]) -> f64 {
    mean_std(x).1
}

/// Pearson correlation of two equally long series; `None` when either is constant or they
/// are shorter than 2 frames.
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let (ma, sa) = mean_std(&a[..n]);
    let (mb, sb) = mean_std(&b[..n]);
    if sa <= 0.0 || sb <= 0.0 {
        return None;
    }
    let cov = a[..n]
        .iter()
        .zip(&b[..n])
        .map(|(x, y)| (x - ma) * (y - mb))
        .sum::<f64>()
        / n as f64;
    Some(cov / (sa * sb))
}

/// `std(generated) / std(truth)`; `None` when the truth is constant.
pub fn amplitude(generated: &[f64], truth: &[f64]) -> Option<f64> {
    let st = std(truth);
    (st > 0.0).then(|| std(generated) / st)
}

/// Lip sync of one generated sequence against the truth, on one channel (the jaw opening).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Sync {
    pub correlation: Option<f64>,
    pub amplitude: Option<f64>,
}

pub fn sync(generated: &[f32], truth: &[f32], dim: usize, index: usize) -> Sync {
    let g = channel(generated, dim, index);
    let t = channel(truth, dim, index);
    Sync {
        correlation: pearson(&g, &t),
        amplitude: amplitude(&g, &t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_and_amplitude_against_hand_values() {
        // b = 2a + 1 exactly: r = 1, amplitude 2; c = −a: r = −1.
        let a = [0.0, 1.0, 2.0, 3.0];
        let b: Vec<f64> = a.iter().map(|x| 2.0 * x + 1.0).collect();
        let c: Vec<f64> = a.iter().map(|x| -x).collect();
        assert!((pearson(&a, &b).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&a, &c).unwrap() + 1.0).abs() < 1e-12);
        assert!((amplitude(&b, &a).unwrap() - 2.0).abs() < 1e-12);
        // numpy: np.corrcoef([1,2,0,4,3],[2,1,0,3,5])[0,1] = 0.7397954428741077
        let r = pearson(&[1.0, 2.0, 0.0, 4.0, 3.0], &[2.0, 1.0, 0.0, 3.0, 5.0]).unwrap();
        assert!((r - 0.739_795_442_874_107_7).abs() < 1e-12, "{r}");
        assert_eq!(pearson(&[1.0, 1.0], &[0.0, 1.0]), None);
        assert_eq!(amplitude(&[1.0, 2.0], &[3.0, 3.0]), None);
    }

    #[test]
    fn channel_picks_a_column() {
        let seq = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(channel(&seq, 3, 1), vec![2.0, 5.0]);
        let s = sync(&seq, &seq, 3, 2);
        assert!((s.correlation.unwrap() - 1.0).abs() < 1e-12);
        assert!((s.amplitude.unwrap() - 1.0).abs() < 1e-12);
    }
}
