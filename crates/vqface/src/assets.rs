//! The shipped assets (the synthetic FLAME-layout head, its regions, the synthetic corpus in
//! `data/`) and the small file helpers every command uses.

use std::path::{Path, PathBuf};

use flame::npy::NpyArray;
use flame::{FlameModel, Regions, synthetic};

use crate::bail;
use crate::error::{Context, Result};

/// Where the shipped synthetic assets live.
pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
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
            "{}: the synthetic head is missing; regenerate it with `cargo run --release -p cli -- synthetic-head --out data`",
            p.display()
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

/// Lip and upper-face vertex regions: the given index files, or the synthetic head's.
pub fn regions(
    lips: Option<&Path>,
    upper: Option<&Path>,
    n_verts: usize,
) -> Result<(Vec<usize>, Vec<usize>)> {
    let stem = data_dir().join(synthetic::STEM);
    let lips = lips
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(format!("{}_lips.txt", stem.display())));
    let upper = upper
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(format!("{}_upper_face.txt", stem.display())));
    Ok((
        Regions::read_index_file(&lips, n_verts)?,
        Regions::read_index_file(&upper, n_verts)?,
    ))
}

/// A FLAME rig as `.glb` bytes animated by a `(frames, 103)` parameter sequence: the
/// expression components and the jaw's pose correctives as morph targets, the joints skinned,
/// the animation as weights and a jaw rotation per frame (25 fps), with the audio's name.
pub fn rig_glb(
    model: &FlameModel,
    shape: &[f32],
    params: &[f32],
    frames: usize,
    audio: Option<&str>,
) -> Result<Vec<u8>> {
    let rig = flame::rig::Rig::new(model, shape)?;
    let (weights, jaw) = flame::rig::Rig::animation(params);
    Ok(render::glb::encode_rig(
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
        audio,
    )?)
}
