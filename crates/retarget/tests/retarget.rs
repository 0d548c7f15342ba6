//! Retargeting onto targets built from the synthetic head's named expression components:
//! known weights are recovered from OBJ and .glb targets alike; bad targets are refused by name.

use std::path::Path;

use burn::tensor::Device;
use retarget::{Solver, Targets};

/// The synthetic head, and its 12 named components as targets at coefficient `SCALE`.
const SCALE: f32 = 2.0;

fn head() -> flame::FlameModel {
    flame::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/synthetic_flame_head.npz"))
        .unwrap()
}

fn decode(m: &flame::FlameModel, expr: &[Vec<f32>]) -> Vec<f32> {
    let mut p = vec![0.0f32; expr.len() * 103];
    for (f, e) in expr.iter().enumerate() {
        for (i, x) in e.iter().enumerate() {
            p[f * 103 + i] = SCALE * x;
        }
    }
    flame::FlameLayer::new(m, &Device::flex())
        .decode_sequence_host(&p, &[])
        .unwrap()
}

fn write_targets(dir: &Path, m: &flame::FlameModel, names: &[&str]) {
    let n = names.len();
    flame::mesh::write_obj(&dir.join("neutral.obj"), &m.v_template, &m.faces).unwrap();
    for (i, name) in names.iter().enumerate() {
        let mut e = vec![vec![0.0f32; n]];
        e[0][i] = 1.0;
        let v = decode(m, &e);
        flame::mesh::write_obj(&dir.join(format!("{name}.obj")), &v, &m.faces).unwrap();
    }
}

/// Known weights in [0, 1] (some at the bounds) for 30 frames.
fn known(n: usize) -> Vec<Vec<f32>> {
    (0..30)
        .map(|f| {
            (0..n)
                .map(|i| (((f * 7 + i * 5) % 13) as f32 / 12.0).clamp(0.0, 1.0))
                .collect()
        })
        .collect()
}

fn max_err(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    testkit::max_abs_diff(&a.concat(), &b.concat())
}

#[test]
fn known_weights_are_recovered_from_obj_and_glb_targets() {
    let m = head();
    let names = flame::synthetic::EXPRESSION_NAMES;
    let dir = tempfile::tempdir().unwrap();
    write_targets(dir.path(), &m, &names);
    let targets = Targets::load(dir.path()).unwrap();
    assert_eq!(targets.deltas.len(), 12);
    let mut sorted: Vec<&str> = names.to_vec();
    sorted.sort();
    assert_eq!(targets.names, sorted, "named by file stem");
    // The sequence in the same order as the loaded targets.
    let w = known(12);
    let order: Vec<usize> = targets
        .names
        .iter()
        .map(|n| names.iter().position(|k| k == n).unwrap())
        .collect();
    let expr: Vec<Vec<f32>> = w
        .iter()
        .map(|row| {
            let mut e = vec![0.0; 12];
            for (j, &k) in order.iter().enumerate() {
                e[k] = row[j];
            }
            e
        })
        .collect();
    let verts = decode(&m, &expr);
    let solved = Solver::new(&targets, 0.0)
        .solve_sequence(&targets, &verts, 25.0)
        .unwrap();
    let e = max_err(&solved.weights, &w);
    assert!(e < 2e-3, "weights recovered within {e}");
    assert!(solved.rms_error < 1e-5, "fit error {} m", solved.rms_error);

    // The animated .glb carries the targets; loaded back as targets it gives the same fit.
    let glb = solved.glb(&targets).unwrap();
    let gpath = dir.path().join("rig.glb");
    std::fs::write(&gpath, &glb).unwrap();
    let from_glb = Targets::load(&gpath).unwrap();
    assert_eq!(from_glb.names, targets.names);
    let again = Solver::new(&from_glb, 0.0)
        .solve_sequence(&from_glb, &verts, 25.0)
        .unwrap();
    assert!(max_err(&again.weights, &w) < 2e-3);

    // Smoothness pulls a frame toward the previous one.
    let smooth = Solver::new(&targets, 10.0)
        .solve_sequence(&targets, &verts, 25.0)
        .unwrap();
    let jumps = |s: &retarget::Solved| -> f32 {
        s.weights
            .windows(2)
            .map(|p| max_err(&p[..1], &p[1..]))
            .sum()
    };
    assert!(jumps(&smooth) < 0.5 * jumps(&solved));

    // Weights stay in [0, 1] for motion beyond the targets, and the bounded optimum fits at
    // least as well as the feasible all-ones weights.
    let over = decode(&m, &[vec![1.7; 12]]);
    let s = Solver::new(&targets, 0.0)
        .solve_sequence(&targets, &over, 25.0)
        .unwrap();
    assert!(s.weights.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    let ones = decode(&m, &[vec![1.0; 12]]);
    let rms_ones = (over
        .iter()
        .zip(&ones)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / m.n_verts as f64)
        .sqrt();
    assert!(
        s.rms_error <= rms_ones + 1e-9,
        "{} vs {rms_ones}",
        s.rms_error
    );
    assert!(s.rms_error > 0.0);
}

#[test]
fn live_link_csv_uses_arkit_columns_when_the_targets_carry_arkit_names() {
    let m = head();
    let dir = tempfile::tempdir().unwrap();
    write_targets(dir.path(), &m, &["JawOpen", "mouthSmileLeft", "custom"]);
    let t = Targets::load(dir.path()).unwrap();
    let mut e = vec![vec![0.0f32; 3]; 26];
    e[25] = vec![0.5, 0.25, 1.0]; // order of `write_targets`: JawOpen, mouthSmileLeft, custom
    let s = Solver::new(&t, 0.0)
        .solve_sequence(&t, &decode(&m, &e), 25.0)
        .unwrap();
    let csv = s.live_link_csv();
    let lines: Vec<&str> = csv.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(
        header.len(),
        2 + 52 + 9,
        "Timecode, count, ARKit 52, 9 rotations"
    );
    assert_eq!(&header[..2], ["Timecode", "BlendShapeCount"]);
    let row: Vec<&str> = lines[26].split(',').collect();
    assert_eq!(row[0], "00:00:01:00.000", "frame 25 at 25 fps is 1 s");
    assert_eq!(row[1], "61");
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    assert!((row[col("JawOpen")].parse::<f32>().unwrap() - 0.5).abs() < 2e-3);
    assert!((row[col("MouthSmileLeft")].parse::<f32>().unwrap() - 0.25).abs() < 2e-3);
    assert_eq!(row[col("EyeBlinkLeft")], "0.000000");
}

#[test]
fn bad_targets_are_refused_with_the_file_named() {
    let m = head();
    let dir = tempfile::tempdir().unwrap();
    write_targets(dir.path(), &m, &["a", "b"]);
    // A target with another vertex count.
    flame::mesh::write_obj(
        &dir.path().join("c.obj"),
        &m.v_template[..300],
        &[[0, 1, 2]],
    )
    .unwrap();
    let e = Targets::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("c.obj") && e.contains("100 vertices"), "{e}");
    // No neutral.
    let d2 = tempfile::tempdir().unwrap();
    flame::mesh::write_obj(&d2.path().join("x.obj"), &m.v_template, &m.faces).unwrap();
    let e = Targets::load(d2.path()).unwrap_err().to_string();
    assert!(e.contains("no neutral.obj"), "{e}");
    // Not OBJ or glTF; not there; a .glb that is not glTF.
    let txt = d2.path().join("t.txt");
    std::fs::write(&txt, "hello").unwrap();
    assert!(
        Targets::load(&txt)
            .unwrap_err()
            .to_string()
            .contains("folder of OBJ")
    );
    assert!(
        Targets::load(&d2.path().join("none"))
            .unwrap_err()
            .to_string()
            .contains("no such")
    );
    let g = d2.path().join("bad.glb");
    std::fs::write(&g, b"glTF garbage").unwrap();
    assert!(
        Targets::load(&g)
            .unwrap_err()
            .to_string()
            .contains("bad.glb")
    );
    // A sequence in another topology.
    let t = {
        std::fs::remove_file(dir.path().join("c.obj")).unwrap();
        Targets::load(dir.path()).unwrap()
    };
    let e = Solver::new(&t, 0.0)
        .solve_sequence(&t, &[0.0; 30], 25.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("share a topology"), "{e}");
}

