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
        let offset = bin.len();
        bin.extend_from_slice(bytes);
        pad4(bin, 0);
        views.push(if target == 0 {
            json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len()})
        } else {
            json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target})
        });
        views.len() - 1
    };
    let minmax = |p: &[f32]| {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for c in p.chunks_exact(3) {
            for k in 0..3 {
                lo[k] = lo[k].min(c[k]);
                hi[k] = hi[k].max(c[k]);
            }
        }
        (lo, hi)
    };
    let f32_bytes = |p: &[f32]| p.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let (lo, hi) = minmax(base);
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
        let (lo, hi) = minmax(&delta);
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
    let mut js = serde_json::to_vec(&gltf).map_err(|e| bad(e.to_string()))?;
    pad4(&mut js, b' ');
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    Ok(out)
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
    let bytes = encode(verts, frames, faces, fps, audio)?;
    let tmp = path.with_extension("glb.tmp");
    let err = |e: std::io::Error| RenderError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    std::fs::write(&tmp, bytes).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}
