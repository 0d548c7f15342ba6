//! How much each face parameter moves a set of vertices: the Jacobian of FLAME's vertices with
//! respect to a frame's `[expression 100 | jaw 3]` at the template (zero shape and pose), and
//! the quadratic form it gives on parameter differences.
//!
//! Why: a loss on face parameters weighs every component alike, while the lip vertex error
//! (LVE) that the paper reports is measured on the lips, which the jaw and a few expression
//! components move far more than the rest. `dᵀ M d` with `M = JᵀJ / (3n)` is, to first order,
//! the mean squared lip coordinate error of a parameter error `d`: a lip term that needs no
//! FLAME layer in the training loop and has the same size for any model.

use crate::model::{EXPR_DIM, FRAME_DIM, FlameError, FlameModel, JAW_DIM, JAW_JOINT};

/// `∂R/∂θ_k` at `θ = 0` for the three axis-angle components: `G_k x = e_k × x`.
const GENERATORS: [[[f32; 3]; 3]; JAW_DIM] = [
    [[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
    [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]],
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
];

/// `∂v/∂p` for the vertices `verts` at the template: `FRAME_DIM × (3 · verts.len())`,
/// row `k` the motion of `(x, y, z)` of each vertex per unit of parameter `k`, in metres.
///
/// Expression `k` is its blendshape column. Jaw axis-angle component `k` rotates about the
/// jaw joint, `w_jaw(v) · G_k (v − j_jaw)` with `G_k` the generator of rotations about axis
/// `k`, plus the pose correctives' response to `∂(R − I)/∂θ_k = G_k` (FLAME's pose feature).
pub fn frame_jacobian(model: &FlameModel, verts: &[usize]) -> Result<Vec<f32>, FlameError> {
    let input = |reason: String| FlameError::Input {
        what: "vertex list".into(),
        reason,
    };
    if verts.is_empty() {
        return Err(input("no vertices".into()));
    }
    if let Some(&v) = verts.iter().find(|&&v| v >= model.n_verts) {
        return Err(input(format!(
            "vertex {v} is outside the model's {} vertices",
            model.n_verts
        )));
    }
    if model.n_expr < EXPR_DIM || model.n_joints <= JAW_JOINT {
        return Err(input(format!(
            "the model has {} expression components and {} joints; a frame needs {EXPR_DIM} and the jaw joint",
            model.n_expr, model.n_joints
        )));
    }
    let n = verts.len();
    let k_all = model.n_shape + model.n_expr;
    let p_all = model.n_pose_basis();
    let jaw = model.template_joints()[JAW_JOINT];
    // The jaw's block of the pose feature: joints 1.. in order, 9 entries each (row-major R − I).
    let pose_offset = 9 * (JAW_JOINT - 1);
    let mut out = vec![0.0f32; FRAME_DIM * 3 * n];
    for (i, &v) in verts.iter().enumerate() {
        for c in 0..3 {
            let at = (v * 3 + c) * k_all + model.n_shape;
            for k in 0..EXPR_DIM {
                out[k * 3 * n + 3 * i + c] = model.shapedirs[at + k];
            }
        }
        let rel = [0, 1, 2].map(|c| model.v_template[v * 3 + c] - jaw[c]);
        let w = model.weights[v * model.n_joints + JAW_JOINT];
        for (k, g) in GENERATORS.iter().enumerate() {
            for c in 0..3 {
                let rot: f32 = (0..3).map(|m| g[c][m] * rel[m]).sum();
                let pd = &model.posedirs[(v * 3 + c) * p_all + pose_offset..][..9];
                let corrective: f32 = (0..9).map(|e| pd[e] * g[e / 3][e % 3]).sum();
                out[(EXPR_DIM + k) * 3 * n + 3 * i + c] = w * rot + corrective;
            }
        }
    }
    Ok(out)
}

/// `M = JᵀJ / (3n)` of [`frame_jacobian`] with `J` in millimetres: `FRAME_DIM × FRAME_DIM`,
/// row-major, so that `dᵀ M d` is the mean squared coordinate motion of the vertices, in mm²,
/// that a parameter difference `d` causes (to first order).
pub fn vertex_metric(model: &FlameModel, verts: &[usize]) -> Result<Vec<f32>, FlameError> {
    let j = frame_jacobian(model, verts)?;
    let cols = 3 * verts.len();
    let mut m = vec![0.0f32; FRAME_DIM * FRAME_DIM];
    for a in 0..FRAME_DIM {
        for b in a..FRAME_DIM {
            let ra = &j[a * cols..(a + 1) * cols];
            let rb = &j[b * cols..(b + 1) * cols];
            let dot: f64 = ra.iter().zip(rb).map(|(x, y)| *x as f64 * *y as f64).sum();
            let v = (dot * 1e6 / cols as f64) as f32;
            m[a * FRAME_DIM + b] = v;
            m[b * FRAME_DIM + a] = v;
        }
    }
    Ok(m)
}
