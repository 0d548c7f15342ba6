//! The FLAME model's arrays, held on the CPU in plain `f32` vectors.

use std::path::{Path, PathBuf};

/// Number of expression coefficients in a face-parameter frame.
pub const EXPR_DIM: usize = 100;
/// Jaw pose (axis-angle) coefficients in a face-parameter frame.
pub const JAW_DIM: usize = 3;
/// Width of one face-parameter frame: `[expression 100 | jaw 3]`.
pub const FRAME_DIM: usize = EXPR_DIM + JAW_DIM;
/// FLAME's joints, in its kinematic-tree order.
pub const JOINT_NAMES: [&str; 5] = ["global", "neck", "jaw", "left_eye", "right_eye"];
/// Index of the jaw joint.
pub const JAW_JOINT: usize = 2;

/// Errors from loading or checking a FLAME model. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum FlameError {
    #[error(transparent)]
    Npy(#[from] crate::npy::NpyError),
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: cannot read pickle: {reason}")]
    Pickle { path: PathBuf, reason: String },
    #[error("{path}: missing key '{key}' (has: {available})")]
    MissingKey {
        path: PathBuf,
        key: String,
        available: String,
    },
    #[error("{path}: '{key}' has shape {got:?}, expected {expected}")]
    BadShape {
        path: PathBuf,
        key: String,
        expected: String,
        got: Vec<usize>,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("{what}: {reason}")]
    Input { what: String, reason: String },
}

/// FLAME's arrays. Layouts are row-major: `shapedirs[(v * 3 + c) * K + k]`,
/// `posedirs[(v * 3 + c) * P + p]`, `j_regressor[j * V + v]`, `weights[v * J + j]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FlameModel {
    /// Mean head, `V × 3`, metres.
    pub v_template: Vec<f32>,
    /// Shape then expression blendshapes, `V × 3 × (n_shape + n_expr)`.
    pub shapedirs: Vec<f32>,
    pub n_shape: usize,
    pub n_expr: usize,
    /// Pose-corrective blendshapes on `(R − I)` of the non-root joints, `V × 3 × 9(J−1)`.
    pub posedirs: Vec<f32>,
    /// Joint regressor, `J × V` (densified).
    pub j_regressor: Vec<f32>,
    /// Linear-blend-skinning weights, `V × J`.
    pub weights: Vec<f32>,
    /// Parent of each joint; `None` for the root.
    pub parents: Vec<Option<usize>>,
    /// Triangles, indices into the vertices.
    pub faces: Vec<[u32; 3]>,
    pub n_verts: usize,
    pub n_joints: usize,
    /// Where the model came from (a file path, or a note such as "synthetic").
    pub source: String,
}

impl FlameModel {
    pub fn n_pose_basis(&self) -> usize {
        9 * (self.n_joints - 1)
    }

    /// Checks every array's size against V, J and K, the tree and the faces.
    pub fn validate(&self, path: &Path) -> Result<(), FlameError> {
        let (v, j) = (self.n_verts, self.n_joints);
        let k = self.n_shape + self.n_expr;
        let bad = |reason: String| FlameError::Invalid {
            path: path.to_path_buf(),
            reason,
        };
        let checks = [
            ("v_template", self.v_template.len(), v * 3),
            ("shapedirs", self.shapedirs.len(), v * 3 * k),
            ("posedirs", self.posedirs.len(), v * 3 * self.n_pose_basis()),
            ("J_regressor", self.j_regressor.len(), j * v),
            ("weights", self.weights.len(), v * j),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(bad(format!("'{name}' has {got} values, expected {want}")));
            }
        }
        if j == 0 || self.parents.len() != j {
            return Err(bad(format!(
                "kintree has {} joints, expected {j}",
                self.parents.len()
            )));
        }
        if self.parents[0].is_some() {
            return Err(bad("kintree: joint 0 must be the root".into()));
        }
        for (i, p) in self.parents.iter().enumerate().skip(1) {
            match p {
                Some(p) if *p < i => {}
                _ => {
                    return Err(bad(format!(
                        "kintree: joint {i} has parent {p:?}; parents must precede children"
                    )));
                }
            }
        }
        if let Some(f) = self
            .faces
            .iter()
            .find(|f| f.iter().any(|&i| i as usize >= v))
        {
            return Err(bad(format!("face {f:?} indexes past the {v} vertices")));
        }
        if let Some(x) = self
            .v_template
            .iter()
            .chain(&self.shapedirs)
            .chain(&self.posedirs)
            .find(|x| !x.is_finite())
        {
            return Err(bad(format!("non-finite value {x} in the model")));
        }
        Ok(())
    }

    /// Joint locations of the template (zero shape), `J × 3`.
    pub fn template_joints(&self) -> Vec<[f32; 3]> {
        (0..self.n_joints)
            .map(|j| {
                let mut p = [0.0f32; 3];
                for v in 0..self.n_verts {
                    let w = self.j_regressor[j * self.n_verts + v];
                    if w != 0.0 {
                        for c in 0..3 {
                            p[c] += w * self.v_template[v * 3 + c];
                        }
                    }
                }
                p
            })
            .collect()
    }

    /// Index of the joint a vertex is most weighted to.
    pub fn dominant_joint(&self, v: usize) -> usize {
        let w = &self.weights[v * self.n_joints..(v + 1) * self.n_joints];
        (0..self.n_joints)
            .max_by(|&a, &b| w[a].total_cmp(&w[b]))
            .unwrap_or(0)
    }
}
