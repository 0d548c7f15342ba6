//! FLAME against the independent NumPy implementation in `tools/flame_reference.py`.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use flame::npy::NpzReader;
use flame::{FlameLayer, FlameModel, LoadOptions, to_vec};
use testkit::max_abs_diff;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn t2(a: &flame::npy::NpyArray, device: &Device) -> Tensor<2> {
    Tensor::from_data(
        TensorData::new(a.to_f32().unwrap(), [a.shape[0], a.shape[1]]),
        device,
    )
}

fn check_against_reference(model: &FlameModel) {
    let device = Device::flex();
    let layer = FlameLayer::new(model, &device);
    let mut cases = NpzReader::open(fixture("tiny_flame_cases.npz")).unwrap();
    let shape = t2(&cases.read("shape").unwrap(), &device);
    let expr = t2(&cases.read("expression").unwrap(), &device);
    let pose = t2(&cases.read("pose").unwrap(), &device);
    let want_v = cases.read("verts").unwrap().to_f32().unwrap();
    let want_j = cases.read("joints").unwrap().to_f32().unwrap();
    let (verts, joints) = layer.forward_with_joints(shape, expr, pose);
    assert_eq!(verts.dims(), [4, 40, 3]);
    let dv = max_abs_diff(&to_vec(verts), &want_v);
    let dj = max_abs_diff(&to_vec(joints), &want_j);
    assert!(
        dv < 1e-5,
        "vertices differ from the NumPy reference by {dv}"
    );
    assert!(dj < 1e-5, "joints differ from the NumPy reference by {dj}");
}

#[test]
fn npz_model_matches_numpy_lbs() {
    let model = flame::load(fixture("tiny_flame.npz")).unwrap();
    assert_eq!(
        (model.n_verts, model.n_joints, model.n_shape, model.n_expr),
        (40, 5, 6, 100)
    );
    check_against_reference(&model);
}

#[test]
fn official_pickle_structure_loads_and_matches() {
    let opts = LoadOptions { n_shape: Some(6) };
    let pkl = flame::load_with(fixture("tiny_flame.pkl"), &opts).unwrap();
    let npz = flame::load(fixture("tiny_flame.npz")).unwrap();
    // The pickle holds float64, the npz float32 of the same values.
    assert_eq!(pkl.parents, vec![None, Some(0), Some(1), Some(1), Some(1)]);
    assert_eq!(pkl.faces, npz.faces);
    assert!(max_abs_diff(&pkl.shapedirs, &npz.shapedirs) < 1e-7);
    assert!(max_abs_diff(&pkl.j_regressor, &npz.j_regressor) < 1e-7);
    assert!(max_abs_diff(&pkl.weights, &npz.weights) < 1e-7);
    check_against_reference(&pkl);
}

#[test]
fn zero_parameters_give_the_template() {
    let model = flame::load(fixture("tiny_flame.npz")).unwrap();
    let device = Device::flex();
    let layer = FlameLayer::new(&model, &device);
    let v = layer.forward(
        Tensor::zeros([2, 6], &device),
        Tensor::zeros([2, 100], &device),
        Tensor::zeros([2, 15], &device),
    );
    let v = to_vec(v);
    // R(0) is not exactly I because of the 1e-8 in Rodrigues' angle: agree to float precision.
    assert!(max_abs_diff(&v[..120], &model.v_template) < 1e-6);
    assert!(max_abs_diff(&v[120..], &model.v_template) < 1e-6);
}

/// A model whose vertices are all fully weighted to the jaw: a jaw rotation must rotate every
/// vertex rigidly about the jaw joint (no pose correctives).
#[test]
fn jaw_rotation_is_rigid_about_the_jaw_joint() {
    let mut model = flame::load(fixture("tiny_flame.npz")).unwrap();
    model.posedirs.iter_mut().for_each(|x| *x = 0.0);
    for v in 0..model.n_verts {
        for j in 0..model.n_joints {
            model.weights[v * model.n_joints + j] = if j == flame::JAW_JOINT { 1.0 } else { 0.0 };
        }
    }
    let device = Device::flex();
    let layer = FlameLayer::new(&model, &device);
    let angle = 0.4f32;
    let mut params = vec![0.0f32; 103];
    params[100] = angle; // about x
    let verts = layer.decode_sequence_host(&params, &[]).unwrap();
    let jaw = model.template_joints()[flame::JAW_JOINT];
    let (c, s) = (angle.cos(), angle.sin());
    for v in 0..model.n_verts {
        let p: Vec<f32> = (0..3)
            .map(|k| model.v_template[v * 3 + k] - jaw[k])
            .collect();
        let want = [
            p[0] + jaw[0],
            c * p[1] - s * p[2] + jaw[1],
            s * p[1] + c * p[2] + jaw[2],
        ];
        for k in 0..3 {
            assert!((verts[v * 3 + k] - want[k]).abs() < 1e-6, "vertex {v}");
        }
    }
}

