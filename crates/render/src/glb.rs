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
    let (js, total) = json_chunk(gltf, bin.len())?;
    let mut out = Vec::with_capacity(total);
    write_chunks(&mut out, &js, total, bin).expect("writing to a vector cannot fail");
    Ok(out)
}

/// The JSON chunk (space-padded) and the container's total length, checked to fit a .glb.
fn json_chunk(gltf: &serde_json::Value, bin: usize) -> Result<(Vec<u8>, usize), RenderError> {
    let bad = |reason: String| RenderError::Input {
        what: "glb export".into(),
        reason,
    };
    let mut js = serde_json::to_vec(gltf).map_err(|e| bad(e.to_string()))?;
    pad4(&mut js, b' ');
    let total = 12 + 8 + js.len() + 8 + bin;
    if total > u32::MAX as usize {
        return Err(bad(format!(
            "{total} bytes exceed the 4 GiB a .glb can hold"
        )));
    }
    Ok((js, total))
}

/// Header, JSON chunk and BIN chunk written to `w` as they are, so a file gets no copy of
/// the binary chunk (an hour's rig is 48 MB).
fn write_chunks(
    w: &mut impl std::io::Write,
    js: &[u8],
    total: usize,
    bin: &[u8],
) -> std::io::Result<()> {
    w.write_all(b"glTF")?;
    w.write_all(&2u32.to_le_bytes())?;
    w.write_all(&(total as u32).to_le_bytes())?;
    w.write_all(&(js.len() as u32).to_le_bytes())?;
    w.write_all(b"JSON")?;
    w.write_all(js)?;
    w.write_all(&(bin.len() as u32).to_le_bytes())?;
    w.write_all(b"BIN\0")?;
    w.write_all(bin)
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
    let mut bin = Bin::default();
    bin.vec3(base, 34962);
    bin.indices(faces);
    let mut targets = Vec::new();
    for f in 0..frames {
        let delta: Vec<f32> = verts[f * v * 3..(f + 1) * v * 3]
            .iter()
            .zip(base)
            .map(|(a, b)| a - b)
            .collect();
        targets.push(json!({"POSITION": bin.vec3(&delta, 34962)}));
    }
    // The animation: keyframe k at k / fps shows frame k (weight 1 on its target), linearly
    // blended between keys; a last key at frames / fps holds the last frame, so the clip lasts
    // exactly as long as the audio.
    let keys = frames + 1;
    let mut weights = vec![0.0f32; keys * frames];
    for k in 0..keys {
        weights[k * frames + k.min(frames - 1)] = 1.0;
    }
    let time_accessor = bin.times(keys, fps);
    let weight_accessor = bin.push(
        &f32_bytes(&weights),
        0,
        json!({"componentType": 5126, "count": keys * frames, "type": "SCALAR"}),
    );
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
        "materials": [MATERIAL.clone()],
        "buffers": [{"byteLength": bin.bytes.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
        "extras": {"vqface": {"fps": fps, "frames": frames, "audio": audio}}
    });
    container(&gltf, &bin.bytes)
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
    let (gltf, bin) = rig_gltf(mesh, anim, audio)?;
    container(&gltf, &bin)
}

/// [`encode_rig`] written to `path` (atomically) as it is encoded, without the bytes of the
/// whole file held beside its binary chunk.
pub fn write_rig(
    path: &Path,
    mesh: &SkinnedMesh,
    anim: &RigAnimation,
    audio: Option<&str>,
) -> Result<(), RenderError> {
    let (gltf, bin) = rig_gltf(mesh, anim, audio)?;
    let (js, total) = json_chunk(&gltf, bin.len())?;
    formats::write_atomic_with(path, |w| write_chunks(w, &js, total, &bin)).map_err(|e| {
        RenderError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    })
}

