//! FLAME as an animation rig: what a skinned, morph-targeted glTF needs to reproduce the
//! layer exactly. FLAME is `LBS(T + B_S β + B_E ψ + B_P(R − I), J(β), W)`; with the shape β
//! fixed per clip, `T + B_S β` is the base mesh, the expression components `B_E` and the
//! jaw's nine pose correctives `B_P` are morph targets (weights ψ and the entries of
//! `R_jaw − I`), and the joints rotate about their rest positions `J(β)`. Only the jaw is
//! animated (a face frame is `[ψ 100 | jaw 3]`); the other joints stay at rest.

use crate::model::{EXPR_DIM, FRAME_DIM, FlameError, FlameModel, JAW_JOINT};

/// The rig of one subject (shape).
#[derive(Debug, Clone)]
pub struct Rig {
    /// Base mesh `V × 3`: template plus shape blendshapes.
    pub base: Vec<f32>,
    /// Morph targets, each `V × 3`: the expression components, then the jaw's pose
    /// correctives.
    pub targets: Vec<Vec<f32>>,
    pub target_names: Vec<String>,
    /// Rest joint positions `J × 3` and parents.
    pub joints: Vec<[f32; 3]>,
    pub parents: Vec<Option<usize>>,
    pub joint_names: Vec<String>,
    /// Skinning weights `V × J`.
    pub weights: Vec<f32>,
}

/// Axis-angle → row-major rotation matrix (Rodrigues), in f64.
pub fn rotation(aa: [f32; 3]) -> [f64; 9] {
    let (x, y, z) = (aa[0] as f64, aa[1] as f64, aa[2] as f64);
    let angle = (x * x + y * y + z * z + 1e-16).sqrt();
    let (kx, ky, kz) = (x / angle, y / angle, z / angle);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        c + kx * kx * t,
        kx * ky * t - kz * s,
        kx * kz * t + ky * s,
        ky * kx * t + kz * s,
        c + ky * ky * t,
        ky * kz * t - kx * s,
        kz * kx * t - ky * s,
        kz * ky * t + kx * s,
        c + kz * kz * t,
    ]
}

/// Axis-angle → unit quaternion `[x, y, z, w]` (glTF's order).
pub fn quaternion(aa: [f32; 3]) -> [f32; 4] {
    let (x, y, z) = (aa[0] as f64, aa[1] as f64, aa[2] as f64);
    let angle = (x * x + y * y + z * z).sqrt();
    if angle < 1e-12 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let s = (angle / 2.0).sin() / angle;
    [
        (x * s) as f32,
        (y * s) as f32,
        (z * s) as f32,
        (angle / 2.0).cos() as f32,
    ]
}

