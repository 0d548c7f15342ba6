//! Table 1's baselines beside a vqface run: trained on the run's corpus, split and speech
//! features (`RUN/baselines/NAME-SPACE/`), loaded for `eval` and `generate`, measured by the
//! same protocol.
//!
//! Built: FaceFormer, CodeTalker, FaceDiffuser and ProbTalk3D (BASELINES.md §1–4), each in
//! its reference representation (§0.7 rule 1: vertex offsets from the clip's neutral face,
//! decoded through the FLAME model `eval` uses; ProbTalk3D: 53 min–max-scaled parameters) or
//! as the parameter-space port of rule 2 (the 103 FLAME parameters; ProbTalk3D scaled with
//! [−3, 3] for every ψ), on the run's speech features at the frame rate (one audio key per
//! frame). Emotion-conditioned baselines (FaceDiffuser's ProbTalk3D variant, ProbTalk3D) take
//! the style `[identity | emotion 8 | intensity 3]` of the clip's labels (`generate`: of the
//! emotion words in the sentence).

use std::path::{Path, PathBuf};
use std::time::Instant;

use baselines::codetalker::{CodeTalker, CodeTalkerConfig};
use baselines::facediffuser::{FaceDiffuser, FaceDiffuserConfig};
use baselines::l2l::StackConfig;
use baselines::objectives::{
    CodeTalkerObjective, FaceDiffuserObjective, Frozen, PriorLoss, PriorObjective,
    ProbTalk3DObjective,
};
use baselines::prior::MotionPrior;
use baselines::probtalk3d::{Params, ProbTalk3D, ProbTalk3DConfig};
use baselines::train::{Clips, fit_objective, load_faceformer, load_module, train_faceformer};
use baselines::{FaceFormer, FaceFormerConfig};
use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use corpus::Emotion;
use flame::FlameLayer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vqvae2::Preset;
use vqvae2::trainer::{LrSchedule, RunDir, RunOptions, TrainConfig};

use crate::bail;
use crate::dataset::Prepared;
use crate::error::{Context, Result};
use crate::run::{RunConfig, identity_vector};

mod kind;
mod model;
mod recipe_table;
mod training;

pub use kind::*;
pub use model::*;
pub use recipe_table::{
    DOCS_END, DOCS_START, RecipeRow, paper_recipes_markdown, recipe_markdown, recipe_table,
};
pub use training::*;

/// The style vector of a clip: the identity one-hot ([`identity_vector`]), then for the emotion-conditioned
/// baselines the emotion one-hot (§0.1's order, which `Emotion` shares) and the intensity
/// one-hot of levels 1–3.
pub fn condition(
    kind: BaselineKind,
    identity: Vec<f32>,
    emotion: Option<(Emotion, u8)>,
) -> Vec<f32> {
    let mut v = identity;
    if v.is_empty() {
        v.push(0.0);
    }
    if kind.takes_emotion() {
        let (e, level) = emotion.unwrap_or((Emotion::Neutral, 1));
        let mut em = [0.0f32; 8];
        em[e.index()] = 1.0;
        let mut lv = [0.0f32; 3];
        lv[usize::from(level.clamp(1, 3)) - 1] = 1.0;
        v.extend(em);
        v.extend(lv);
    }
    v
}

/// The emotion and intensity a sentence names, from the corpus's emotion lexicon (the
/// longest word or phrase of it found in the sentence), for `generate` with an
/// emotion-conditioned baseline.
pub fn emotion_of_sentence(sentence: &str) -> Option<(Emotion, u8)> {
    let s = sentence.to_lowercase();
    let mut best: Option<(usize, Emotion, u8)> = None;
    for e in Emotion::ALL {
        for level in 1..=3u8 {
            for w in corpus::text::words(e, level) {
                let found = s
                    .match_indices(w)
                    .any(|(i, _)| word_bounded(&s, i, w.len()));
                if found && best.is_none_or(|(n, _, _)| w.len() > n) {
                    best = Some((w.len(), e, level));
                }
            }
        }
    }
    best.map(|(_, e, l)| (e, l))
}

/// Loads baseline `kind` of `run` for `generate` and the server, which write FLAME
/// parameters ([`BaselineKind::generation_space`]).
pub fn for_generation(
    run: &Path,
    kind: BaselineKind,
    speech_dim: usize,
    device: &Device,
) -> Result<Baseline> {
    Baseline::load(
        run,
        (kind, kind.generation_space(), None),
        speech_dim,
        device,
    )
}

/// The emotion label an emotion-conditioned baseline generates with: `label` (`NAME` or
/// `NAME:LEVEL`) when given, else the emotion words of `sentence`; `None` for a baseline
/// without an emotion input (a label is then refused).
pub fn generation_emotion(
    kind: BaselineKind,
    label: Option<&str>,
    texts: &[crate::service::KeyedText],
) -> Result<Option<(Emotion, u8)>> {
    if texts.len() > 1 {
        bail!(
            "{} takes one sentence (or an emotion label); sentences keyed over time are \
             vqface's",
            kind.display_name()
        );
    }
    let sentence = texts.first().map(|t| t.text.as_str()).unwrap_or_default();
    match (kind.takes_emotion(), label) {
        (false, Some(_)) => bail!("emotion label: {kind} has no emotion input"),
        (false, None) => Ok(None),
        (true, Some(l)) => parse_emotion(l).map(Some),
        (true, None) => emotion_of_sentence(sentence).map(Some).with_context(|| {
            format!(
                "text {sentence:?}: {} takes an emotion label; name an emotion word (e.g. \"A woman feels furious.\") or give the label",
                kind.display_name()
            )
        }),
    }
}

