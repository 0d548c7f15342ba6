//! What a discrete code tells about a label (an emotion, an intensity, a subject): the
//! uncertainty coefficient `U(Y | C) = I(C; Y) / H(Y)`, 0 when the code says nothing about the
//! label and 1 when it determines it, from the plug-in (counting) estimates. With many codes
//! and few samples the plug-in `I` is biased upward, so a caller compares it with the same
//! figure on shuffled labels.

use std::collections::HashMap;

/// Entropy (nats) of the counts.
fn entropy(counts: impl Iterator<Item = usize>, n: f64) -> f64 {
    counts
        .filter(|&c| c > 0)
        .map(|c| {
            let p = c as f64 / n;
            -p * p.ln()
        })
        .sum()
}

/// Plug-in mutual information (nats) of paired samples `(codes[i], labels[i])`.
pub fn mutual_information(codes: &[usize], labels: &[usize]) -> f64 {
    let n = codes.len().min(labels.len());
    if n == 0 {
        return 0.0;
    }
    let (mut pc, mut pl, mut joint) = (HashMap::new(), HashMap::new(), HashMap::new());
    for (&c, &l) in codes.iter().zip(labels).take(n) {
        *pc.entry(c).or_insert(0usize) += 1;
        *pl.entry(l).or_insert(0usize) += 1;
        *joint.entry((c, l)).or_insert(0usize) += 1;
    }
    let nf = n as f64;
    let h = |m: &HashMap<_, usize>| entropy(m.values().copied(), nf);
    (h(&pc) + h(&pl) - entropy(joint.values().copied(), nf)).max(0.0)
}

/// `I(C; Y) / H(Y)`; `None` when the label is constant.
pub fn uncertainty_coefficient(codes: &[usize], labels: &[usize]) -> Option<f64> {
    let n = codes.len().min(labels.len());
    let mut pl = HashMap::new();
    for &l in labels.iter().take(n) {
        *pl.entry(l).or_insert(0usize) += 1;
    }
    let hy = entropy(pl.values().copied(), n as f64);
    (hy > 0.0).then(|| mutual_information(codes, labels) / hy)
}

/// Mean length of the runs of equal consecutive values (0 for none).
pub fn mean_run_length(x: &[usize]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let runs = 1 + x.windows(2).filter(|w| w[0] != w[1]).count();
    x.len() as f64 / runs as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn against_hand_counts() {
        // Codes that determine the label: U = 1; a label independent of the code: U = 0.
        let codes = [0, 0, 1, 1, 2, 2];
        assert!(
            (uncertainty_coefficient(&codes, &[5, 5, 7, 7, 7, 7]).unwrap() - 1.0).abs() < 1e-12
        );
        assert!(
            uncertainty_coefficient(&[0, 1, 0, 1], &[0, 0, 1, 1])
                .unwrap()
                .abs()
                < 1e-12
        );
        // The 2×2 table [[2, 1], [0, 1]] (code rows, label columns), n = 4:
        // H(Y) = −(½ ln ½)·2 = ln 2; H(Y | C=0) = H(⅔, ⅓), weight ¾; H(Y | C=1) = 0.
        let (c, y) = ([0, 0, 0, 1], [0, 0, 1, 1]);
        let h = |p: f64| -(p * p.ln() + (1.0 - p) * (1.0 - p).ln());
        let want_i = 2f64.ln() - 0.75 * h(2.0 / 3.0);
        assert!((mutual_information(&c, &y) - want_i).abs() < 1e-12);
        assert!((uncertainty_coefficient(&c, &y).unwrap() - want_i / 2f64.ln()).abs() < 1e-12);
        assert_eq!(uncertainty_coefficient(&c, &[3, 3, 3, 3]), None);
        assert_eq!(mean_run_length(&[1, 1, 1, 2, 2, 1]), 2.0);
        assert_eq!(mean_run_length(&[]), 0.0);
    }
}