/// The rig's glTF document and its binary chunk.
fn rig_gltf(
    mesh: &SkinnedMesh,
    anim: &RigAnimation,
    audio: Option<&str>,
) -> Result<(serde_json::Value, Vec<u8>), RenderError> {
    check_rig(mesh, anim)?;
    let (j, m) = (mesh.joints.len(), mesh.targets.len());
    let mut bin = Bin::default();
    let pos = bin.vec3(mesh.base, 34962);
    let ind = bin.indices(mesh.faces);
    let mut attributes = skin_attributes(&mut bin, mesh);
    attributes["POSITION"] = json!(pos);
    let targets: Vec<_> = (mesh.targets.iter())
        .map(|t| json!({"POSITION": bin.vec3(t, 34962)}))
        .collect();
    // Inverse bind matrices: translation by −J (the rest pose has no rotation), column-major.
    let mut ibm = Vec::with_capacity(j * 16);
    for p in mesh.joints {
        ibm.extend_from_slice(&[
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -p[0], -p[1], -p[2], 1.0,
        ]);
    }
    let ibm_a = bin.push(
        &f32_bytes(&ibm),
        0,
        json!({"componentType": 5126, "count": j, "type": "MAT4"}),
    );
    let (samplers, channels) = rig_animation(&mut bin, anim, m);
    let (nodes, roots) = joint_nodes(mesh);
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
        "materials": [MATERIAL.clone()],
        "buffers": [{"byteLength": bin.bytes.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
        "extras": {"vqface": {"fps": anim.fps, "frames": anim.frames, "audio": audio, "rig": true}}
    });
    Ok((gltf, bin.bytes))
}

