//! Table rows: what a row holds, in SI units, and how a measured one is made.

use super::*;

/// A held-out part of the split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// The training subjects on held-out material.
    Test,
    /// A voice never trained on (the sentence split's held-out subject).
    Unseen,
}

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Test => "test",
            Part::Unseen => "unseen",
        }
    }

    /// What a row's label says after the model's name.
    fn suffix(self) -> &'static str {
        match self {
            Part::Test => "",
            Part::Unseen => ", unseen voice",
        }
    }
}

impl std::fmt::Display for Part {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a measured row's motion comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum RowSource {
    /// vqface's generator, of a Table 2 variant.
    Vqface(Variant),
    /// The stage-1 reconstruction (it sees the ground truth: the frozen decoder's bound).
    Stage1,
    /// The training mean parameters on every frame.
    MeanFace,
    /// A Table 1 baseline trained beside the run, in one representation.
    Baseline(BaselineKind, Space),
    /// The same, scored on the expression components it predicts (ProbTalk3D's ψ[0:50]: the
    /// ground truth's others set to 0).
    BaselineOwnTerms(BaselineKind, Space),
}

/// Which stage-2 seeds a row is measured under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Seeds {
    /// The run's own.
    Own,
    /// Stage 2 retrained from this seed on the run's stage 1.
    Stage2(u64),
    /// A baseline trained from this seed (every stage).
    Training(u64),
    /// The mean over this many seeds, the run's own included (vqface: stage-2 seeds on its
    /// stage 1; a baseline: training seeds).
    MeanOf(usize),
}

/// What a measured row is: every lookup of a row goes through it, and its label is derived
/// from it (renaming a label cannot break a lookup).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct RowKey {
    pub source: RowSource,
    pub part: Part,
    pub seeds: Seeds,
}

impl RowKey {
    /// The test part's row of `source` under the run's own seed.
    pub fn test(source: RowSource) -> Self {
        Self {
            source,
            part: Part::Test,
            seeds: Seeds::Own,
        }
    }

    /// The row's name in the tables.
    pub fn label(&self) -> String {
        let model = match self.source {
            RowSource::Vqface(v) => format!("vqface, {}", variant_label(v)),
            RowSource::Stage1 => "stage-1 reconstruction".into(),
            RowSource::MeanFace => "mean face".into(),
            RowSource::Baseline(kind, space) => crate::baselines::label(kind, space),
            RowSource::BaselineOwnTerms(kind, space) => {
                format!("{}, own ψ", crate::baselines::label(kind, space))
            }
        };
        let stage2 = if matches!(self.source, RowSource::Vqface(_)) {
            "stage-2 "
        } else {
            ""
        };
        let seeds = match self.seeds {
            Seeds::Own => String::new(),
            Seeds::Stage2(s) => format!(", stage-2 seed {s}"),
            Seeds::Training(s) => format!(", seed {s}"),
            Seeds::MeanOf(k) => format!(", mean of {k} {stage2}seeds"),
        };
        format!("{model}{seeds}{}", self.part.suffix())
    }
}

/// The row of `key` among `rows`.
pub fn find(rows: &[Row], key: RowKey) -> Option<&Row> {
    rows.iter().find(|r| r.key == Some(key))
}

/// One row of a table, in SI units.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub model: String,
    /// What a measured row is (published rows have none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key: Option<RowKey>,
    pub source: String,
    pub mve: Option<f64>,
    pub lve: Option<f64>,
    pub fdd: Option<f64>,
    pub mee: Option<f64>,
    pub ce: Option<f64>,
    pub diversity: Option<f64>,
    /// Which FDD the `fdd` column holds: `pooled` (the paper's code, m) or `sequence`
    /// (CodeTalker / ProbTalk3D, m²).
    pub fdd_variant: String,
    /// Measured rows also give the per-sequence FDD (m²), comparable with ProbTalk3D's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fdd_sequence: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Generation and training speed on this machine (measured rows of the test part).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<Speed>,
    /// A mean row's spread over its seeds (the metrics above are then the means).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spread: Option<Spread>,
}