#[test]
fn decode_sequence_checks_its_input() {
    let model = flame::load(fixture("tiny_flame.npz")).unwrap();
    let layer = FlameLayer::new(&model, &Device::flex());
    let e = layer
        .decode_sequence_host(&[0.0; 100], &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("103"), "{e}");
    let e = layer
        .decode_sequence_host(&[0.0; 103], &[0.0; 7])
        .unwrap_err()
        .to_string();
    assert!(e.contains("7 components"), "{e}");
    // A shorter shape is zero-padded: same as passing zeros.
    let a = layer
        .decode_sequence_host(&[0.1; 206], &[0.5, -0.5])
        .unwrap();
    let b = layer
        .decode_sequence_host(&[0.1; 206], &[0.5, -0.5, 0.0, 0.0, 0.0, 0.0])
        .unwrap();
    assert_eq!(a, b);
}

#[test]
fn loader_errors_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    // Truncated pickle.
    let bytes = std::fs::read(fixture("tiny_flame.pkl")).unwrap();
    let p = dir.path().join("cut.pkl");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = flame::load(&p).unwrap_err().to_string();
    assert!(e.contains("cut.pkl") && e.contains("truncated"), "{e}");

    // Truncated npz.
    let bytes = std::fs::read(fixture("tiny_flame.npz")).unwrap();
    let p = dir.path().join("cut.npz");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = flame::load(&p).unwrap_err().to_string();
    assert!(e.contains("cut.npz"), "{e}");

    // Missing key and wrong shape, through a re-written model.
    let model = flame::load(fixture("tiny_flame.npz")).unwrap();
    let mut npz = NpzReader::open(fixture("tiny_flame.npz")).unwrap();
    let names = npz.names();
    let mut arrays: Vec<(String, flame::npy::NpyArray)> = names
        .iter()
        .map(|n| (n.clone(), npz.read(n).unwrap()))
        .collect();
    let without: Vec<(&str, &flame::npy::NpyArray)> = arrays
        .iter()
        .filter(|(n, _)| n != "posedirs")
        .map(|(n, a)| (n.as_str(), a))
        .collect();
    let p = dir.path().join("noposedirs.npz");
    flame::npy::write_npz(&p, &without).unwrap();
    let e = flame::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("noposedirs.npz") && e.contains("'posedirs'"),
        "{e}"
    );

    for (n, a) in arrays.iter_mut() {
        if n == "weights" {
            a.shape = vec![model.n_joints, model.n_verts];
        }
    }
    let all: Vec<(&str, &flame::npy::NpyArray)> =
        arrays.iter().map(|(n, a)| (n.as_str(), a)).collect();
    let p = dir.path().join("badweights.npz");
    flame::npy::write_npz(&p, &all).unwrap();
    let e = flame::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("badweights.npz") && e.contains("'weights'") && e.contains("(40, 5)"),
        "{e}"
    );

    // Pickle without n_shape and fewer than 300 components must ask for it.
    let e = flame::load(fixture("tiny_flame.pkl"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("n_shape"), "{e}");

    let e = flame::load(dir.path().join("nothing.npz"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nothing.npz"), "{e}");
}

#[test]
fn npz_save_roundtrip() {
    let model = flame::load(fixture("tiny_flame.npz")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("again.npz");
    flame::save_npz(&model, &p).unwrap();
    let mut again = flame::load(&p).unwrap();
    again.source = model.source.clone();
    assert_eq!(again, model);
}

#[test]
fn flame_masks_pickle_loads_and_is_checked() {
    let r = flame::Regions::from_masks_pkl(&fixture("tiny_masks.pkl"), 40).unwrap();
    assert_eq!(r.get("lips").unwrap(), &[1, 5, 7, 30]);
    assert_eq!(r.get("forehead").unwrap(), &[10, 11, 12, 13, 14, 15]);
    assert_eq!(r.get("eye_region").unwrap(), &[2, 3]);
    let e = r.require("upper_face").unwrap_err().to_string();
    assert!(e.contains("upper_face") && e.contains("lips"), "{e}");
    let e = flame::Regions::from_masks_pkl(&fixture("tiny_masks.pkl"), 20)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("tiny_masks.pkl") && e.contains("vertex 30"),
        "{e}"
    );
}

/// The sequence path (jaw-only skinning, one fused blendshape product) against full LBS, on
/// the NumPy-checked tiny model and the full-size synthetic head, with a shape and large jaw
/// rotations about every axis.
#[test]
fn sequence_path_equals_full_lbs() {
    let device = Device::flex();
    for model in [
        flame::load(fixture("tiny_flame.npz")).unwrap(),
        flame::synthetic::generate(0).model,
    ] {
        let layer = FlameLayer::new(&model, &device);
        let t = 37;
        let params: Vec<f32> = (0..t * 103)
            .map(|i| {
                let (f, d) = (i / 103, i % 103);
                if d >= 100 {
                    (((f * 7 + d * 13) % 17) as f32 / 17.0 - 0.5) * 1.2
                } else {
                    (((i * 37) % 101) as f32 / 101.0 - 0.5) * 2.0
                }
            })
            .collect();
        let shape: Vec<f32> = (0..6).map(|i| (i as f32 - 2.5) * 0.4).collect();
        let fast = layer.decode_sequence_host(&params, &shape).unwrap();
        let full = layer.decode_sequence_host_generic(&params, &shape).unwrap();
        let d = max_abs_diff(&fast, &full);
        assert!(d < 2e-6, "sequence path differs from full LBS by {d} m");
        // And it is not trivially equal because nothing moved.
        let rest = layer
            .decode_sequence_host_generic(&vec![0.0; t * 103], &shape)
            .unwrap();
        assert!(max_abs_diff(&full, &rest) > 1e-3);
    }
}