/// A `.glb` rig whose morph target holds a NaN, or whose faces index past its vertices, is
/// refused by name when loaded: OBJ targets were checked for both, glTF ones were not (the
/// NaN came out as NaN weights, the face only failed at export, without the file's name).
#[test]
fn a_glb_rig_with_a_nan_delta_or_a_face_past_its_vertices_is_refused_by_name() {
    let m = head();
    let dir = tempfile::tempdir().unwrap();
    write_targets(dir.path(), &m, &["a", "b"]);
    let targets = Targets::load(dir.path()).unwrap();
    let frames = decode(&m, &[vec![0.5, 0.5]]);
    let solved = Solver::new(&targets, 0.0)
        .solve_sequence(&targets, &frames, 25.0)
        .unwrap();
    let glb = solved.glb(&targets).unwrap();
    // The byte offsets of the first index and of the first target's first delta in the
    // binary chunk (which starts after the 12-byte header, the JSON chunk and 8 bytes).
    let g = gltf::Gltf::from_slice(&glb).unwrap();
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let bin = 12 + 8 + json_len + 8;
    let prim = g.meshes().next().unwrap().primitives().next().unwrap();
    let at = |a: gltf::Accessor| bin + a.view().unwrap().offset() + a.offset();
    let index_at = at(prim.indices().unwrap());
    let delta_at = at(prim.morph_targets().next().unwrap().positions().unwrap());
    assert_eq!(
        prim.indices().unwrap().data_type(),
        gltf::accessor::DataType::U32
    );
    let mut nan = glb.clone();
    nan[delta_at..delta_at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut past = glb.clone();
    past[index_at..index_at + 4].copy_from_slice(&(m.n_verts as u32).to_le_bytes());
    for (name, bytes, want) in [
        ("nan.glb", nan, "not finite"),
        ("past.glb", past, "past the mesh's"),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = match Targets::load(&p) {
            Ok(_) => panic!("{name} loaded"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(name) && e.contains(want), "{e}");
    }
    // The untouched file loads.
    let ok = dir.path().join("ok.glb");
    std::fs::write(&ok, &glb).unwrap();
    assert_eq!(Targets::load(&ok).unwrap().deltas.len(), 2);
}
