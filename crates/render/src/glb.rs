//! Binary glTF 2.0 (`.glb`) export of a vertex sequence: the first frame as the mesh and every
//! frame as a morph target (position deltas), animated by a morph-weight animation at the frame
//! rate (so standard glTF viewers play it), with the frame rate in `extras`. The browser viewer
//! in `viewer/` plays it in sync with its audio.

use std::path::Path;

use serde_json::json;

use crate::RenderError;

fn pad4(buf: &mut Vec<u8>, byte: u8) {
    while !buf.len().is_multiple_of(4) {
        buf.push(byte);
    }
}

fn f32_bytes(p: &[f32]) -> Vec<u8> {
    p.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The GLB container: header, JSON chunk (space-padded), BIN chunk.
fn container(gltf: &serde_json::Value, bin: &[u8]) -> Result<Vec<u8>, RenderError> {
    let bad = |reason: String| RenderError::Input {
        what: "glb export".into(),
        reason,
    };
    let mut js = serde_json::to_vec(gltf).map_err(|e| bad(e.to_string()))?;
    pad4(&mut js, b' ');
    let total = 12 + 8 + js.len() + 8 + bin.len();
    if total > u32::MAX as usize {
        return Err(bad(format!(
            "{total} bytes exceed the 4 GiB a .glb can hold"
        )));
    }
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    Ok(out)
}

/// Encodes `frames × V × 3` vertices with `faces` as GLB bytes.
pub fn encode(
    verts: &[f32],
    frames: usize,
    faces: &[[u32; 3]],
    fps: f64,
    audio: Option<&str>,
) -> Result<Vec<u8>, RenderError> {
    let bad = |reason: String| RenderError::Input {
        what: "glb export".into(),
        reason,
    };
    if frames == 0 || !verts.len().is_multiple_of(frames * 3) {
        return Err(bad(format!(
            "{} values is not {frames} frames of (V, 3)",
            verts.len()
        )));
    }
    let v = verts.len() / (frames * 3);
    if faces.iter().any(|f| f.iter().any(|&i| i as usize >= v)) {
        return Err(bad("a face indexes past the vertices".into()));
    }
    let base = &verts[..v * 3];
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut push_view = |bin: &mut Vec<u8>, bytes: &[u8], target: u32| -> usize {
        views.push(append_view(bin, bytes, target));
        views.len() - 1
    };
    let (lo, hi) = crate::bounds(base);
    let pv = push_view(&mut bin, &f32_bytes(base), 34962);
    accessors.push(json!({"bufferView": pv, "componentType": 5126, "count": v, "type": "VEC3", "min": lo, "max": hi}));
    let idx: Vec<u8> = faces
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let iv = push_view(&mut bin, &idx, 34963);
    accessors.push(json!({"bufferView": iv, "componentType": 5125, "count": faces.len() * 3, "type": "SCALAR"}));
    let mut targets = Vec::new();
    for f in 0..frames {
        let delta: Vec<f32> = verts[f * v * 3..(f + 1) * v * 3]
            .iter()
            .zip(base)
            .map(|(a, b)| a - b)
            .collect();
        let (lo, hi) = crate::bounds(&delta);
        let dv = push_view(&mut bin, &f32_bytes(&delta), 34962);
        accessors.push(json!({"bufferView": dv, "componentType": 5126, "count": v, "type": "VEC3", "min": lo, "max": hi}));
        targets.push(json!({"POSITION": accessors.len() - 1}));
    }
    // The animation: keyframe k at k / fps shows frame k (weight 1 on its target), linearly
    // blended between keys; a last key at frames / fps holds the last frame, so the clip lasts
    // exactly as long as the audio.
    let keys = frames + 1;
    let times: Vec<f32> = (0..keys).map(|k| (k as f64 / fps) as f32).collect();
    let mut weights = vec![0.0f32; keys * frames];
    for k in 0..keys {
        weights[k * frames + k.min(frames - 1)] = 1.0;
    }
    let tv = push_view(&mut bin, &f32_bytes(&times), 0);
    accessors.push(
        json!({"bufferView": tv, "componentType": 5126, "count": keys, "type": "SCALAR",
                          "min": [times[0]], "max": [times[keys - 1]]}),
    );
    let time_accessor = accessors.len() - 1;
    let wv = push_view(&mut bin, &f32_bytes(&weights), 0);
    accessors.push(
        json!({"bufferView": wv, "componentType": 5126, "count": keys * frames, "type": "SCALAR"}),
    );
    let weight_accessor = accessors.len() - 1;
    let gltf = json!({
        "animations": [{
            "name": "talking",
            "samplers": [{"input": time_accessor, "output": weight_accessor, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
        }],
        "asset": {"version": "2.0", "generator": "vqface"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "face"}],
        "meshes": [{
            "name": "face",
            "primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "targets": targets,
                            "material": 0}],
            "weights": vec![0.0; frames],
            "extras": {"targetNames": (0..frames).map(|i| format!("frame_{i}")).collect::<Vec<_>>()}
        }],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.80, 0.68, 0.58, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.7}, "doubleSided": true}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
        "extras": {"vqface": {"fps": fps, "frames": frames, "audio": audio}}
    });
    container(&gltf, &bin)
}

