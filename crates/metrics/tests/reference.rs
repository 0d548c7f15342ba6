//! Metrics against the independent NumPy implementation in `tools/metrics_reference.py`, and
//! the invariances every metric must have.

use std::path::Path;

use flame::npy::NpzReader;
use metrics::{Evaluator, diversity};

struct Case {
    template: Vec<f32>,
    clips: Vec<(Vec<f32>, Vec<Vec<f32>>)>,
    expected: serde_json::Value,
}

fn load() -> Case {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut npz = NpzReader::open(dir.join("metrics_case.npz")).unwrap();
    let template = npz.read("template").unwrap().to_f32().unwrap();
    let mut clips = Vec::new();
    for i in 0..3 {
        let gt = npz.read(&format!("gt{i}")).unwrap().to_f32().unwrap();
        let p = npz.read(&format!("pred{i}")).unwrap();
        let s = p.shape[0];
        let all = p.to_f32().unwrap();
        let per = all.len() / s;
        clips.push((gt, all.chunks(per).map(<[f32]>::to_vec).collect()));
    }
    let expected =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics_expected.json")).unwrap())
            .unwrap();
    Case {
        template,
        clips,
        expected,
    }
}

fn indices(v: &serde_json::Value) -> Vec<usize> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect()
}

fn close(got: f64, want: f64, what: &str) {
    let tol = 1e-6 * want.abs().max(1e-12) + 1e-12;
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got:e}, NumPy {want:e}"
    );
}

fn evaluator(c: &Case, template: Vec<f32>) -> Evaluator {
    Evaluator::new(
        template,
        indices(&c.expected["lips"]),
        indices(&c.expected["upper"]),
        5,
    )
    .unwrap()
}

#[test]
fn agrees_with_numpy() {
    let c = load();
    let mut e = evaluator(&c, c.template.clone());
    let mut div_total = 0.0;
    for (i, (gt, preds)) in c.clips.iter().enumerate() {
        let refs: Vec<&[f32]> = preds.iter().map(Vec::as_slice).collect();
        let m = e.add_clip(gt, &refs).unwrap();
        let x = &c.expected["clips"][i];
        close(m.mve, x["mve"].as_f64().unwrap(), "clip mve");
        close(m.lve, x["lve"].as_f64().unwrap(), "clip lve");
        close(
            m.fdd_sequence,
            x["fdd_sequence"].as_f64().unwrap(),
            "clip fdd_sequence",
        );
        close(m.mee.unwrap(), x["mee"].as_f64().unwrap(), "clip mee");
        close(m.ce.unwrap(), x["ce"].as_f64().unwrap(), "clip ce");
        let d = diversity(&refs, &indices(&c.expected["orders"][i]));
        close(d, x["diversity"].as_f64().unwrap(), "clip diversity");
        div_total += d / 3.0;
    }
    let r = e.finish().unwrap();
    let t = &c.expected["total"];
    for (got, key) in [
        (r.mve, "mve"),
        (r.lve, "lve"),
        (r.fdd_sequence, "fdd_sequence"),
        (r.fdd_pooled, "fdd_pooled"),
        (r.mee.unwrap(), "mee"),
        (r.ce.unwrap(), "ce"),
    ] {
        close(got, t[key].as_f64().unwrap(), key);
    }
    close(div_total, t["diversity"].as_f64().unwrap(), "diversity");
    assert_eq!((r.clips, r.frames, r.samples), (3, 24, 6));
}

#[test]
fn a_common_shift_changes_nothing() {
    let c = load();
    let shift = [0.3f32, -0.2, 0.1];
    let moved = |v: &[f32]| {
        v.iter()
            .enumerate()
            .map(|(i, x)| x + shift[i % 3])
            .collect::<Vec<_>>()
    };
    let run = |template: Vec<f32>, clips: &[(Vec<f32>, Vec<Vec<f32>>)]| {
        let mut e = evaluator(&c, template);
        for (gt, preds) in clips {
            let refs: Vec<&[f32]> = preds.iter().map(Vec::as_slice).collect();
            e.add_clip(gt, &refs).unwrap();
        }
        e.finish().unwrap()
    };
    let a = run(c.template.clone(), &c.clips);
    let shifted: Vec<_> = c
        .clips
        .iter()
        .map(|(g, p)| (moved(g), p.iter().map(|s| moved(s)).collect()))
        .collect();
    let b = run(moved(&c.template), &shifted);
    // f32 rounding of shifted coordinates limits agreement to ~1e-3 relative here.
    for (x, y, n) in [
        (a.mve, b.mve, "mve"),
        (a.lve, b.lve, "lve"),
        (a.fdd_sequence, b.fdd_sequence, "fdd_sequence"),
        (a.fdd_pooled, b.fdd_pooled, "fdd_pooled"),
        (a.mee.unwrap(), b.mee.unwrap(), "mee"),
        (a.ce.unwrap(), b.ce.unwrap(), "ce"),
        (a.diversity.unwrap(), b.diversity.unwrap(), "diversity"),
    ] {
        assert!(
            (x - y).abs() <= 2e-3 * x.abs() + 1e-9,
            "{n}: {x:e} vs {y:e}"
        );
    }
}

#[test]
fn permuting_samples_keeps_mee_and_ce() {
    let c = load();
    let e = evaluator(&c, c.template.clone());
    let (gt, preds) = &c.clips[1];
    let refs: Vec<&[f32]> = preds.iter().map(Vec::as_slice).collect();
    let mut rev = refs.clone();
    rev[1..].reverse(); // keep sample 0 first: MVE/LVE/FDD use it
    let a = e.clip(0, gt, &refs).unwrap();
    let b = e.clip(0, gt, &rev).unwrap();
    assert!((a.mee.unwrap() - b.mee.unwrap()).abs() < 1e-15);
    assert_eq!(a.ce, b.ce);
    assert_eq!(a.mve, b.mve);
}

#[test]
fn diversity_halves_are_seeded() {
    let c = load();
    let e = evaluator(&c, c.template.clone());
    assert_eq!(e.halves(3, 10), e.halves(3, 10));
    assert_ne!(e.halves(3, 10), e.halves(4, 10));
    let other = Evaluator::new(c.template.clone(), vec![0], vec![0], 6).unwrap();
    assert_ne!(e.halves(3, 10), other.halves(3, 10));
}
