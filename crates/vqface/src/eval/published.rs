//! The published rows of Tables 1 and 2 (SPEC.md §7), labelled as such.

use super::*;

pub(super) const PUBLISHED_SOURCE: &str = "published on 3DMEAD";

pub(super) fn published(model: &str, v: [Option<f64>; 6], note: Option<&str>) -> Row {
    published_fdd(model, v, note, "pooled")
}

/// A published row whose FDD is of `fdd_variant` (`pooled`, the paper's code; `sequence`,
/// ProbTalk3D's).
fn published_fdd(model: &str, v: [Option<f64>; 6], note: Option<&str>, fdd_variant: &str) -> Row {
    let fdd_variant = if v[2].is_some() { fdd_variant } else { "–" };
    Row {
        model: model.into(),
        key: None,
        source: PUBLISHED_SOURCE.into(),
        mve: v[0],
        lve: v[1],
        fdd: v[2],
        mee: v[3],
        ce: v[4],
        diversity: v[5],
        fdd_variant: fdd_variant.into(),
        fdd_sequence: None,
        note: note.map(str::to_string),
        speed: None,
        spread: None,
    }
}

/// The paper's full model (SPEC.md §7), in both tables.
pub(super) const PAPER_FULL: [Option<f64>; 6] = [
    Some(6.738e-4),
    Some(5.867e-5),
    Some(1.554e-5),
    Some(5.374e-5),
    Some(4.886e-5),
    Some(2.547e-4),
];

/// SPEC.md §7, Table 1 (metres / m², the reference code's units).
pub(super) fn published_table1() -> Vec<Row> {
    let n = None;
    let not_built = Some(
        "published number; `eval --table1 --baselines` trains and measures this baseline here",
    );
    vec![
        published("FaceFormer", [n, Some(6.168e-5), n, n, n, n], not_built),
        published(
            "CodeTalker",
            [
                n,
                Some(1.6243e-4),
                n,
                Some(1.2918e-4),
                Some(1.2713e-4),
                Some(1.2901e-3),
            ],
            Some(
                "published number; its MEE, CE and Diversity imply a sampling CodeTalker \
                 (BASELINES.md §2.7 item 7): `eval --table1 --baselines` measures CodeTalker and \
                 CodeTalker-ND here",
            ),
        ),
        published(
            "FaceDiffuser",
            [n, Some(4.887e-5), n, n, n, n],
            Some(
                "published number, of the benchmark's emotion-less configuration (BASELINES.md                  §3.1): `eval --table1 --baselines` trains and measures it here as B-FaceDiffuser",
            ),
        ),
        // ProbTalk3D publishes the per-sequence FDD.
        published_fdd(
            "ProbTalk3D",
            [
                Some(7.157e-4),
                Some(6.245e-5),
                Some(5.1e-7),
                Some(5.605e-5),
                Some(5.325e-5),
                Some(3.576e-4),
            ],
            not_built,
            "sequence",
        ),
        published("paper, full", PAPER_FULL, None),
    ]
}

/// SPEC.md §7, Table 2.
pub(super) fn published_table2() -> Vec<Row> {
    vec![
        published("paper, full", PAPER_FULL, None),
        published(
            "paper, without s,t",
            [
                Some(1.0305e-3),
                Some(1.060e-4),
                Some(8.465e-5),
                Some(1.0009e-4),
                Some(8.676e-5),
                Some(3.411e-4),
            ],
            None,
        ),
        published(
            "paper, without Q_top",
            [
                Some(7.118e-4),
                Some(6.707e-5),
                Some(2.021e-5),
                Some(6.430e-5),
                Some(6.054e-5),
                Some(1.315e-4),
            ],
            None,
        ),
        published(
            "paper, without s,t,Q_top",
            [
                Some(1.0417e-3),
                Some(1.0796e-4),
                Some(5.775e-5),
                Some(1.0489e-4),
                Some(9.705e-5),
                Some(1.600e-4),
            ],
            None,
        ),
    ]
}
