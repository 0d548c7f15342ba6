//! The rig `.glb` (`vqface::assets::rig_glb`, render's encoder on flame's rig) reproduces the
//! FLAME layer: its file, evaluated with glTF's own semantics
//! (morph targets, then linear blend skinning with node transforms and inverse bind
//! matrices), gives the vertices `FlameLayer` decodes, frame by frame.

use burn::tensor::Device;
use flame::FlameLayer;
use serde_json::Value;

fn chunk(glb: &[u8]) -> (Value, &[u8]) {
    let u32_at = |i: usize| u32::from_le_bytes(glb[i..i + 4].try_into().unwrap()) as usize;
    assert_eq!(&glb[0..4], b"glTF");
    let json_len = u32_at(12);
    let json: Value = serde_json::from_slice(&glb[20..20 + json_len]).unwrap();
    let bin_at = 20 + json_len;
    let bin_len = u32_at(bin_at);
    (json, &glb[bin_at + 8..bin_at + 8 + bin_len])
}

/// The bytes of an accessor's buffer view.
fn view<'b>(json: &Value, bin: &'b [u8], accessor: usize) -> &'b [u8] {
    let a = &json["accessors"][accessor];
    let view = &json["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
    let off = view["byteOffset"].as_u64().unwrap() as usize;
    &bin[off..off + view["byteLength"].as_u64().unwrap() as usize]
}

