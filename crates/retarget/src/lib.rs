//! Blendshape export: a face's vertex sequence → per-frame weights of a rig's blendshapes.
//!
//! Targets are a folder of OBJ files (the neutral, plus one per blendshape, in the same
//! topology) or a `.glb` with morph targets. Each frame solves the bounded least squares
//! `min_w ‖A w − (v − v₀)‖² + λ‖w − w_prev‖²` with `0 ≤ w ≤ 1` (A: the targets' deltas), by
//! cyclic coordinate descent on the normal equations, which converges to the exact optimum
//! of this convex problem. Results: JSON, a CSV in Unreal's Live Link Face layout (ARKit-52
//! names when the targets carry them), and a `.glb` animating those morph targets.

use std::path::{Path, PathBuf};

pub mod livelink;

/// ARKit's 52 blendshapes in Live Link Face's column order.
pub const ARKIT_52: [&str; 52] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
];

/// Live Link Face's trailing head and eye rotation columns (written as 0).
const LIVE_LINK_ROTATIONS: [&str; 9] = [
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("{0}")]
    Input(String),
}

fn file_err(path: &Path, reason: impl Into<String>) -> RetargetError {
    RetargetError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// A rig's blendshapes: the neutral `(V × 3)` and each target's deltas from it.
#[derive(Debug, Clone)]
pub struct Targets {
    pub names: Vec<String>,
    pub neutral: Vec<f32>,
    pub deltas: Vec<Vec<f32>>,
    /// The neutral's triangles (for the animated .glb).
    pub faces: Vec<[u32; 3]>,
}

impl Targets {
    pub fn n_verts(&self) -> usize {
        self.neutral.len() / 3
    }

    /// A folder of OBJ files or a `.glb` file.
    pub fn load(path: &Path) -> Result<Self, RetargetError> {
        if path.is_dir() {
            Self::from_obj_dir(path)
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("glb") || e.eq_ignore_ascii_case("gltf"))
        {
            Self::from_gltf(path)
        } else if path.exists() {
            Err(file_err(
                path,
                "targets must be a folder of OBJ files or a .glb with morph targets",
            ))
        } else {
            Err(file_err(path, "no such file or folder"))
        }
    }

    /// `neutral.obj` (or `base.obj`) and one OBJ per blendshape, named by its file stem.
    pub fn from_obj_dir(dir: &Path) -> Result<Self, RetargetError> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| file_err(dir, e.to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| e.eq_ignore_ascii_case("obj"))
            })
            .collect();
        files.sort();
        let stem = |p: &Path| {
            p.file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("")
                .to_string()
        };
        let neutral_path = files
            .iter()
            .find(|p| matches!(stem(p).to_ascii_lowercase().as_str(), "neutral" | "base"))
            .cloned()
            .ok_or_else(|| file_err(dir, "no neutral.obj (or base.obj) among the targets"))?;
        let (neutral, faces) = read_obj(&neutral_path)?;
        let mut names = Vec::new();
        let mut deltas = Vec::new();
        for p in files.iter().filter(|p| **p != neutral_path) {
            let (v, _) = read_obj(p)?;
            if v.len() != neutral.len() {
                return Err(file_err(
                    p,
                    format!(
                        "{} vertices, the neutral {} has {}: targets must share its topology",
                        v.len() / 3,
                        neutral_path.display(),
                        neutral.len() / 3
                    ),
                ));
            }
            names.push(stem(p));
            deltas.push(v.iter().zip(&neutral).map(|(a, b)| a - b).collect());
        }
        if names.is_empty() {
            return Err(file_err(dir, "only a neutral: no blendshape targets"));
        }
        Ok(Self {
            names,
            neutral,
            deltas,
            faces,
        })
    }

    /// The first mesh with morph targets of a glTF binary; names from `extras.targetNames`.
    pub fn from_gltf(path: &Path) -> Result<Self, RetargetError> {
        let bytes = std::fs::read(path).map_err(|e| file_err(path, e.to_string()))?;
        let g = gltf::Gltf::from_slice(&bytes).map_err(|e| file_err(path, e.to_string()))?;
        let blob = g.blob.as_deref();
        let bad = |r: &str| file_err(path, r.to_string());
        for mesh in g.meshes() {
            let Some(prim) = mesh.primitives().find(|p| p.morph_targets().len() > 0) else {
                continue;
            };
            let reader = prim.reader(|b| match b.source() {
                gltf::buffer::Source::Bin => blob,
                gltf::buffer::Source::Uri(_) => None,
            });
            let neutral: Vec<f32> = reader
                .read_positions()
                .ok_or_else(|| bad("the mesh has no positions in the binary chunk"))?
                .flatten()
                .collect();
            let mut deltas = Vec::new();
            for (i, (pos, _, _)) in reader.read_morph_targets().enumerate() {
                let d: Vec<f32> = pos
                    .ok_or_else(|| bad(&format!("morph target {i} has no position deltas")))?
                    .flatten()
                    .collect();
                if d.len() != neutral.len() {
                    return Err(bad(&format!(
                        "morph target {i} has {} vertices, the mesh {}",
                        d.len() / 3,
                        neutral.len() / 3
                    )));
                }
                deltas.push(d);
            }
            let faces: Vec<[u32; 3]> = match reader.read_indices() {
                Some(ix) => {
                    let ix: Vec<u32> = ix.into_u32().collect();
                    ix.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
                }
                None => Vec::new(),
            };
            // As `read_obj` checks its files: a NaN would come out as NaN weights, and a face
            // past the vertices would only fail at export, without this file's name.
            let n = neutral.len() / 3;
            if let Some(i) = faces.iter().flatten().find(|&&i| i as usize >= n) {
                return Err(bad(&format!(
                    "a face index {i} is past the mesh's {n} vertices"
                )));
            }
            if neutral.iter().any(|x| !x.is_finite()) {
                return Err(bad("a vertex position is not finite"));
            }
            if let Some(i) = deltas.iter().position(|d| d.iter().any(|x| !x.is_finite())) {
                return Err(bad(&format!(
                    "morph target {i} has a delta that is not finite"
                )));
            }
            let names = mesh
                .extras()
                .as_ref()
                .and_then(|x| serde_json::from_str::<serde_json::Value>(x.get()).ok())
                .and_then(|x| {
                    x["targetNames"].as_array().map(|a| {
                        a.iter()
                            .map(|n| n.as_str().unwrap_or("").to_string())
                            .collect::<Vec<_>>()
                    })
                })
                .filter(|n| n.len() == deltas.len())
                .unwrap_or_else(|| (0..deltas.len()).map(|i| format!("target_{i}")).collect());
            return Ok(Self {
                names,
                neutral,
                deltas,
                faces,
            });
        }
        Err(bad("no mesh with morph targets"))
    }
}