/// Writes a `.glb` atomically.
pub fn write(
    path: &Path,
    verts: &[f32],
    frames: usize,
    faces: &[[u32; 3]],
    fps: f64,
    audio: Option<&str>,
) -> Result<(), RenderError> {
    write_bytes(path, &encode(verts, frames, faces, fps, audio)?)
}

/// A skinned mesh with morph targets: what [`encode_rig`] animates. Plain arrays, so this
/// crate needs nothing of FLAME (`flame::rig::Rig` fills it).
/// Appends `bytes` to the binary chunk (4-byte aligned) and returns its buffer view
/// (`target` 0: none, e.g. animation data).
fn append_view(bin: &mut Vec<u8>, bytes: &[u8], target: u32) -> serde_json::Value {
    let offset = bin.len();
    bin.extend_from_slice(bytes);
    pad4(bin, 0);
    if target == 0 {
        json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len()})
    } else {
        json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target})
    }
}

pub struct SkinnedMesh<'a> {
    /// Base positions `V × 3`.
    pub base: &'a [f32],
    pub faces: &'a [[u32; 3]],
    /// Morph targets, each `V × 3` position deltas, with names.
    pub targets: &'a [Vec<f32>],
    pub target_names: &'a [String],
    /// Rest joint positions `J × 3`, parents (a tree, parents before children) and names.
    pub joints: &'a [[f32; 3]],
    pub parents: &'a [Option<usize>],
    pub joint_names: &'a [String],
    /// Skinning weights `V × J`, each row summing to 1.
    pub weights: &'a [f32],
}

/// Per-frame animation of a [`SkinnedMesh`]: morph weights `frames × M` and, for some
/// joints, local rotations `frames × 4` (quaternions `x, y, z, w`, about the rest pose).
pub struct RigAnimation<'a> {
    pub fps: f64,
    pub frames: usize,
    pub morph_weights: &'a [f32],
    pub rotations: Vec<(usize, &'a [f32])>,
}

