//! The shipped synthetic FLAME-layout head: regenerable, loadable, and it moves like a face.

use burn::tensor::Device;
use e2e::data_dir;
use flame::{FlameLayer, Regions, synthetic};

fn shipped() -> flame::FlameModel {
    flame::load(data_dir().join(format!("{}.npz", synthetic::STEM)))
        .expect("shipped synthetic head")
}

#[test]
fn shipped_head_is_what_the_generator_writes() {
    let mut m = shipped();
    let g = synthetic::generate(0);
    m.source = g.model.source.clone();
    assert!(
        m == g.model,
        "data/ is stale: run `cargo run --release -p cli -- synthetic-head --out data`"
    );
    for (name, idx) in &g.regions.sets {
        let p = data_dir().join(format!("{}_{name}.txt", synthetic::STEM));
        assert_eq!(
            &Regions::read_index_file(&p, m.n_verts).unwrap(),
            idx,
            "{name}"
        );
    }
}

#[test]
fn jaw_opens_the_mouth_and_moves_only_the_lower_face() {
    let m = shipped();
    let regions = synthetic::generate(0).regions;
    let layer = FlameLayer::new(&m, &Device::flex());
    let mut p = vec![0.0f32; 2 * 103];
    p[103 + 100] = 0.2; // frame 1: jaw open 0.2 rad
    let v = layer.decode_sequence_host(&p, &[]).unwrap();
    let n = m.n_verts * 3;
    let disp = |i: usize| {
        let (a, b) = (&v[i * 3..i * 3 + 3], &v[n + i * 3..n + i * 3 + 3]);
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let teeth = regions.require("lower_teeth_line").unwrap();
    assert!(
        teeth.iter().all(|&i| disp(i) > 0.005),
        "the lower teeth line moves with the jaw"
    );
    let lips = regions.require(flame::LIPS).unwrap();
    let y = |i: usize| m.v_template[i * 3 + 1];
    let lower_lip: Vec<usize> = lips.iter().copied().filter(|&i| y(i) < -0.05).collect();
    let upper_lip: Vec<usize> = lips.iter().copied().filter(|&i| y(i) > -0.04).collect();
    assert!(!lower_lip.is_empty() && !upper_lip.is_empty());
    assert!(
        lower_lip.iter().all(|&i| disp(i) > 0.005),
        "lower lip opens"
    );
    assert!(
        upper_lip.iter().all(|&i| disp(i) < 0.002),
        "upper lip stays"
    );
    // Chin moves down.
    let chin = (0..m.n_verts)
        .filter(|&i| y(i) < -0.065 && y(i) > -0.08 && m.v_template[i * 3 + 2] > 0.07)
        .collect::<Vec<_>>();
    assert!(!chin.is_empty());
    for &i in &chin {
        assert!(
            v[n + i * 3 + 1] < v[i * 3 + 1] - 0.005,
            "chin vertex {i} moves down"
        );
    }
    let upper = regions.require(flame::UPPER_FACE).unwrap();
    assert!(
        upper.iter().all(|&i| disp(i) < 1e-5),
        "the upper face does not move with the jaw"
    );
}

#[test]
fn named_expressions_move_their_regions() {
    let m = shipped();
    let layer = FlameLayer::new(&m, &Device::flex());
    let frame = |k: usize, w: f32| {
        let mut p = vec![0.0f32; 103];
        p[k] = w;
        layer.decode_sequence_host(&p, &[]).unwrap()
    };
    let rest = frame(0, 0.0);
    let y = |i: usize| m.v_template[i * 3 + 1];
    let max_disp = |v: &[f32], pick: &dyn Fn(usize) -> bool| {
        (0..m.n_verts)
            .filter(|&i| pick(i))
            .map(|i| {
                (0..3)
                    .map(|c| (v[i * 3 + c] - rest[i * 3 + c]).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .fold(0.0f32, f32::max)
    };
    let brows = |i: usize| y(i) > 0.04 && y(i) < 0.06 && m.v_template[i * 3 + 2] > 0.05;
    let mouth = |i: usize| (y(i) + 0.045).abs() < 0.012 && m.v_template[i * 3 + 2] > 0.05;
    let smile = frame(1, 1.0);
    assert!(max_disp(&smile, &mouth) > 0.003 && max_disp(&smile, &brows) < 0.001);
    let brow = frame(5, 1.0);
    assert!(max_disp(&brow, &brows) > 0.004 && max_disp(&brow, &mouth) < 0.001);
    assert_eq!(synthetic::EXPRESSION_NAMES[1], "smile");
    assert_eq!(synthetic::EXPRESSION_NAMES[5], "brow_raise");
    // Magnitudes fall with the component index.
    let norm = |k: usize| {
        (0..m.n_verts * 3)
            .map(|r| m.shapedirs[r * 400 + k].powi(2))
            .sum::<f32>()
            .sqrt()
    };
    assert!(norm(0) > norm(50) && norm(50) > norm(299));
    assert!(norm(300 + 20) > norm(300 + 99));
}
