//! The baselines by kind and the representations they predict in: names, sections,
//! spaces, where each lives beside a run and what its rows are called.

use super::*;

/// What a baseline predicts per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Space {
    /// Vertex offsets from the clip's neutral face, `3V` values (the reference's for
    /// FaceFormer, CodeTalker and FaceDiffuser).
    Vertices,
    /// The 103 FLAME parameters (BASELINES.md §0.7 rule 2).
    Params,
    /// ProbTalk3D's 53 min–max-scaled parameters (ψ[0:50] ‖ θ_jaw; §4.1), its reference.
    Params53,
}

impl Space {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "vertices" => Ok(Space::Vertices),
            "params" => Ok(Space::Params),
            "params53" => Ok(Space::Params53),
            other => bail!(
                "representation {other:?}: vertices (the reference's), params (the 103-parameter port) or params53 (ProbTalk3D's reference)"
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Space::Vertices => "vertices",
            Space::Params => "params",
            Space::Params53 => "params53",
        }
    }
}

/// The baselines, each built here from BASELINES.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaselineKind {
    FaceFormer,
    CodeTalker,
    /// The benchmark's stochastic CodeTalker (§2.7 item 7) as BASELINES.md allows it: the
    /// CodeTalker model (its folder, trained once for both rows) with every face component's
    /// code drawn from `softmax(−d²/τ)` at inference only, τ = 2 per 64 code values.
    #[serde(rename = "codetalker-nd")]
    CodeTalkerNd,
    /// The benchmark's FaceDiffuser (§3.1 "B-FaceDiffuser"): identity one-hot only, style on
    /// the GRU output, L = GRU 512, 100 epochs; the model of Table 1's published row.
    #[serde(rename = "b-facediffuser")]
    BFaceDiffuser,
    /// ProbTalk3D's emotion-conditioned FaceDiffuser (§3.1): style = identity, emotion and
    /// intensity on the audio tokens, L = GRU 256, 50 epochs.
    FaceDiffuser,
    ProbTalk3D,
}

impl BaselineKind {
    /// Every baseline built.
    pub const ALL: [BaselineKind; 6] = [
        BaselineKind::FaceFormer,
        BaselineKind::CodeTalker,
        BaselineKind::CodeTalkerNd,
        BaselineKind::BFaceDiffuser,
        BaselineKind::FaceDiffuser,
        BaselineKind::ProbTalk3D,
    ];

    /// Table 1's baselines as published (`eval --baselines` without `--baseline-models`):
    /// FaceDiffuser's row is the benchmark's emotion-less B-FaceDiffuser; CodeTalker's
    /// published MEE/CE/Diversity need a sampling CodeTalker, CodeTalker-ND, beside it.
    pub const TABLE1: [BaselineKind; 5] = [
        BaselineKind::FaceFormer,
        BaselineKind::CodeTalker,
        BaselineKind::CodeTalkerNd,
        BaselineKind::BFaceDiffuser,
        BaselineKind::ProbTalk3D,
    ];

    /// The name on the command line, in the server's queries and in folder names.
    pub fn name(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "faceformer",
            BaselineKind::CodeTalker => "codetalker",
            BaselineKind::CodeTalkerNd => "codetalker-nd",
            BaselineKind::BFaceDiffuser => "b-facediffuser",
            BaselineKind::FaceDiffuser => "facediffuser",
            BaselineKind::ProbTalk3D => "probtalk3d",
        }
    }

    /// The name its paper (or the benchmark, for B-FaceDiffuser) gives it.
    pub fn display_name(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "FaceFormer",
            BaselineKind::CodeTalker => "CodeTalker",
            BaselineKind::CodeTalkerNd => "CodeTalker-ND",
            BaselineKind::BFaceDiffuser => "B-FaceDiffuser",
            BaselineKind::FaceDiffuser => "FaceDiffuser",
            BaselineKind::ProbTalk3D => "ProbTalk3D",
        }
    }

    /// Its section of BASELINES.md.
    pub fn section(self) -> &'static str {
        match self {
            BaselineKind::FaceFormer => "§1",
            BaselineKind::CodeTalker | BaselineKind::CodeTalkerNd => "§2",
            BaselineKind::BFaceDiffuser | BaselineKind::FaceDiffuser => "§3",
            BaselineKind::ProbTalk3D => "§4",
        }
    }

    /// The key of its configuration in its folder's `config.json` (both FaceDiffusers are
    /// one model class with two configurations).
    pub fn config_key(self) -> &'static str {
        match self {
            BaselineKind::BFaceDiffuser => BaselineKind::FaceDiffuser.name(),
            k => k.trained_as().name(),
        }
    }

    /// The model trained for it: CodeTalker-ND samples CodeTalker's trained model; every
    /// other baseline is its own (folder, recipe, training).
    pub fn trained_as(self) -> BaselineKind {
        match self {
            BaselineKind::CodeTalkerNd => BaselineKind::CodeTalker,
            k => k,
        }
    }

    /// Its reference representation (§0.7 rule 1).
    pub fn reference_space(self) -> Space {
        match self {
            BaselineKind::ProbTalk3D => Space::Params53,
            _ => Space::Vertices,
        }
    }

    /// The representation `generate` and the server use: ProbTalk3D's own 53 parameters, the
    /// others' 103-parameter port (both write FLAME parameters).
    pub fn generation_space(self) -> Space {
        match self {
            BaselineKind::ProbTalk3D => Space::Params53,
            _ => Space::Params,
        }
    }

    /// Whether it takes the emotion and intensity labels (the 43-d style of §4.1).
    pub fn takes_emotion(self) -> bool {
        matches!(self, BaselineKind::FaceDiffuser | BaselineKind::ProbTalk3D)
    }

    /// Whether it samples (so it gets the run's number of samples and MEE/CE/Diversity).
    pub fn stochastic(self) -> bool {
        self.takes_emotion()
            || matches!(
                self,
                BaselineKind::BFaceDiffuser | BaselineKind::CodeTalkerNd
            )
    }

    /// Whether it has a motion prior trained first (`stage1/` beside its model).
    pub fn has_prior(self) -> bool {
        matches!(
            self.trained_as(),
            BaselineKind::CodeTalker | BaselineKind::ProbTalk3D
        )
    }

    /// Refuses more than one sample of a deterministic model (they would all be equal).
    pub fn check_samples(self, samples: usize) -> Result<()> {
        if !self.stochastic() && samples != 1 {
            bail!("baseline {self} is deterministic: one sample (samples=1)");
        }
        Ok(())
    }

    /// Every name, for messages.
    pub fn names() -> String {
        Self::ALL.map(Self::name).join(", ")
    }
}