/// Encodes a skinned, morph-targeted mesh and its animation as GLB bytes: one mesh node with a
/// skin, one node per joint (translated to its rest position relative to its parent), morph
/// targets named in `extras.targetNames`, and one animation with a `weights` channel and a
/// `rotation` channel per animated joint, keyed at `k / fps` with a last key at `frames / fps`
/// holding the last frame. The file grows with frames × (M + 4 per animated joint) numbers,
/// not with frames × vertices.
pub fn encode_rig(
    mesh: &SkinnedMesh,
    anim: &RigAnimation,
    audio: Option<&str>,
) -> Result<Vec<u8>, RenderError> {
    let bad = |reason: String| RenderError::Input {
        what: "glb rig export".into(),
        reason,
    };
    let v = mesh.base.len() / 3;
    let j = mesh.joints.len();
    let m = mesh.targets.len();
    let frames = anim.frames;
    if v == 0 || mesh.base.len() != v * 3 {
        return Err(bad(format!(
            "{} base values is not (V, 3)",
            mesh.base.len()
        )));
    }
    if mesh
        .faces
        .iter()
        .any(|f| f.iter().any(|&i| i as usize >= v))
    {
        return Err(bad("a face indexes past the vertices".into()));
    }
    if mesh.targets.iter().any(|t| t.len() != v * 3) || mesh.target_names.len() != m {
        return Err(bad("every morph target must be (V, 3) and named".into()));
    }
    if j == 0
        || mesh.parents.len() != j
        || mesh.joint_names.len() != j
        || mesh.weights.len() != v * j
    {
        return Err(bad(format!(
            "{j} joints need {j} parents and names and {v} × {j} weights"
        )));
    }
    if mesh
        .parents
        .iter()
        .enumerate()
        .any(|(i, p)| p.is_some_and(|p| p >= i))
    {
        return Err(bad("joint parents must come before their children".into()));
    }
    if frames == 0 || !(anim.fps.is_finite() && anim.fps > 0.0) {
        return Err(bad(format!("{frames} frames at {} fps", anim.fps)));
    }
    if anim.morph_weights.len() != frames * m {
        return Err(bad(format!(
            "{} morph weights is not {frames} frames × {m} targets",
            anim.morph_weights.len()
        )));
    }
    for (joint, r) in &anim.rotations {
        if *joint >= j || r.len() != frames * 4 {
            return Err(bad(format!(
                "rotations of joint {joint}: need {frames} × 4 values"
            )));
        }
    }
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors: Vec<serde_json::Value> = Vec::new();
    let mut push = |bin: &mut Vec<u8>, bytes: &[u8], target: u32, accessor: serde_json::Value| {
        views.push(append_view(bin, bytes, target));
        let mut a = accessor;
        a["bufferView"] = json!(views.len() - 1);
        accessors.push(a);
        accessors.len() - 1
    };
    let (lo, hi) = crate::bounds(mesh.base);
    let pos = push(
        &mut bin,
        &f32_bytes(mesh.base),
        34962,
        json!({"componentType": 5126, "count": v, "type": "VEC3", "min": lo, "max": hi}),
    );
    let idx: Vec<u8> = mesh
        .faces
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let ind = push(
        &mut bin,
        &idx,
        34963,
        json!({"componentType": 5125, "count": mesh.faces.len() * 3, "type": "SCALAR"}),
    );
    // Skin: joints in sets of four (JOINTS_n as unsigned shorts, WEIGHTS_n as floats).
    let mut attributes = json!({"POSITION": pos});
    for set in 0..j.div_ceil(4) {
        let mut joints_b = Vec::with_capacity(v * 8);
        let mut weights_f = Vec::with_capacity(v * 4);
        for vi in 0..v {
            for slot in 0..4 {
                let jj = set * 4 + slot;
                let w = if jj < j {
                    mesh.weights[vi * j + jj]
                } else {
                    0.0
                };
                // A zero weight points at joint 0: glTF's validator warns of a joint used with
                // weight zero (ACCESSOR_JOINTS_USED_ZERO_WEIGHT) otherwise.
                let index = if w != 0.0 { jj as u16 } else { 0 };
                joints_b.extend_from_slice(&index.to_le_bytes());
                weights_f.push(w);
            }
        }
        let ja = push(
            &mut bin,
            &joints_b,
            34962,
            json!({"componentType": 5123, "count": v, "type": "VEC4"}),
        );
        let wa = push(
            &mut bin,
            &f32_bytes(&weights_f),
            34962,
            json!({"componentType": 5126, "count": v, "type": "VEC4"}),
        );
        attributes[format!("JOINTS_{set}")] = json!(ja);
        attributes[format!("WEIGHTS_{set}")] = json!(wa);
    }
    let mut targets = Vec::new();
    for t in mesh.targets {
        let (lo, hi) = crate::bounds(t);
        let a = push(
            &mut bin,
            &f32_bytes(t),
            34962,
            json!({"componentType": 5126, "count": v, "type": "VEC3", "min": lo, "max": hi}),
        );
        targets.push(json!({"POSITION": a}));
    }
    // Inverse bind matrices: translation by −J (the rest pose has no rotation), column-major.
    let mut ibm = Vec::with_capacity(j * 16);
    for p in mesh.joints {
        ibm.extend_from_slice(&[
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -p[0], -p[1], -p[2], 1.0,
        ]);
    }
    let ibm_a = push(
        &mut bin,
        &f32_bytes(&ibm),
        0,
        json!({"componentType": 5126, "count": j, "type": "MAT4"}),
    );
    // Animation keys: frame k at k / fps, and a last key holding the last frame.
    let keys = frames + 1;
    let times: Vec<f32> = (0..keys).map(|k| (k as f64 / anim.fps) as f32).collect();
    let time_a = push(
        &mut bin,
        &f32_bytes(&times),
        0,
        json!({"componentType": 5126, "count": keys, "type": "SCALAR",
               "min": [times[0]], "max": [times[keys - 1]]}),
    );
    let mut weights = anim.morph_weights.to_vec();
    weights.extend_from_slice(&anim.morph_weights[(frames - 1) * m..]);
    let weight_a = push(
        &mut bin,
        &f32_bytes(&weights),
        0,
        json!({"componentType": 5126, "count": keys * m, "type": "SCALAR"}),
    );
    let mut samplers =
        vec![json!({"input": time_a, "output": weight_a, "interpolation": "LINEAR"})];
    let mut channels = vec![json!({"sampler": 0, "target": {"node": 0, "path": "weights"}})];
    for (joint, r) in &anim.rotations {
        let mut q = r.to_vec();
        q.extend_from_slice(&r[(frames - 1) * 4..]);
        let qa = push(
            &mut bin,
            &f32_bytes(&q),
            0,
            json!({"componentType": 5126, "count": keys, "type": "VEC4"}),
        );
        samplers.push(json!({"input": time_a, "output": qa, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": joint + 1, "path": "rotation"}}));
    }
    // Nodes: 0 the mesh, 1 + i joint i.
    let mut nodes = vec![json!({"mesh": 0, "skin": 0, "name": "face"})];
    for (i, p) in mesh.joints.iter().enumerate() {
        let rel = match mesh.parents[i] {
            Some(par) => {
                let q = mesh.joints[par];
                [p[0] - q[0], p[1] - q[1], p[2] - q[2]]
            }
            None => *p,
        };
        let children: Vec<usize> = (0..j)
            .filter(|&c| mesh.parents[c] == Some(i))
            .map(|c| c + 1)
            .collect();
        let mut n = json!({"name": mesh.joint_names[i], "translation": rel});
        if !children.is_empty() {
            n["children"] = json!(children);
        }
        nodes.push(n);
    }
    let roots: Vec<usize> = (0..j)
        .filter(|&i| mesh.parents[i].is_none())
        .map(|i| i + 1)
        .collect();
    let mut scene_nodes = vec![0];
    scene_nodes.extend(&roots);
    let gltf = json!({
        "asset": {"version": "2.0", "generator": "vqface"},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": nodes,
        "skins": [{"joints": (1..=j).collect::<Vec<_>>(), "inverseBindMatrices": ibm_a, "skeleton": roots[0]}],
        "meshes": [{
            "name": "face",
            "primitives": [{"attributes": attributes, "indices": ind, "targets": targets, "material": 0}],
            "weights": vec![0.0; m],
            "extras": {"targetNames": mesh.target_names}
        }],
        "animations": [{"name": "talking", "samplers": samplers, "channels": channels}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.80, 0.68, 0.58, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.7}, "doubleSided": true}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
        "extras": {"vqface": {"fps": anim.fps, "frames": frames, "audio": audio, "rig": true}}
    });
    container(&gltf, &bin)
}

/// Writes bytes atomically (temporary file, then rename).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), RenderError> {
    formats::write_atomic(path, bytes).map_err(|e| RenderError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}