/// The skin material of both exports.
static MATERIAL: std::sync::LazyLock<serde_json::Value> = std::sync::LazyLock::new(
    || json!({"pbrMetallicRoughness": {"baseColorFactor": [0.80, 0.68, 0.58, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.7}, "doubleSided": true}),
);

/// Refuses a rig whose parts do not fit together, naming the first misfit.
fn check_rig(mesh: &SkinnedMesh, anim: &RigAnimation) -> Result<(), RenderError> {
    let bad = |reason: String| {
        Err(RenderError::Input {
            what: "glb rig export".into(),
            reason,
        })
    };
    let v = mesh.base.len() / 3;
    let j = mesh.joints.len();
    let m = mesh.targets.len();
    let frames = anim.frames;
    if v == 0 || mesh.base.len() != v * 3 {
        return bad(format!("{} base values is not (V, 3)", mesh.base.len()));
    }
    if (mesh.faces.iter()).any(|f| f.iter().any(|&i| i as usize >= v)) {
        return bad("a face indexes past the vertices".into());
    }
    if mesh.targets.iter().any(|t| t.len() != v * 3) || mesh.target_names.len() != m {
        return bad("every morph target must be (V, 3) and named".into());
    }
    let sized = mesh.parents.len() == j && mesh.joint_names.len() == j;
    if j == 0 || !sized || mesh.weights.len() != v * j {
        return bad(format!(
            "{j} joints need {j} parents and names and {v} × {j} weights"
        ));
    }
    if (mesh.parents.iter().enumerate()).any(|(i, p)| p.is_some_and(|p| p >= i)) {
        return bad("joint parents must come before their children".into());
    }
    if frames == 0 || !(anim.fps.is_finite() && anim.fps > 0.0) {
        return bad(format!("{frames} frames at {} fps", anim.fps));
    }
    if anim.morph_weights.len() != frames * m {
        return bad(format!(
            "{} morph weights is not {frames} frames × {m} targets",
            anim.morph_weights.len()
        ));
    }
    for (joint, r) in &anim.rotations {
        if *joint >= j || r.len() != frames * 4 {
            return bad(format!(
                "rotations of joint {joint}: need {frames} × 4 values"
            ));
        }
    }
    Ok(())
}

/// The binary chunk under construction, with its buffer views and accessors.
#[derive(Default)]
struct Bin {
    bytes: Vec<u8>,
    views: Vec<serde_json::Value>,
    accessors: Vec<serde_json::Value>,
}

impl Bin {
    /// Appends what `write` writes as a view (`target` 0: none), 4-byte aligned, read by
    /// `accessor` (its `bufferView` filled in); the accessor's index.
    fn view(
        &mut self,
        target: u32,
        mut accessor: serde_json::Value,
        write: impl FnOnce(&mut Vec<u8>),
    ) -> usize {
        let offset = self.bytes.len();
        write(&mut self.bytes);
        let len = self.bytes.len() - offset;
        pad4(&mut self.bytes, 0);
        let mut view = json!({"buffer": 0, "byteOffset": offset, "byteLength": len});
        if target != 0 {
            view["target"] = json!(target);
        }
        self.views.push(view);
        accessor["bufferView"] = json!(self.views.len() - 1);
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    /// Appends `bytes` as a view read by `accessor`.
    fn push(&mut self, bytes: &[u8], target: u32, accessor: serde_json::Value) -> usize {
        self.view(target, accessor, |b| b.extend_from_slice(bytes))
    }

    /// The floats of `parts`, one after another, as one view (no target) read by `accessor`:
    /// written straight into the buffer, reserved first (no copy, no regrowth).
    fn floats(&mut self, parts: &[&[f32]], accessor: serde_json::Value) -> usize {
        let n: usize = parts.iter().map(|p| p.len() * 4).sum();
        self.view(0, accessor, |b| {
            b.reserve_exact(n + 3);
            for p in parts {
                b.extend(p.iter().flat_map(|x| x.to_le_bytes()));
            }
        })
    }

    /// `V × 3` floats as a VEC3 accessor with their bounds.
    fn vec3(&mut self, values: &[f32], target: u32) -> usize {
        let (lo, hi) = crate::bounds(values);
        let count = values.len() / 3;
        let accessor =
            json!({"componentType": 5126, "count": count, "type": "VEC3", "min": lo, "max": hi});
        self.push(&f32_bytes(values), target, accessor)
    }

    /// Triangle indices as unsigned ints.
    fn indices(&mut self, faces: &[[u32; 3]]) -> usize {
        let idx: Vec<u8> = faces
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect();
        let accessor = json!({"componentType": 5125, "count": faces.len() * 3, "type": "SCALAR"});
        self.push(&idx, 34963, accessor)
    }

    /// Key times `k / fps` for `keys` keys, with their bounds.
    fn times(&mut self, keys: usize, fps: f64) -> usize {
        let times: Vec<f32> = (0..keys).map(|k| (k as f64 / fps) as f32).collect();
        let accessor = json!({"componentType": 5126, "count": keys, "type": "SCALAR",
                              "min": [times[0]], "max": [times[keys - 1]]});
        self.push(&f32_bytes(&times), 0, accessor)
    }
}

/// The skin's vertex attributes: joints in sets of four (`JOINTS_n` as unsigned shorts,
/// `WEIGHTS_n` as floats).
fn skin_attributes(bin: &mut Bin, mesh: &SkinnedMesh) -> serde_json::Value {
    let (v, j) = (mesh.base.len() / 3, mesh.joints.len());
    let mut attributes = json!({});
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
        let vec4 = |ty: u32| json!({"componentType": ty, "count": v, "type": "VEC4"});
        let ja = bin.push(&joints_b, 34962, vec4(5123));
        let wa = bin.push(&f32_bytes(&weights_f), 34962, vec4(5126));
        attributes[format!("JOINTS_{set}")] = json!(ja);
        attributes[format!("WEIGHTS_{set}")] = json!(wa);
    }
    attributes
}

/// The animation's samplers and channels: the morph weights on node 0 and each animated
/// joint's rotation, keyed at `k / fps` with a last key holding the last frame.
fn rig_animation(
    bin: &mut Bin,
    anim: &RigAnimation,
    m: usize,
) -> (Vec<serde_json::Value>, Vec<serde_json::Value>) {
    let frames = anim.frames;
    let keys = frames + 1;
    let time_a = bin.times(keys, anim.fps);
    // The last frame once more (the key at the clip's end), written without a copy.
    let weights = [anim.morph_weights, &anim.morph_weights[(frames - 1) * m..]];
    let weight_a = bin.floats(
        &weights,
        json!({"componentType": 5126, "count": keys * m, "type": "SCALAR"}),
    );
    let mut samplers =
        vec![json!({"input": time_a, "output": weight_a, "interpolation": "LINEAR"})];
    let mut channels = vec![json!({"sampler": 0, "target": {"node": 0, "path": "weights"}})];
    for (joint, r) in &anim.rotations {
        let qa = bin.floats(
            &[r, &r[(frames - 1) * 4..]],
            json!({"componentType": 5126, "count": keys, "type": "VEC4"}),
        );
        samplers.push(json!({"input": time_a, "output": qa, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": joint + 1, "path": "rotation"}}));
    }
    (samplers, channels)
}

/// The nodes (0 the mesh, 1 + i joint i, translated to its rest position relative to its
/// parent) and the root joints' node indices.
fn joint_nodes(mesh: &SkinnedMesh) -> (Vec<serde_json::Value>, Vec<usize>) {
    let j = mesh.joints.len();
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
    (nodes, roots)
}

/// Writes bytes atomically (temporary file, then rename).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), RenderError> {
    formats::write_atomic(path, bytes).map_err(|e| RenderError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}