fn floats(json: &Value, bin: &[u8], accessor: usize) -> Vec<f32> {
    let b = view(json, bin, accessor).chunks_exact(4);
    b.map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn shorts(json: &Value, bin: &[u8], accessor: usize) -> Vec<u16> {
    let b = view(json, bin, accessor).chunks_exact(2);
    b.map(|b| u16::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

/// Rotation matrix (row-major) of a unit quaternion `[x, y, z, w]`.
fn quat_matrix(q: &[f32]) -> [[f64; 3]; 3] {
    let (x, y, z, w) = (q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

#[test]
fn rig_glb_reproduces_the_flame_layer() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data");
    let model = flame::loader::load(root.join("synthetic_flame_head.npz")).unwrap();
    let shape: Vec<f32> = (0..20).map(|i| 0.3 * ((i as f32) * 0.7).sin()).collect();
    let frames = 4;
    let mut params = vec![0.0f32; frames * 103];
    for f in 0..frames {
        for k in 0..12 {
            params[f * 103 + k] = 0.8 * ((f * 7 + k) as f32 * 0.37).sin();
        }
        params[f * 103 + 100] = 0.05 + 0.06 * f as f32;
        params[f * 103 + 101] = 0.02 * f as f32;
        params[f * 103 + 102] = -0.01 * f as f32;
    }
    // The product's path: what `generate --glb` and the server write.
    let glb = vqface::assets::rig_glb(&model, &shape, &params, frames, None).unwrap();
    let (json, bin) = chunk(&glb);

    // Evaluate the file as a glTF viewer would.
    let prim = &json["meshes"][0]["primitives"][0];
    let attr = &prim["attributes"];
    let base = floats(&json, bin, attr["POSITION"].as_u64().unwrap() as usize);
    let v = base.len() / 3;
    let targets: Vec<Vec<f32>> = prim["targets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| floats(&json, bin, t["POSITION"].as_u64().unwrap() as usize))
        .collect();
    let m = targets.len();
    let mut skin_j = Vec::new();
    let mut skin_w = Vec::new();
    for set in 0..2 {
        skin_j.push(shorts(
            &json,
            bin,
            attr[format!("JOINTS_{set}")].as_u64().unwrap() as usize,
        ));
        skin_w.push(floats(
            &json,
            bin,
            attr[format!("WEIGHTS_{set}")].as_u64().unwrap() as usize,
        ));
    }
    let skin = &json["skins"][0];
    let joint_nodes: Vec<usize> = skin["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    let ibm = floats(
        &json,
        bin,
        skin["inverseBindMatrices"].as_u64().unwrap() as usize,
    );
    let anim_j = &json["animations"][0];
    let out_of = |ch: usize| {
        let s = anim_j["channels"][ch]["sampler"].as_u64().unwrap() as usize;
        floats(
            &json,
            bin,
            anim_j["samplers"][s]["output"].as_u64().unwrap() as usize,
        )
    };
    let w_keys = out_of(0);
    let rot_node = anim_j["channels"][1]["target"]["node"].as_u64().unwrap() as usize;
    let q_keys = out_of(1);
    let nodes = json["nodes"].as_array().unwrap();
    // Parent of each node from the children lists.
    let mut parent = vec![None; nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        for c in n["children"].as_array().into_iter().flatten() {
            parent[c.as_u64().unwrap() as usize] = Some(i);
        }
    }
    let expected = FlameLayer::new(&model, &Device::flex())
        .decode_sequence_host(&params, &shape)
        .unwrap();
    let mut worst = 0.0f64;
    for f in 0..frames {
        // Global 4×4 (row-major 3×4) transform of every node.
        let local = |n: usize| -> [[f64; 4]; 3] {
            let t = nodes[n]["translation"].as_array().map(|a| {
                [
                    a[0].as_f64().unwrap(),
                    a[1].as_f64().unwrap(),
                    a[2].as_f64().unwrap(),
                ]
            });
            let t = t.unwrap_or([0.0; 3]);
            let r = if n == rot_node {
                quat_matrix(&q_keys[f * 4..f * 4 + 4])
            } else {
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            };
            [
                [r[0][0], r[0][1], r[0][2], t[0]],
                [r[1][0], r[1][1], r[1][2], t[1]],
                [r[2][0], r[2][1], r[2][2], t[2]],
            ]
        };
        let mul = |a: [[f64; 4]; 3], b: [[f64; 4]; 3]| -> [[f64; 4]; 3] {
            let mut c = [[0.0; 4]; 3];
            for i in 0..3 {
                for j in 0..4 {
                    c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum::<f64>()
                        + if j == 3 { a[i][3] } else { 0.0 };
                }
            }
            c
        };
        let global = |n: usize| {
            let mut g = local(n);
            let mut p = parent[n];
            while let Some(q) = p {
                g = mul(local(q), g);
                p = parent[q];
            }
            g
        };
        let joint_m: Vec<[[f64; 4]; 3]> = joint_nodes
            .iter()
            .enumerate()
            .map(|(ji, &n)| {
                let b = &ibm[ji * 16..ji * 16 + 16]; // column-major
                let ibm_m = [
                    [b[0] as f64, b[4] as f64, b[8] as f64, b[12] as f64],
                    [b[1] as f64, b[5] as f64, b[9] as f64, b[13] as f64],
                    [b[2] as f64, b[6] as f64, b[10] as f64, b[14] as f64],
                ];
                mul(global(n), ibm_m)
            })
            .collect();
        let w = &w_keys[f * m..(f + 1) * m];
        for vi in 0..v {
            let mut p = [0.0f64; 3];
            for c in 0..3 {
                p[c] = base[vi * 3 + c] as f64
                    + (0..m)
                        .map(|k| w[k] as f64 * targets[k][vi * 3 + c] as f64)
                        .sum::<f64>();
            }
            let mut out = [0.0f64; 3];
            for set in 0..2 {
                for slot in 0..4 {
                    let wt = skin_w[set][vi * 4 + slot] as f64;
                    if wt == 0.0 {
                        continue;
                    }
                    let jm = joint_m[skin_j[set][vi * 4 + slot] as usize];
                    for r in 0..3 {
                        out[r] +=
                            wt * (jm[r][0] * p[0] + jm[r][1] * p[1] + jm[r][2] * p[2] + jm[r][3]);
                    }
                }
            }
            for c in 0..3 {
                let e = expected[(f * v + vi) * 3 + c] as f64;
                worst = worst.max((out[c] - e).abs());
            }
        }
    }
    assert!(worst < 2e-6, "largest difference {worst} m");
    // Size: frames × (M + 4) numbers of animation, not frames × vertices.
    assert_eq!(w_keys.len(), (frames + 1) * m);
}
