//! The analytic Jacobian of `flame::lip_metric` against central finite differences of the
//! FLAME layer itself (full LBS with pose correctives) on the shipped synthetic head's lips,
//! and the metric against the Jacobian.

use std::path::Path;

use burn::tensor::Device;
use flame::lip_metric::{frame_jacobian, vertex_metric};
use flame::{FRAME_DIM, FlameLayer, Regions};

fn head() -> (flame::FlameModel, Vec<usize>) {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data");
    let model = flame::load(data.join("synthetic_flame_head.npz")).unwrap();
    let lips = Regions::read_index_file(&data.join("synthetic_flame_head_lips.txt"), model.n_verts)
        .unwrap();
    (model, lips)
}

#[test]
fn jacobian_matches_finite_differences_of_the_layer() {
    let (model, lips) = head();
    let j = frame_jacobian(&model, &lips).unwrap();
    let layer = FlameLayer::new(&model, &Device::flex());
    let eps = 1e-2f32;
    let mut params = vec![0.0f32; 2 * FRAME_DIM * FRAME_DIM];
    for k in 0..FRAME_DIM {
        params[(2 * k) * FRAME_DIM + k] = eps;
        params[(2 * k + 1) * FRAME_DIM + k] = -eps;
    }
    let v = layer.decode_sequence_host_generic(&params, &[]).unwrap();
    let frame = 3 * model.n_verts;
    let n = lips.len();
    let mut worst = [0.0f32; 2];
    let mut scale = [0.0f32; 2];
    for k in 0..FRAME_DIM {
        let part = usize::from(k >= 100);
        for (i, &l) in lips.iter().enumerate() {
            for c in 0..3 {
                let plus = v[2 * k * frame + 3 * l + c];
                let minus = v[(2 * k + 1) * frame + 3 * l + c];
                let fd = (plus - minus) / (2.0 * eps);
                let got = j[k * 3 * n + 3 * i + c];
                worst[part] = worst[part].max((fd - got).abs());
                scale[part] = scale[part].max(fd.abs());
            }
        }
    }
    // Expressions are linear (f32 rounding only); the jaw's rotation is exact to O(ε²).
    assert!(
        scale[0] > 1e-3 && scale[1] > 1e-2,
        "trivial Jacobian {scale:?}"
    );
    assert!(
        worst[0] < 5e-4 * scale[0],
        "expression: {worst:?} of {scale:?}"
    );
    assert!(worst[1] < 1e-3 * scale[1], "jaw: {worst:?} of {scale:?}");
}

#[test]
fn metric_is_the_mean_squared_motion_in_mm2() {
    let (model, lips) = head();
    let j = frame_jacobian(&model, &lips).unwrap();
    let m = vertex_metric(&model, &lips).unwrap();
    // d = 0.1 rad of jaw opening and 0.5 of expression 0: dᵀMd against |J d|² / 3n in mm².
    let mut d = vec![0.0f32; FRAME_DIM];
    d[100] = 0.1;
    d[0] = 0.5;
    let cols = 3 * lips.len();
    let mut want = 0.0f64;
    for col in 0..cols {
        let x: f64 = (0..FRAME_DIM)
            .map(|k| d[k] as f64 * j[k * cols + col] as f64 * 1e3)
            .sum();
        want += x * x;
    }
    want /= cols as f64;
    let got: f64 = (0..FRAME_DIM)
        .flat_map(|a| (0..FRAME_DIM).map(move |b| (a, b)))
        .map(|(a, b)| d[a] as f64 * m[a * FRAME_DIM + b] as f64 * d[b] as f64)
        .sum();
    assert!(
        want > 1.0,
        "0.1 rad of jaw moves the lips by millimetres ({want})"
    );
    assert!((got - want).abs() < 1e-4 * want, "{got} against {want}");
    // Symmetric.
    for a in 0..FRAME_DIM {
        for b in 0..FRAME_DIM {
            assert_eq!(m[a * FRAME_DIM + b], m[b * FRAME_DIM + a]);
        }
    }
}

#[test]
fn bad_vertex_lists_are_refused() {
    let (model, _) = head();
    let e = frame_jacobian(&model, &[model.n_verts])
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside"), "{e}");
    assert!(frame_jacobian(&model, &[]).is_err());
}