impl Rig {
    /// The rig of `model` for `shape` (up to `n_shape` coefficients; missing ones are 0).
    pub fn new(model: &FlameModel, shape: &[f32]) -> Result<Self, FlameError> {
        let v = model.n_verts;
        let k = model.n_shape + model.n_expr;
        if shape.len() > model.n_shape {
            return Err(FlameError::Input {
                what: "shape".into(),
                reason: format!("{} values, the model has {}", shape.len(), model.n_shape),
            });
        }
        if let Some(i) = shape.iter().position(|x| !x.is_finite()) {
            return Err(FlameError::Input {
                what: "shape".into(),
                reason: format!("value {i} is not finite"),
            });
        }
        if model.n_expr < EXPR_DIM || model.n_joints <= JAW_JOINT {
            return Err(FlameError::Input {
                what: "rig".into(),
                reason: format!(
                    "the model has {} expression components and {} joints; a rig needs {EXPR_DIM} and a jaw",
                    model.n_expr, model.n_joints
                ),
            });
        }
        let mut base = model.v_template.clone();
        for (i, b) in base.iter_mut().enumerate() {
            let row = &model.shapedirs[i * k..i * k + model.n_shape];
            *b += row.iter().zip(shape).map(|(d, s)| d * s).sum::<f32>();
        }
        let mut targets = Vec::new();
        let mut names = Vec::new();
        for e in 0..EXPR_DIM {
            targets.push(
                (0..v * 3)
                    .map(|i| model.shapedirs[i * k + model.n_shape + e])
                    .collect(),
            );
            names.push(format!("expression_{e:03}"));
        }
        let p = model.n_pose_basis();
        for r in 0..9 {
            let col = (JAW_JOINT - 1) * 9 + r;
            targets.push((0..v * 3).map(|i| model.posedirs[i * p + col]).collect());
            names.push(format!("jaw_corrective_{}{}", r / 3, r % 3));
        }
        let joints = (0..model.n_joints)
            .map(|j| {
                let mut x = [0.0f64; 3];
                for vi in 0..v {
                    let w = model.j_regressor[j * v + vi] as f64;
                    if w != 0.0 {
                        for c in 0..3 {
                            x[c] += w * base[vi * 3 + c] as f64;
                        }
                    }
                }
                [x[0] as f32, x[1] as f32, x[2] as f32]
            })
            .collect();
        Ok(Self {
            base,
            targets,
            target_names: names,
            joints,
            parents: model.parents.clone(),
            joint_names: crate::model::JOINT_NAMES
                .iter()
                .map(|s| s.to_string())
                .chain(
                    (crate::model::JOINT_NAMES.len()..model.n_joints).map(|j| format!("joint_{j}")),
                )
                .take(model.n_joints)
                .collect(),
            weights: model.weights.clone(),
        })
    }

    /// Morph weights of one face frame `[ψ 100 | jaw 3]`: ψ, then the entries of `R_jaw − I`.
    pub fn frame_weights(frame: &[f32]) -> Vec<f32> {
        let mut w: Vec<f32> = frame[..EXPR_DIM].to_vec();
        let r = rotation([frame[EXPR_DIM], frame[EXPR_DIM + 1], frame[EXPR_DIM + 2]]);
        for (i, x) in r.iter().enumerate() {
            let identity = if i % 4 == 0 { 1.0 } else { 0.0 };
            w.push((x - identity) as f32);
        }
        w
    }

    /// The jaw's rotation of one frame as a glTF quaternion.
    pub fn frame_jaw(frame: &[f32]) -> [f32; 4] {
        quaternion([frame[EXPR_DIM], frame[EXPR_DIM + 1], frame[EXPR_DIM + 2]])
    }

    /// The animation of a `(T, 103)` sequence: morph weights `(T, 109)` and jaw quaternions
    /// `(T, 4)`.
    pub fn animation(params: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let frames = params.chunks_exact(FRAME_DIM);
        // Reserved exactly: an hour's weights are 39 MB, which growing by doubling would hold
        // up to twice.
        let (mut weights, mut jaw) = (
            Vec::with_capacity(frames.len() * (EXPR_DIM + 9)),
            Vec::with_capacity(frames.len() * 4),
        );
        for f in frames {
            weights.extend(Self::frame_weights(f));
            jaw.extend(Self::frame_jaw(f));
        }
        (weights, jaw)
    }

    /// Checks a `(T, 103)` sequence for the rig: whole frames, finite values.
    pub fn check_params(params: &[f32]) -> Result<usize, FlameError> {
        if params.is_empty() || !params.len().is_multiple_of(FRAME_DIM) {
            return Err(FlameError::Input {
                what: "face parameters".into(),
                reason: format!("{} values is not (T, {FRAME_DIM}) with T ≥ 1", params.len()),
            });
        }
        if let Some(i) = params.iter().position(|x| !x.is_finite()) {
            return Err(FlameError::Input {
                what: "face parameters".into(),
                reason: format!("value {i} is not finite"),
            });
        }
        Ok(params.len() / FRAME_DIM)
    }
}