/// The sample standard deviation (n − 1) of each metric over the seeds a mean row averages.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spread {
    pub seeds: Vec<u64>,
    pub mve: Option<f64>,
    pub lve: Option<f64>,
    pub fdd: Option<f64>,
    pub mee: Option<f64>,
    pub ce: Option<f64>,
    pub diversity: Option<f64>,
}

/// What a model costs here: real-time factor of generating 10 s of speech (generation time
/// over audio time), without and with the speech encoder, and its training time.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Speed {
    pub rtf: f64,
    pub rtf_with_speech: f64,
    pub train_minutes: Option<f64>,
}

pub(super) fn measured(key: RowKey, source: &str, r: &Report, note: Option<String>) -> Row {
    Row {
        model: key.label(),
        key: Some(key),
        source: source.into(),
        mve: Some(r.mve),
        lve: Some(r.lve),
        fdd: Some(r.fdd_pooled),
        mee: r.mee,
        ce: r.ce,
        diversity: r.diversity,
        fdd_variant: "pooled".into(),
        fdd_sequence: Some(r.fdd_sequence),
        note,
        speed: None,
        spread: None,
    }
}

/// A row of `key` with no values (tests fill in what they need).
#[cfg(test)]
pub(super) fn blank(key: RowKey) -> Row {
    Row {
        model: key.label(),
        key: Some(key),
        source: String::new(),
        mve: None,
        lve: None,
        fdd: None,
        mee: None,
        ce: None,
        diversity: None,
        fdd_variant: "pooled".into(),
        fdd_sequence: None,
        note: None,
        speed: None,
        spread: None,
    }
}

pub(super) fn variant_label(v: Variant) -> &'static str {
    match v {
        Variant::Full => "full",
        Variant::NoSt => "without s,t",
        Variant::NoQtop => "without Q_top",
        Variant::NoStQtop => "without s,t,Q_top",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The labels are the ones the tables have always printed (README history, Table 2's
    /// order text, the seed tables), now derived from the key.
    #[test]
    fn row_labels_come_from_their_keys() {
        let unseen = |source| RowKey {
            part: Part::Unseen,
            ..RowKey::test(source)
        };
        let cases = [
            (
                RowKey::test(RowSource::Vqface(Variant::Full)),
                "vqface, full",
            ),
            (
                unseen(RowSource::Vqface(Variant::NoQtop)),
                "vqface, without Q_top, unseen voice",
            ),
            (RowKey::test(RowSource::Stage1), "stage-1 reconstruction"),
            (unseen(RowSource::MeanFace), "mean face, unseen voice"),
            (
                RowKey::test(RowSource::Baseline(
                    BaselineKind::ProbTalk3D,
                    Space::Params53,
                )),
                "ProbTalk3D, 53 params",
            ),
            (
                unseen(RowSource::Baseline(
                    BaselineKind::CodeTalker,
                    Space::Vertices,
                )),
                "CodeTalker, vertex space, unseen voice",
            ),
            (
                RowKey {
                    seeds: Seeds::Stage2(7),
                    ..RowKey::test(RowSource::Vqface(Variant::NoSt))
                },
                "vqface, without s,t, stage-2 seed 7",
            ),
            (
                RowKey {
                    seeds: Seeds::MeanOf(3),
                    ..RowKey::test(RowSource::Vqface(Variant::NoStQtop))
                },
                "vqface, without s,t,Q_top, mean of 3 stage-2 seeds",
            ),
            (
                RowKey {
                    seeds: Seeds::Training(7),
                    ..RowKey::test(RowSource::Baseline(
                        BaselineKind::FaceFormer,
                        Space::Vertices,
                    ))
                },
                "FaceFormer, vertex space, seed 7",
            ),
            (
                RowKey {
                    seeds: Seeds::MeanOf(3),
                    ..unseen(RowSource::Baseline(BaselineKind::CodeTalker, Space::Params))
                },
                "CodeTalker, 103-param port, mean of 3 seeds, unseen voice",
            ),
        ];
        for (key, label) in cases {
            assert_eq!(key.label(), label);
        }
        let rows: Vec<Row> = cases.iter().map(|(k, _)| blank(*k)).collect();
        for (k, label) in cases {
            assert_eq!(find(&rows, k).map(|r| r.model.as_str()), Some(label));
        }
        assert!(find(&rows, RowKey::test(RowSource::MeanFace)).is_none());
    }
}