impl std::fmt::Display for BaselineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for BaselineKind {
    type Err = crate::Error;

    /// A baseline's name (`faceformer`, `codetalker`, `facediffuser`, `probtalk3d`).
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .with_context(|| format!("baseline {s:?}: one of {}", Self::names()))
    }
}

impl std::str::FromStr for Space {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        Space::parse(s)
    }
}

/// Which representations of each baseline `eval --baselines` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpaceChoice {
    /// Each one's own (alias `vertices`).
    Reference,
    /// The 103-parameter port.
    Params,
    Both,
}

impl std::str::FromStr for SpaceChoice {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "reference" | "vertices" => SpaceChoice::Reference,
            "params" => SpaceChoice::Params,
            "both" => SpaceChoice::Both,
            other => bail!("{other:?}: reference (alias vertices), params or both"),
        })
    }
}

/// What `train --model NAME --space` trains: the baseline's reference representation, or
/// one named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainSpace {
    Reference,
    Named(Space),
}

impl TrainSpace {
    pub fn of(self, kind: BaselineKind) -> Space {
        match self {
            TrainSpace::Reference => kind.reference_space(),
            TrainSpace::Named(s) => s,
        }
    }
}

impl std::str::FromStr for TrainSpace {
    type Err = crate::Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reference" => Ok(TrainSpace::Reference),
            s => Space::parse(s).map(TrainSpace::Named),
        }
    }
}

/// The spaces `choice` selects for `kind`.
pub fn spaces(kind: BaselineKind, choice: SpaceChoice) -> Vec<Space> {
    match choice {
        SpaceChoice::Reference => vec![kind.reference_space()],
        SpaceChoice::Params => vec![Space::Params],
        SpaceChoice::Both => vec![kind.reference_space(), Space::Params],
    }
}

/// Refuses a representation the baseline does not have.
pub fn check_space(kind: BaselineKind, space: Space) -> Result<()> {
    match (kind, space) {
        (BaselineKind::ProbTalk3D, Space::Vertices) => bail!(
            "ProbTalk3D works on FLAME parameters: params53 (its reference) or params (the 103-parameter port)"
        ),
        (BaselineKind::ProbTalk3D, _) | (_, Space::Vertices | Space::Params) => Ok(()),
        (k, Space::Params53) => {
            bail!("params53 is ProbTalk3D's representation; {k}: vertices or params")
        }
    }
}

/// Where baseline `kind` in `space` lives beside `run`.
pub fn dir(run: &Path, kind: BaselineKind, space: Space) -> PathBuf {
    seeded_dir(run, kind, space, None)
}

/// Where baseline `kind` in `space` trained from `seed` lives beside `run`: `None` is the
/// recipe's own seeds (`NAME-SPACE/`), a seed of `eval --seeds` its own folder
/// (`NAME-SPACE-seedN/`, every stage initialised and shuffled from N).
pub fn seeded_dir(run: &Path, kind: BaselineKind, space: Space, seed: Option<u64>) -> PathBuf {
    let seed = seed.map(|s| format!("-seed{s}")).unwrap_or_default();
    run.join("baselines")
        .join(format!("{}-{}{seed}", kind.trained_as(), space.name()))
}

/// The row name of a baseline.
pub fn label(kind: BaselineKind, space: Space) -> String {
    let model = kind.display_name();
    match space {
        Space::Vertices => format!("{model}, vertex space"),
        Space::Params => format!("{model}, 103-param port"),
        Space::Params53 => format!("{model}, 53 params"),
    }
}
