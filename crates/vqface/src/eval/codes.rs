//! How the codebooks are used on a part: stage 1's codes of the ground truth and the codes
//! stage 2 picks.

use super::*;

/// One item's codes `(1, T / per)` over the positions its `t` frames reach.
pub(super) fn code_list(
    codes: burn::tensor::Tensor<2, burn::tensor::Int>,
    t: usize,
    per: usize,
) -> Vec<usize> {
    let v: Vec<i64> = (codes.into_data().convert::<i64>())
        .try_into_vec::<i64>()
        .unwrap_or_default();
    v.into_iter()
        .take(t.div_ceil(per))
        .map(|x| x as usize)
        .collect()
}

/// Code usage and distance gaps over one part (see [`CodeSummary`]).
pub(super) struct CodeStats {
    pub(super) levels: Vec<(&'static str, usize)>,
    pub(super) stage1: [Vec<usize>; 2],
    pub(super) gaps: [Vec<f64>; 2],
    pub(super) keep: [Vec<f64>; 2],
    pub(super) tau: f64,
}

impl CodeStats {
    pub(super) fn new(g: &vqvae2::Generator) -> Self {
        let mut levels = Vec::new();
        if let Some(q) = &g.stage1.quantizers.top {
            levels.push(("top", q.codes()));
        }
        levels.push(("bottom", g.stage1.quantizers.bottom.codes()));
        Self {
            levels,
            stage1: [Vec::new(), Vec::new()],
            gaps: [Vec::new(), Vec::new()],
            keep: [Vec::new(), Vec::new()],
            tau: g.tau,
        }
    }

    pub(super) fn slot(&self, level: &str) -> usize {
        usize::from(level == "bottom")
    }

    pub(super) fn add_stage1(&mut self, out: &vqvae2::stage1::Stage1Output, t: usize) {
        if let Some(c) = out.top_codes.clone() {
            self.stage1[0].extend(code_list(c, t, 16));
        }
        self.stage1[1].extend(code_list(out.bottom_codes.clone(), t, 8));
    }

    /// Stage 2's plain distances to every code at each position of the clip's first window.
    pub(super) fn add(
        &mut self,
        g: &vqvae2::Generator,
        request: &vqvae2::Request,
        device: &burn::tensor::Device,
        used: &mut [Vec<usize>; 2],
    ) {
        let Ok(levels) = g.code_distances(request, device) else {
            return;
        };
        for (name, k, d) in levels {
            let slot = self.slot(name);
            for row in d.chunks_exact(k.max(1)) {
                let mut order: Vec<usize> = (0..k).collect();
                order.sort_by(|&a, &b| row[a].total_cmp(&row[b]));
                used[slot].push(order[0]);
                if k >= 2 {
                    self.gaps[slot].push((row[order[1]] - row[order[0]]) as f64);
                }
                let z: f64 = row
                    .iter()
                    .map(|&x| (-((x - row[order[0]]) as f64) / self.tau).exp())
                    .sum();
                self.keep[slot].push(1.0 / z);
            }
        }
    }

    pub(super) fn summary(&self, part: Part, used: &[Vec<usize>; 2], tau: f64) -> Vec<CodeSummary> {
        self.levels
            .iter()
            .map(|&(name, k)| {
                let slot = self.slot(name);
                let mut gaps = self.gaps[slot].clone();
                gaps.sort_by(f64::total_cmp);
                let distinct = |v: &[usize]| {
                    let mut v = v.to_vec();
                    v.sort_unstable();
                    v.dedup();
                    v.len()
                };
                CodeSummary {
                    part,
                    level: name.into(),
                    codes: k,
                    stage1_perplexity: vqvae2::quantizer::usage(&self.stage1[slot], k).perplexity,
                    stage1_used: distinct(&self.stage1[slot]),
                    stage2_used: distinct(&used[slot]),
                    median_gap: gaps.get(gaps.len() / 2).copied().unwrap_or(f64::NAN),
                    tau,
                    nearest_probability: self.keep[slot].iter().sum::<f64>()
                        / self.keep[slot].len().max(1) as f64,
                }
            })
            .collect()
    }
}
