//! The losses of both stages (SPEC §3.4, §4.3): one [`Losses`] type, weights by name.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::config::flame_dims;

/// Weights of the loss terms: `w_top · L_top + w_bottom · L_bottom + w_ψ · L_ψ + w_jaw · L_jaw`
/// (+ `w_lip · L_lip`, see [`lip_loss`]; 0 in the reference). In stage 1 the code terms are the
/// quantizers' codebook + commitment losses; in stage 2 the alignment of its latents with the
/// frozen stage-1 encoder's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "WeightsRepr", into = "WeightsNamed")]
pub struct LossWeights {
    pub top: f64,
    pub bottom: f64,
    pub expression: f64,
    pub jaw: f64,
    /// The lip-vertex term (not in the reference).
    pub lip: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsNamed {
    top: f64,
    bottom: f64,
    expression: f64,
    jaw: f64,
    /// Absent in run files written before it existed: 0.
    #[serde(default)]
    lip: f64,
}

/// Run files written before the weights had names hold `[top, bottom, expression, jaw]`.
#[derive(Deserialize)]
#[serde(untagged)]
enum WeightsRepr {
    Named(WeightsNamed),
    Positional([f64; 4]),
}

impl From<WeightsRepr> for LossWeights {
    fn from(r: WeightsRepr) -> Self {
        match r {
            WeightsRepr::Named(w) => Self {
                top: w.top,
                bottom: w.bottom,
                expression: w.expression,
                jaw: w.jaw,
                lip: w.lip,
            },
            WeightsRepr::Positional([top, bottom, expression, jaw]) => Self {
                top,
                bottom,
                expression,
                jaw,
                lip: 0.0,
            },
        }
    }
}

impl From<LossWeights> for WeightsNamed {
    fn from(w: LossWeights) -> Self {
        Self {
            top: w.top,
            bottom: w.bottom,
            expression: w.expression,
            jaw: w.jaw,
            lip: w.lip,
        }
    }
}

/// Loss terms (scalars as `(1,)` tensors) and the weighted total.
#[derive(Debug, Clone)]
pub struct Losses {
    pub total: Tensor<1>,
    pub top: Tensor<1>,
    pub bottom: Tensor<1>,
    pub expression: Tensor<1>,
    pub jaw: Tensor<1>,
    /// The lip-vertex term, when the model has one ([`lip_loss`]).
    pub lip: Option<Tensor<1>>,
}

impl Losses {
    /// The terms and their weighted sum.
    pub fn weighted(
        top: Tensor<1>,
        bottom: Tensor<1>,
        expression: Tensor<1>,
        jaw: Tensor<1>,
        lip: Option<Tensor<1>>,
        w: &LossWeights,
    ) -> Self {
        let mut total = top.clone() * w.top
            + bottom.clone() * w.bottom
            + expression.clone() * w.expression
            + jaw.clone() * w.jaw;
        if let Some(l) = &lip {
            total = total + l.clone() * w.lip;
        }
        Self {
            total,
            top,
            bottom,
            expression,
            jaw,
            lip,
        }
    }
}

/// `L_lip`: the mean over valid frames of `dᵀ M d`, `d` the frame's parameter error
/// `pred − target` and `M` the `(103, 103)` lip-vertex metric (`flame::lip_metric`): to first
/// order, the mean squared coordinate error of the lip vertices in mm². The parameter terms
/// weigh all 103 components alike, while the lips move with the jaw and a few expression
/// components far more than with the rest; this term weighs errors by what they do to the
/// lips, which is what LVE measures. Not in the reference.
pub fn lip_loss(
    metric: Tensor<2>,
    pred: Tensor<3>,
    target: Tensor<3>,
    valid: &Tensor<3>,
) -> Tensor<1> {
    let [b, t, c] = pred.dims();
    let d = (pred - target).reshape([b * t, c]);
    let form = (d.clone().matmul(metric) * d).sum_dim(1).reshape([b, t, 1]);
    let count = valid.clone().sum().clamp_min(1.0);
    (form * valid.clone()).sum() / count
}

/// Masked mean squared error of `(B, T, C)` tensors over valid frames `valid (B, T, 1)`:
/// divided by `C × valid count`.
pub fn masked_mse(a: Tensor<3>, b: Tensor<3>, valid: &Tensor<3>) -> Tensor<1> {
    let [_, _, c] = a.dims();
    let count = valid.clone().sum().clamp_min(1.0) * c as f64;
    ((a - b).square() * valid.clone()).sum() / count
}

/// `(L_ψ, L_jaw)`: the masked MSE of the expression and jaw parts of `(B, T, 103)` frames.
pub fn face_losses(
    pred: Tensor<3>,
    target: Tensor<3>,
    valid: &Tensor<3>,
) -> (Tensor<1>, Tensor<1>) {
    let [b, t, fd] = pred.dims();
    let e = flame_dims::EXPR;
    let expression = masked_mse(
        pred.clone().slice([0..b, 0..t, 0..e]),
        target.clone().slice([0..b, 0..t, 0..e]),
        valid,
    );
    let jaw = masked_mse(
        pred.slice([0..b, 0..t, e..fd]),
        target.slice([0..b, 0..t, e..fd]),
        valid,
    );
    (expression, jaw)
}
