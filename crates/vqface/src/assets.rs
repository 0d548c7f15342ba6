//! The shipped assets (the synthetic FLAME-layout head, its regions, the synthetic corpus in
//! `data/`) and the small file helpers every command uses.

use std::path::{Path, PathBuf};

use flame::npy::NpyArray;
use flame::{FlameModel, Regions, synthetic};

use crate::bail;
use crate::error::{Context, Result};

/// Where the shipped synthetic assets live: `$VQFACE_DATA_DIR` when set (a binary copied
/// away from its checkout, e.g. into a container), else the `data/` of the checkout the
/// binary was built from.
pub fn data_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("VQFACE_DATA_DIR") {
        return PathBuf::from(d);
    }
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = crate_dir
        .parent()
        .and_then(Path::parent)
        .unwrap_or(crate_dir);
    root.join("data")
}

/// A `(n,)` shape vector from `.npy`: at most the model's `n_shape` finite numbers.
pub fn read_shape(path: &Path, n_shape: usize) -> Result<Vec<f32>> {
    let arr = NpyArray::read(path)?;
    arr.expect_shape(path, &[None])?;
    if arr.shape[0] > n_shape {
        bail!(
            "{}: {} shape components, the model has {n_shape}",
            path.display(),
            arr.shape[0],
        );
    }
    let v = arr
        .to_f32()
        .with_context(|| format!("{}: shape must be numbers", path.display()))?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        bail!("{}: non-finite shape value at element {i}", path.display());
    }
    Ok(v)
}

/// The FLAME shape of a generation: `path`'s coefficients (checked against `model`), or the
/// zero shape of the model's first (at most 300) components.
pub fn shape_or_default(path: Option<&Path>, model: &FlameModel) -> Result<Vec<f32>> {
    match path {
        Some(p) => read_shape(p, model.n_shape),
        None => Ok(zero_shape(model)),
    }
}

/// The zero shape: the model's first (at most 300, FLAME 2020's) shape components.
pub fn zero_shape(model: &FlameModel) -> Vec<f32> {
    vec![0.0; model.n_shape.min(300)]
}

/// Blendshape targets at `path` for `model`'s topology: refused when their vertex count is
/// not the model's.
pub fn load_targets(path: &Path, model: &FlameModel) -> Result<retarget::Targets> {
    let t = retarget::Targets::load(path)?;
    if t.n_verts() != model.n_verts {
        bail!(
            "{}: the targets have {} vertices, the FLAME model {}",
            path.display(),
            t.n_verts(),
            model.n_verts
        );
    }
    Ok(t)
}

pub fn default_model_path() -> PathBuf {
    data_dir().join(format!("{}.npz", synthetic::STEM))
}