/// An OBJ's `v` lines in file order and its faces (fans triangulated). Written here rather
/// than with `tobj`: tobj re-indexes vertices by first use in the faces and drops unused ones,
/// and a blendshape target is defined by the file's vertex order.
fn read_obj(path: &Path) -> Result<(Vec<f32>, Vec<[u32; 3]>), RetargetError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e.to_string()))?;
    let mut v = Vec::new();
    let mut f = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let xyz: Vec<f32> = it.take(3).filter_map(|x| x.parse().ok()).collect();
                if xyz.len() != 3 || xyz.iter().any(|x| !x.is_finite()) {
                    return Err(file_err(path, format!("line {}: a bad vertex", n + 1)));
                }
                v.extend(xyz);
            }
            Some("f") => {
                let ix: Vec<i64> = it
                    .filter_map(|t| t.split('/').next().and_then(|i| i.parse().ok()))
                    .collect();
                let nv = (v.len() / 3) as i64;
                let ix: Option<Vec<u32>> = ix
                    .iter()
                    .map(|&i| {
                        let i = if i < 0 { nv + i } else { i - 1 };
                        (0..nv).contains(&i).then_some(i as u32)
                    })
                    .collect();
                let ix = ix.ok_or_else(|| {
                    file_err(path, format!("line {}: a face index out of range", n + 1))
                })?;
                for k in 1..ix.len().saturating_sub(1) {
                    f.push([ix[0], ix[k], ix[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if v.is_empty() {
        return Err(file_err(path, "no vertices"));
    }
    Ok((v, f))
}

/// The solved weights of a sequence, `(frames, targets)`, and how well they fit.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Solved {
    pub names: Vec<String>,
    pub fps: f64,
    pub frames: usize,
    pub weights: Vec<Vec<f32>>,
    /// Root-mean-square vertex error of the fit over all frames (the vertices' units).
    pub rms_error: f64,
    /// Largest per-frame RMS vertex error.
    pub max_frame_error: f64,
}

/// The per-frame solver: the normal equations of the targets, computed once.
pub struct Solver {
    gram: Vec<f64>,
    diag: Vec<f64>,
    k: usize,
    /// Smoothness weight λ (relative to the mean diagonal of AᵀA).
    pub smooth: f64,
}

impl Solver {
    pub fn new(targets: &Targets, smooth: f64) -> Self {
        let k = targets.deltas.len();
        let mut gram = vec![0.0f64; k * k];
        for i in 0..k {
            for j in i..k {
                let g: f64 = targets.deltas[i]
                    .iter()
                    .zip(&targets.deltas[j])
                    .map(|(a, b)| *a as f64 * *b as f64)
                    .sum();
                gram[i * k + j] = g;
                gram[j * k + i] = g;
            }
        }
        let diag: Vec<f64> = (0..k).map(|i| gram[i * k + i]).collect();
        let scale = diag.iter().sum::<f64>() / k.max(1) as f64;
        Self {
            gram,
            diag,
            k,
            smooth: smooth.max(0.0) * scale,
        }
    }

    /// One frame: `b = Aᵀ(v − v₀)` → weights in [0, 1].
    fn solve(&self, b: &[f64], prev: &[f32], w: &mut [f32]) {
        let (k, lam) = (self.k, self.smooth);
        for _ in 0..500 {
            let mut change = 0.0f64;
            for i in 0..k {
                let row = &self.gram[i * k..(i + 1) * k];
                let mut r = b[i] + lam * prev[i] as f64;
                for (j, g) in row.iter().enumerate() {
                    if j != i {
                        r -= g * w[j] as f64;
                    }
                }
                let d = self.diag[i] + lam;
                let new = if d > 0.0 {
                    (r / d).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                change = change.max((new - w[i] as f64).abs());
                w[i] = new as f32;
            }
            if change < 1e-7 {
                break;
            }
        }
    }

    /// A `(frames, V × 3)` vertex sequence → weights for every frame.
    pub fn solve_sequence(
        &self,
        targets: &Targets,
        verts: &[f32],
        fps: f64,
    ) -> Result<Solved, RetargetError> {
        let per = targets.neutral.len();
        if verts.is_empty() || !verts.len().is_multiple_of(per) {
            return Err(RetargetError::Input(format!(
                "{} vertex values is not (T, {}, 3): the sequence and the targets must share a topology",
                verts.len(),
                per / 3
            )));
        }
        if let Some(i) = verts.iter().position(|x| !x.is_finite()) {
            return Err(RetargetError::Input(format!(
                "vertex value {i} is not finite"
            )));
        }
        let frames = verts.len() / per;
        let k = self.k;
        let mut weights = Vec::with_capacity(frames);
        let mut prev = vec![0.0f32; k];
        let (mut sq_total, mut worst) = (0.0f64, 0.0f64);
        let mut b = vec![0.0f64; k];
        for f in verts.chunks_exact(per) {
            let d: Vec<f32> = f.iter().zip(&targets.neutral).map(|(a, n)| a - n).collect();
            for (bi, t) in b.iter_mut().zip(&targets.deltas) {
                *bi = t.iter().zip(&d).map(|(a, x)| *a as f64 * *x as f64).sum();
            }
            let mut w = prev.clone();
            self.solve(&b, &prev, &mut w);
            let mut sq = 0.0f64;
            for (v, dv) in d.iter().enumerate() {
                let fit: f32 = targets.deltas.iter().zip(&w).map(|(t, wi)| t[v] * wi).sum();
                sq += ((fit - dv) as f64).powi(2);
            }
            let frame_rms = (sq / (per / 3) as f64).sqrt();
            worst = worst.max(frame_rms);
            sq_total += sq;
            prev.clone_from(&w);
            weights.push(w);
        }
        Ok(Solved {
            names: targets.names.clone(),
            fps,
            frames,
            weights,
            rms_error: (sq_total / (frames * per / 3) as f64).sqrt(),
            max_frame_error: worst,
        })
    }
}

/// Where each of `columns` is among `names` (in any case and spelling of separators).
fn columns_of(names: &[String], columns: &[impl AsRef<str>]) -> Vec<Option<usize>> {
    columns
        .iter()
        .map(|c| names.iter().position(|n| key(n) == key(c.as_ref())))
        .collect()
}

/// Where each ARKit name is among the targets `names`, for [`live_link_row`]; refused when
/// none is (Live Link carries ARKit weights only).
pub fn arkit_columns(names: &[String]) -> Result<Vec<Option<usize>>, RetargetError> {
    let index = columns_of(names, &ARKIT_52);
    if index.iter().all(Option::is_none) {
        return Err(RetargetError::Input(format!(
            "Live Link streams ARKit weights: none of the targets ({}) has an ARKit name such \
             as JawOpen",
            names.join(", ")
        )));
    }
    Ok(index)
}

/// Frames of a `frames`-long sequence at `from` fps resampled to `to` fps (its length in
/// seconds kept).
pub fn resampled_len(frames: usize, from: f64, to: f64) -> usize {
    ((frames as f64 * to / from).round() as usize).max(1)
}

/// Frame `k` at `to` fps of `weights` at `from` fps: linear in time between the two frames
/// around `k / to` seconds, the last frame held past the end.
pub fn interpolate(weights: &[Vec<f32>], from: f64, to: f64, k: usize) -> Vec<f32> {
    let last = weights.len().saturating_sub(1);
    let p = k as f64 * from / to;
    let i = (p.floor() as usize).min(last);
    let a = if i < last { (p - i as f64) as f32 } else { 0.0 };
    let (w0, w1) = (&weights[i], &weights[(i + 1).min(last)]);
    w0.iter().zip(w1).map(|(x, y)| x + a * (y - x)).collect()
}

/// One frame's 61 Live Link values from the targets' weights `w` (`index`:
/// [`arkit_columns`]), rounded as the CSV writes them (6 decimals) so both carry the
/// same numbers; the rotations at rest.
pub fn live_link_row(index: &[Option<usize>], w: &[f32]) -> [f32; livelink::VALUES] {
    let mut v = [0.0f32; livelink::VALUES];
    for (slot, i) in v.iter_mut().zip(index) {
        *slot = i.map_or(0.0, |i| csv_number(w[i]));
    }
    v
}

/// `x` as the Live Link CSV writes it (6 decimals), read back.
fn csv_number(x: f32) -> f32 {
    format!("{x:.6}").parse().unwrap_or(x)
}

/// Lower-cased names without separators, for matching ARKit names written in any case.
fn key(s: &str) -> String {
    s.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .collect()
}

impl Solved {
    /// Whether any target carries an ARKit-52 name.
    pub fn has_arkit_names(&self) -> bool {
        self.names
            .iter()
            .any(|n| ARKIT_52.iter().any(|a| key(a) == key(n)))
    }

    /// Where each of `columns` is among the targets (by name, in any case and spelling of
    /// separators), `None` for a column the targets lack.
    fn columns_of(&self, columns: &[impl AsRef<str>]) -> Vec<Option<usize>> {
        columns_of(&self.names, columns)
    }

    /// Each frame's 61 Live Link Face values: the 52 ARKit weights in ARKit order (0 where
    /// the targets lack one), then the head and eye rotations at rest (0). The same numbers
    /// as the rows of [`Self::live_link_csv`]; refused for targets without ARKit names.
    pub fn live_link_values(&self) -> Result<Vec<[f32; livelink::VALUES]>, RetargetError> {
        let index = arkit_columns(&self.names)?;
        Ok(self
            .weights
            .iter()
            .map(|w| live_link_row(&index, w))
            .collect())
    }

    /// The same weights at another frame rate, linearly interpolated in time (frame `k` at
    /// `k / fps` seconds; times past the last frame hold it): `round(frames · fps / self.fps)`
    /// frames, so the length in seconds is kept.
    pub fn resampled(&self, fps: f64) -> Solved {
        let n = resampled_len(self.frames, self.fps, fps);
        let weights = (0..n)
            .map(|k| interpolate(&self.weights, self.fps, fps, k))
            .collect();
        Solved {
            fps,
            frames: n,
            weights,
            ..self.clone()
        }
    }

    /// Unreal Live Link Face's CSV: `Timecode,BlendShapeCount,` then the 52 ARKit columns
    /// and 9 head/eye rotations when the targets carry ARKit names (others are dropped,
    /// missing ones 0), else the targets' own names.
    pub fn live_link_csv(&self) -> String {
        let arkit = self.has_arkit_names();
        let columns: Vec<String> = if arkit {
            ARKIT_52.iter().map(|s| s.to_string()).collect()
        } else {
            self.names.clone()
        };
        let index = self.columns_of(&columns);
        let mut out = String::from("Timecode,BlendShapeCount");
        for c in &columns {
            out.push(',');
            out.push_str(c);
        }
        if arkit {
            for r in LIVE_LINK_ROTATIONS {
                out.push(',');
                out.push_str(r);
            }
        }
        out.push('\n');
        let count = columns.len() + if arkit { LIVE_LINK_ROTATIONS.len() } else { 0 };
        let fps = self.fps.round().max(1.0) as usize;
        for (f, w) in self.weights.iter().enumerate() {
            let (s, ff) = (f / fps, f % fps);
            out.push_str(&format!(
                "{:02}:{:02}:{:02}:{:02}.000,{count}",
                s / 3600,
                s / 60 % 60,
                s % 60,
                ff
            ));
            for i in &index {
                out.push_str(&format!(",{:.6}", i.map_or(0.0, |i| w[i])));
            }
            // (`csv_number` reads these back.)
            if arkit {
                out.push_str(&",0".repeat(LIVE_LINK_ROTATIONS.len()));
            }
            out.push('\n');
        }
        out
    }

    /// A `.glb` of the neutral with the targets as morph targets, animated by the weights.
    pub fn glb(&self, targets: &Targets) -> Result<Vec<u8>, RetargetError> {
        let v = targets.n_verts();
        let names = vec!["root".to_string()];
        render::glb::encode_rig(
            &render::glb::SkinnedMesh {
                base: &targets.neutral,
                faces: &targets.faces,
                targets: &targets.deltas,
                target_names: &targets.names,
                joints: &[[0.0, 0.0, 0.0]],
                parents: &[None],
                joint_names: &names,
                weights: &vec![1.0; v],
            },
            &render::glb::RigAnimation {
                fps: self.fps,
                frames: self.frames,
                morph_weights: &self.weights.concat(),
                rotations: Vec::new(),
            },
            None,
        )
        .map_err(|e| RetargetError::Input(e.to_string()))
    }
}

/// Writes `weights.json` (names, fps, per-frame weights, fit error), `weights_livelink.csv`
/// and `blendshapes.glb` under `dir`, each atomically; returns their paths.
pub fn write_outputs(
    solved: &Solved,
    targets: &Targets,
    dir: &Path,
) -> Result<Vec<PathBuf>, RetargetError> {
    std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e.to_string()))?;
    let json = serde_json::to_vec(solved).map_err(|e| RetargetError::Input(e.to_string()))?;
    let files = [
        ("weights.json", json),
        ("weights_livelink.csv", solved.live_link_csv().into_bytes()),
        ("blendshapes.glb", solved.glb(targets)?),
    ];
    let mut out = Vec::new();
    for (name, bytes) in files {
        let p = dir.join(name);
        formats::write_atomic(&p, &bytes).map_err(|e| file_err(&p, e.to_string()))?;
        out.push(p);
    }
    Ok(out)
}
