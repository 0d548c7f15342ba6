//! Every kind of `.glb` the project writes passes the Khronos glTF validator with no error and
//! no warning: the rig `generate` and the server write, the blendshape rig `retarget` and
//! `generate --targets` write, and the morph-target-per-frame file of `render --glb` (the
//! viewer's). The rig gave 14,085 ACCESSOR_JOINTS_USED_ZERO_WEIGHT warnings before.

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::tensor::Device;

/// A few seconds of motion: jaw, a smile, a blink.
fn motion(frames: usize) -> Vec<f32> {
    let mut p = vec![0.0f32; frames * 103];
    for f in 0..frames {
        p[f * 103] = 0.8 * (f as f32 / 5.0).sin();
        p[f * 103 + 7] = (f as f32 / 9.0).cos().max(0.0);
        p[f * 103 + 100] = 0.15 * (f as f32 / 4.0).sin().abs();
    }
    p
}

/// The validator's report of `files`: (file, errors, warnings, first messages).
fn validate(files: &[PathBuf]) -> Vec<serde_json::Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/gltf_validate.mjs");
    let o = Command::new("node")
        .arg(script)
        .args(files)
        .output()
        .expect("node runs (tools/setup.sh installs it)");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "the validator did not run: {err}");
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn every_glb_written_is_validator_clean() {
    let dir = tempfile::tempdir().unwrap();
    let m = flame::load(e2e::data_dir().join("synthetic_flame_head.npz")).unwrap();
    let frames = 40;
    let p = motion(frames);
    let rig = dir.path().join("face.glb");
    // `generate` writes its rig as it encodes it: the bytes the server sends.
    let bytes = vqface::assets::rig_glb(&m, &[], &p, frames, Some("clip.wav")).unwrap();
    vqface::assets::write_rig_glb(&rig, &m, &[], &p, frames, Some("clip.wav")).unwrap();
    assert_eq!(std::fs::read(&rig).unwrap(), bytes);
    let neutral = dir.path().join("rig.glb");
    let zeros = vec![0.0f32; 103];
    std::fs::write(
        &neutral,
        vqface::assets::rig_glb(&m, &[], &zeros, 1, None).unwrap(),
    )
    .unwrap();

    let layer = flame::FlameLayer::new(&m, &Device::flex());
    let verts = layer.decode_sequence_host(&p, &[]).unwrap();
    let per_frame = dir.path().join("clip.glb");
    render::glb::write(&per_frame, &verts, frames, &m.faces, 25.0, Some("clip.wav")).unwrap();

    let targets = dir.path().join("targets");
    std::fs::create_dir_all(&targets).unwrap();
    flame::mesh::write_obj(&targets.join("neutral.obj"), &m.v_template, &m.faces).unwrap();
    for (i, name) in ["JawOpen", "MouthSmileLeft", "EyeBlinkLeft"]
        .iter()
        .enumerate()
    {
        let mut q = vec![0.0f32; 103];
        q[i] = 2.0;
        let v = layer.decode_sequence_host(&q, &[]).unwrap();
        flame::mesh::write_obj(&targets.join(format!("{name}.obj")), &v, &m.faces).unwrap();
    }
    let t = retarget::Targets::load(&targets).unwrap();
    let solved = retarget::Solver::new(&t, 0.0)
        .solve_sequence(&t, &verts, 25.0)
        .unwrap();
    let written = retarget::write_outputs(&solved, &t, &dir.path().join("bs")).unwrap();
    let blend = written
        .into_iter()
        .find(|p| p.extension().is_some_and(|e| e == "glb"))
        .unwrap();

    let files = vec![rig, neutral, per_frame, blend];
    let reports = validate(&files);
    assert_eq!(reports.len(), files.len());
    for r in reports {
        assert_eq!(r["errors"], 0, "{r}");
        assert_eq!(r["warnings"], 0, "{r}");
    }
}