/// Writes a whole output file atomically (a temporary file, then a rename); the error names
/// the file.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    formats::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Creates the folder an output file goes into.
pub fn ensure_parent(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

/// Loads a model, or the shipped synthetic head when `path` is `None`.
pub fn load_flame(path: Option<&Path>) -> Result<FlameModel> {
    let p = path
        .map(Path::to_path_buf)
        .unwrap_or_else(default_model_path);
    if path.is_none() && !p.exists() {
        bail!(
            "{}: the synthetic head is missing; point VQFACE_DATA_DIR at a copy of the \
             repository's data/, or regenerate it there with `cargo run --release -p cli -- \
             synthetic-head --out {}`",
            p.display(),
            data_dir().display()
        );
    }
    let m = flame::load(&p)?;
    if path.is_none() {
        eprintln!(
            "model: {} (SYNTHETIC FLAME-layout head, not FLAME)",
            p.display()
        );
    }
    Ok(m)
}

/// Render colours for a head whose region files lie beside it (`<stem>_mouth_cavity.txt`,
/// `_lower_teeth_line.txt`, `_left_eyeball.txt`, `_right_eyeball.txt`, `_lips.txt`, as the
/// synthetic head ships them): skin, redder lips, a dark mouth with a teeth line, white
/// eyeballs with an iris. `None` where the files are absent (a real FLAME model has none):
/// frames are then uniform skin, which is only cosmetic.
pub fn face_paint(model: &FlameModel, path: Option<&Path>) -> Option<Vec<[f32; 3]>> {
    let stem = match path {
        Some(p) => p.with_extension(""),
        None => data_dir().join(synthetic::STEM),
    };
    let read = |name: &str| {
        Regions::read_index_file(
            &PathBuf::from(format!("{}_{name}.txt", stem.display())),
            model.n_verts,
        )
        .ok()
    };
    let (cavity, teeth) = (read("mouth_cavity")?, read("lower_teeth_line")?);
    let eyes = [read("left_eyeball")?, read("right_eyeball")?];
    let lips = read("lips").unwrap_or_default();
    let mut paint = vec![render::SKIN; model.n_verts];
    let at = |v: usize, c: usize| model.v_template[v * 3 + c];
    // The red of the lips fades out over an ellipse around the mouth's centre (the region
    // itself is a box that includes skin).
    if !lips.is_empty() {
        let mean = |c: usize| lips.iter().map(|&v| at(v, c)).sum::<f32>() / lips.len() as f32;
        let (cx, cy) = (mean(0), mean(1));
        let half_w = lips
            .iter()
            .map(|&v| (at(v, 0) - cx).abs())
            .fold(0.0f32, f32::max);
        let half_h = lips
            .iter()
            .map(|&v| (at(v, 1) - cy).abs())
            .fold(0.0f32, f32::max);
        for &v in &lips {
            let e = ((at(v, 0) - cx) / (0.95 * half_w)).powi(2)
                + ((at(v, 1) - cy) / (0.8 * half_h)).powi(2);
            let w = 1.0 - ((e - 0.55) / 0.45).clamp(0.0, 1.0);
            let lip = [0.72, 0.42, 0.40];
            paint[v] = std::array::from_fn(|c| render::SKIN[c] + (lip[c] - render::SKIN[c]) * w);
        }
    }
    for &v in &cavity {
        paint[v] = [0.20, 0.06, 0.06];
    }
    for &v in &teeth {
        paint[v] = [0.50, 0.44, 0.40];
    }
    for eye in &eyes {
        if eye.is_empty() {
            continue;
        }
        let n = eye.len() as f32;
        let cx = eye.iter().map(|&v| at(v, 0)).sum::<f32>() / n;
        let cy = eye.iter().map(|&v| at(v, 1)).sum::<f32>() / n;
        let r = eye
            .iter()
            .map(|&v| (at(v, 0) - cx).hypot(at(v, 1) - cy))
            .fold(0.0f32, f32::max);
        for &v in eye {
            let d = (at(v, 0) - cx).hypot(at(v, 1) - cy) / r.max(1e-6);
            paint[v] = if d < 0.22 {
                [0.05, 0.04, 0.04]
            } else if d < 0.5 {
                [0.32, 0.22, 0.14]
            } else {
                [0.93, 0.92, 0.90]
            };
        }
    }
    Some(paint)
}

/// The synthetic head's index file of region `name` (`lips`, `upper_face`, …) in data/.
pub fn synthetic_region(name: &str) -> PathBuf {
    data_dir().join(format!("{}_{name}.txt", synthetic::STEM))
}

/// Lip and upper-face vertex regions: the given index files, or the synthetic head's.
pub fn regions(
    lips: Option<&Path>,
    upper: Option<&Path>,
    n_verts: usize,
) -> Result<(Vec<usize>, Vec<usize>)> {
    let lips = lips
        .map(Path::to_path_buf)
        .unwrap_or_else(|| synthetic_region("lips"));
    let upper = upper
        .map(Path::to_path_buf)
        .unwrap_or_else(|| synthetic_region("upper_face"));
    Ok((
        Regions::read_index_file(&lips, n_verts)?,
        Regions::read_index_file(&upper, n_verts)?,
    ))
}

/// `params` `(frames, 103)` as a FLAME rig `.glb` (`generate`'s `face.glb`, the server's
/// `format=glb`).
pub fn rig_glb(
    model: &FlameModel,
    shape: &[f32],
    params: &[f32],
    frames: usize,
    audio: Option<&str>,
) -> Result<Vec<u8>> {
    with_rig(model, shape, params, frames, |mesh, anim| {
        render::glb::encode_rig(mesh, anim, audio)
    })
}

/// [`rig_glb`] written to `path` as it is encoded (no copy of the file's bytes in memory).
pub fn write_rig_glb(
    path: &Path,
    model: &FlameModel,
    shape: &[f32],
    params: &[f32],
    frames: usize,
    audio: Option<&str>,
) -> Result<()> {
    with_rig(model, shape, params, frames, |mesh, anim| {
        render::glb::write_rig(path, mesh, anim, audio)
    })
}

/// The rig of `model` with `shape` and the animation of `params`, given to `encode`.
fn with_rig<T>(
    model: &FlameModel,
    shape: &[f32],
    params: &[f32],
    frames: usize,
    encode: impl FnOnce(
        &render::glb::SkinnedMesh,
        &render::glb::RigAnimation,
    ) -> std::result::Result<T, render::RenderError>,
) -> Result<T> {
    let rig = flame::rig::Rig::new(model, shape)?;
    let (weights, jaw) = flame::rig::Rig::animation(params);
    Ok(encode(
        &render::glb::SkinnedMesh {
            base: &rig.base,
            faces: &model.faces,
            targets: &rig.targets,
            target_names: &rig.target_names,
            joints: &rig.joints,
            parents: &rig.parents,
            joint_names: &rig.joint_names,
            weights: &rig.weights,
        },
        &render::glb::RigAnimation {
            fps: corpus::FPS as f64,
            frames,
            morph_weights: &weights,
            rotations: vec![(flame::model::JAW_JOINT, &jaw)],
        },
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_head_is_painted_from_its_regions() {
        let model = load_flame(None).unwrap();
        let paint = face_paint(&model, None).expect("the shipped head has its region files");
        let stem = data_dir().join(synthetic::STEM);
        let read = |name: &str| {
            Regions::read_index_file(
                &PathBuf::from(format!("{}_{name}.txt", stem.display())),
                model.n_verts,
            )
            .unwrap()
        };
        let dark = |c: [f32; 3]| c.iter().sum::<f32>() < 1.0;
        let teeth = read("lower_teeth_line");
        assert!(
            read("mouth_cavity")
                .iter()
                .filter(|v| !teeth.contains(v))
                .all(|&v| dark(paint[v]))
        );
        for eye in ["left_eyeball", "right_eyeball"] {
            let e = read(eye);
            assert!(e.iter().any(|&v| paint[v][0] > 0.9), "{eye}: white");
            assert!(e.iter().any(|&v| dark(paint[v])), "{eye}: pupil");
        }
        // Lips: red at the slit's centre, skin at the region's box corners.
        let lips = read("lips");
        let red = |c: [f32; 3]| c[0] - c[2];
        let most = lips.iter().map(|&v| red(paint[v])).fold(0.0f32, f32::max);
        assert!(most > red(render::SKIN) + 0.05);
        assert!(lips.iter().any(|&v| paint[v] == render::SKIN));
        // A model without region files is not painted.
        let dir = tempfile::tempdir().unwrap();
        assert!(face_paint(&model, Some(&dir.path().join("model.npz"))).is_none());
    }
}