/// `NAME` or `NAME:LEVEL` (an emotion of §0.1, level 1–3; default 1).
pub fn parse_emotion(label: &str) -> Result<(Emotion, u8)> {
    let (name, level) = match label.split_once(':') {
        Some((n, l)) => (n, l.parse::<u8>().ok().filter(|l| (1..=3).contains(l))),
        None => (label, Some(1)),
    };
    let names: Vec<&str> = Emotion::ALL.iter().map(|e| e.name()).collect();
    let Some(e) = Emotion::ALL.iter().find(|e| e.name() == name) else {
        bail!(
            "--emotion {label:?}: one of {} (optionally :LEVEL, 1–3)",
            names.join(", ")
        );
    };
    let Some(level) = level else {
        bail!("emotion {label:?}: the level after ':' is 1, 2 or 3");
    };
    Ok((*e, level))
}

fn word_bounded(s: &str, start: usize, len: usize) -> bool {
    let before = s[..start].chars().next_back();
    let after = s[start + len..].chars().next();
    !before.is_some_and(char::is_alphanumeric) && !after.is_some_and(char::is_alphanumeric)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentences_name_their_emotion_and_labels_parse() {
        assert_eq!(
            emotion_of_sentence("A man is in a rage."),
            Some((Emotion::Angry, 3))
        );
        assert_eq!(
            emotion_of_sentence("A WOMAN FEELS FURIOUS."),
            emotion_of_sentence("a woman feels furious.")
        );
        assert_eq!(emotion_of_sentence("A man."), None);
        // Every lexicon word of every emotion is found, under its own emotion.
        for e in Emotion::ALL {
            for level in 1..=3 {
                for w in corpus::text::words(e, level) {
                    let got = emotion_of_sentence(&format!("A man shows {w}."));
                    assert_eq!(got.map(|g| g.0), Some(e), "{w}");
                }
            }
        }
        assert_eq!(parse_emotion("sad:2").unwrap(), (Emotion::Sad, 2));
        assert_eq!(parse_emotion("fear").unwrap(), (Emotion::Fear, 1));
        assert!(
            parse_emotion("sad:4")
                .unwrap_err()
                .to_string()
                .contains("1, 2 or 3")
        );
        assert!(
            parse_emotion("glad")
                .unwrap_err()
                .to_string()
                .contains("one of neutral")
        );
    }

    #[test]
    fn the_style_is_identity_emotion_and_intensity() {
        let n = 6;
        let mut id = vec![0.0; n];
        id[1] = 1.0;
        let v = condition(
            BaselineKind::ProbTalk3D,
            id.clone(),
            Some((Emotion::Sad, 2)),
        );
        assert_eq!(v.len(), n + 11);
        assert_eq!(v[1], 1.0, "the identity comes first");
        assert_eq!(v[n + Emotion::Sad.index()], 1.0);
        assert_eq!(v[n + 8 + 1], 1.0, "level 2");
        assert_eq!(v.iter().sum::<f32>(), 3.0);
        assert_eq!(
            condition(BaselineKind::FaceFormer, id, Some((Emotion::Sad, 2))).len(),
            n
        );
        assert_eq!(
            spaces(BaselineKind::ProbTalk3D, "reference".parse().unwrap()),
            vec![Space::Params53]
        );
        assert_eq!(
            spaces(BaselineKind::CodeTalker, "both".parse().unwrap()),
            vec![Space::Vertices, Space::Params]
        );
        assert!(check_space(BaselineKind::ProbTalk3D, Space::Vertices).is_err());
    }

    #[test]
    fn a_baseline_is_named_one_way_everywhere() {
        for k in BaselineKind::ALL {
            assert_eq!(k.name().parse::<BaselineKind>().unwrap(), k);
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(k.display_name().to_lowercase(), k.name());
            assert_eq!(
                BaselineKind::TABLE1.contains(&k),
                k != BaselineKind::FaceDiffuser
            );
            check_space(k, k.reference_space()).unwrap();
            check_space(k, k.generation_space()).unwrap();
        }
        let e = "talkshow".parse::<BaselineKind>().unwrap_err().to_string();
        assert!(
            e.contains("one of faceformer, codetalker, codetalker-nd, b-facediffuser, facediffuser, probtalk3d"),
            "{e}"
        );
        assert!("FaceFormer".parse::<BaselineKind>().is_err());
        let sections: Vec<&str> = BaselineKind::ALL.map(BaselineKind::section).to_vec();
        assert_eq!(sections, ["§1", "§2", "§2", "§3", "§3", "§4"]);
        // CodeTalker-ND samples CodeTalker's model, in its folder.
        let nd = BaselineKind::CodeTalkerNd;
        assert!(nd.stochastic() && nd.has_prior() && !nd.takes_emotion());
        let run = Path::new("r");
        assert_eq!(
            dir(run, nd, Space::Params),
            dir(run, BaselineKind::CodeTalker, Space::Params)
        );
        assert!(BaselineKind::BFaceDiffuser.stochastic());
        assert!(!BaselineKind::BFaceDiffuser.takes_emotion());
    }
}
