//! Configuration of the stage-1 model, with the paper's values as defaults.

use serde::{Deserialize, Serialize};

/// Which parts of the hierarchy are used: the four rows of Table 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Identity and text condition every fusion; the top level conditions the bottom.
    #[default]
    Full,
    /// Without the external condition `s, t`: fusion multiplies by nothing.
    NoSt,
    /// Without the internal condition `Q_top`: the top level is removed.
    NoQtop,
    /// Without `s, t` and without `Q_top`.
    NoStQtop,
}

impl Variant {
    pub const ALL: [Variant; 4] = [
        Variant::Full,
        Variant::NoSt,
        Variant::NoQtop,
        Variant::NoStQtop,
    ];

    pub fn uses_condition(self) -> bool {
        matches!(self, Variant::Full | Variant::NoQtop)
    }

    pub fn uses_top(self) -> bool {
        matches!(self, Variant::Full | Variant::NoSt)
    }

    pub fn name(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::NoSt => "no-st",
            Variant::NoQtop => "no-qtop",
            Variant::NoStQtop => "no-st-qtop",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }
}

impl std::str::FromStr for Variant {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s).ok_or_else(|| format!("variant {s:?}: full, no-st, no-qtop or no-st-qtop"))
    }
}

/// Width of one face frame, `[expression 100 | jaw 3]` (kept here so the crate does not depend
/// on `flame`).
pub mod flame_dims {
    pub const EXPR: usize = 100;
    pub const FRAME: usize = 103;
}

/// Stage-1 model configuration (SPEC.md §3). `Default` is the paper's model.
/// Missing fields take the paper's values ([`Stage1Config::default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage1Config {
    /// Width `d` of every feature.
    pub d_model: usize,
    pub d_ff: usize,
    /// Face frame width (103 = expression 100 + jaw 3).
    pub face_dim: usize,
    /// Number of training subjects (identity one-hot width).
    pub n_ids: usize,
    /// Text-embedding width (512 for CLIP ViT-B/32).
    pub text_dim: usize,
    /// Transformer layers of the top path (the reference code's wiring: 6).
    pub top_layers: usize,
    pub bottom_layers: usize,
    pub decoder_layers: usize,
    pub n_heads: usize,
    pub dropout: f64,
    pub top_codes: usize,
    pub bottom_codes: usize,
    /// Commitment weight β.
    pub beta: f64,
    pub w_top: f64,
    pub w_bottom: f64,
    pub w_exp: f64,
    pub w_jaw: f64,
    /// Weight of the lip-vertex term [`crate::losses::lip_loss`] (per mm²), computed with the
    /// metric the training data supplies (`Stage1Data::lip_metric`, from the FLAME model and
    /// its lip vertices) and saved with the weights; 0 leaves it out (the reference). Stage 2
    /// reuses the frozen stage 1's metric with its own weight.
    pub w_lip: f64,
    pub variant: Variant,
    /// How the codebooks learn: `None` by gradient of `‖sg(z) − q‖²` (the reference);
    /// `Some(γ)` by exponential moving averages with decay γ (VQ-VAE-2), with dead-code
    /// restart. Not in the paper; see README "Codebook learning".
    pub ema_decay: Option<f64>,
    /// With EMA: a code whose frame count falls below this share of the mean restarts on a
    /// latent of the current batch.
    pub restart_share: f64,
    /// Standardise face frames with the training set's per-dimension mean and standard
    /// deviation (floored at [`SCALE_FLOOR`]): the encoder reads `(x − μ) / σ` and the output
    /// layer predicts `x = μ + σ · y`, so a dimension that never moves in the data starts
    /// still and stays near it. The loss is unchanged (raw parameters). Not in the reference.
    pub normalize: bool,
    /// Start every fusion `S ⊙ T ⊙ x` near the identity (biases of `S` and `T` at 1). With the
    /// reference initialisation the fused features start ~50× smaller than the transformers'
    /// sinusoidal positions. Not in the reference.
    pub fusion_unit_init: bool,
    /// Low-dimensional, l2-normalised code lookup of this width (ViT-VQGAN's factorised
    /// codes); `None` looks codes up in `d_model` dimensions on raw distances (the reference).
    pub code_dim: Option<usize>,
    /// Training attention through the fused host kernel on flex (`crate::fused`: forward and
    /// backward, dropout inside, no `T × T` tensors); `false` keeps burn's decomposed layer, the
    /// reference computation (same values, another dropout stream). Off flex burn's layer is
    /// used either way.
    pub fused_attention: bool,
    /// What the down and up blocks' norm is taken over: `time` (InstanceNorm1d, the
    /// reference) or `frame` (each frame over its channels; README "Silence").
    pub norm: crate::blocks::NormOver,
}

/// Smallest per-dimension scale used by [`Stage1Config::normalize`] (parameter units:
/// expression coefficients, jaw radians).
pub const SCALE_FLOOR: f32 = 1e-3;

impl Default for Stage1Config {
    /// The paper's model (SPEC §3).
    fn default() -> Self {
        Self {
            d_model: 256,
            d_ff: 1024,
            face_dim: flame_dims::FRAME,
            n_ids: 46,
            text_dim: 512,
            top_layers: 6,
            bottom_layers: 4,
            decoder_layers: 4,
            n_heads: 32,
            dropout: 0.1,
            top_codes: 64,
            bottom_codes: 256,
            beta: 0.25,
            w_top: 2.0,
            w_bottom: 1.0,
            w_exp: 6.0,
            w_jaw: 8.0,
            w_lip: 0.0,
            variant: Variant::Full,
            ema_decay: None,
            restart_share: 0.03,
            normalize: false,
            fusion_unit_init: false,
            code_dim: None,
            fused_attention: true,
            norm: crate::blocks::NormOver::Time,
        }
    }
}

impl Stage1Config {
    /// The paper's model.
    pub fn paper() -> Self {
        Self::default()
    }

    /// Small enough to train on the synthetic corpus in about ten minutes on 2 cores, with
    /// the codebook learning that makes a few hundred steps enough (README "Codebook
    /// learning"; none of it is in the reference): EMA codebooks with dead-code restart, a
    /// 16-dimensional l2-normalised lookup, standardised face frames, fusions that start at
    /// the identity, a weaker commitment (β = 0.02), the lip-vertex term at 0.005 per mm²
    /// (README "The lip-vertex term"), and the down and up blocks' norm per frame instead of
    /// over the window (README "Silence": stage-1 LVE 0.25× → 0.13× the mean face's).
    pub fn quick() -> Self {
        Self {
            d_model: 128,
            d_ff: 256,
            top_layers: 2,
            bottom_layers: 2,
            decoder_layers: 2,
            n_heads: 8,
            beta: 0.02,
            ema_decay: Some(0.95),
            restart_share: 0.1,
            normalize: true,
            fusion_unit_init: true,
            code_dim: Some(16),
            w_lip: 0.005,
            norm: crate::blocks::NormOver::Frame,
            ..Self::default()
        }
    }

    /// For unit tests.
    pub fn tiny() -> Self {
        Self {
            d_model: 16,
            d_ff: 32,
            n_ids: 4,
            text_dim: 8,
            top_layers: 1,
            bottom_layers: 1,
            decoder_layers: 1,
            n_heads: 2,
            top_codes: 8,
            bottom_codes: 16,
            ..Self::default()
        }
    }

    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Paper => Self::paper(),
            Preset::Quick => Self::quick(),
            Preset::Tiny => Self::tiny(),
        }
    }

    pub fn with_variant(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }

    /// A fusion `S ⊙ T ⊙ (…)` of width `d_model` as this configuration builds them (unit start
    /// with [`Self::fusion_unit_init`]; no condition in the variants without `s, t`).
    pub fn fusion(&self, device: &burn::tensor::Device) -> crate::blocks::Fusion {
        let cond = self.variant.uses_condition();
        let f = crate::blocks::Fusion::new(self.n_ids, self.text_dim, self.d_model, cond, device);
        if self.fusion_unit_init {
            f.with_unit_biases()
        } else {
            f
        }
    }

    /// The four loss weights by name.
    pub fn loss_weights(&self) -> crate::losses::LossWeights {
        crate::losses::LossWeights {
            top: self.w_top,
            bottom: self.w_bottom,
            expression: self.w_exp,
            jaw: self.w_jaw,
            lip: self.w_lip,
        }
    }

    /// Checks the sizes fit together.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.d_model == 0 || self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return Err(ConfigError::Heads {
                d_model: self.d_model,
                n_heads: self.n_heads,
            });
        }
        if !self.d_model.is_multiple_of(2) {
            return Err(ConfigError::OddWidth);
        }
        if self.face_dim <= flame_dims::EXPR {
            return Err(ConfigError::FaceDim(self.face_dim));
        }
        if self.top_codes == 0 || self.bottom_codes == 0 {
            return Err(ConfigError::NoCodes);
        }
        if let Some(g) = self.ema_decay
            && !(g > 0.0 && g < 1.0)
        {
            return Err(ConfigError::EmaDecay(g));
        }
        if self.code_dim == Some(0) {
            return Err(ConfigError::CodeDim);
        }
        share("restart_share", self.restart_share)?;
        weight("w_lip", self.w_lip)
    }
}

/// Why a stage's configuration cannot build a model (a hand-edited `run.json`, say); each
/// names the setting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("d_model {d_model} must be a positive multiple of n_heads {n_heads}")]
    Heads { d_model: usize, n_heads: usize },
    #[error("n_heads {n_heads} must divide d_model {d_model}")]
    Stage2Heads { d_model: usize, n_heads: usize },
    #[error("d_model must be even (sinusoidal positions)")]
    OddWidth,
    #[error("face_dim {0} must exceed the {EXPR} expression components", EXPR = flame_dims::EXPR)]
    FaceDim(usize),
    #[error("codebooks need at least one code")]
    NoCodes,
    #[error("ema_decay {0} must lie in (0, 1)")]
    EmaDecay(f64),
    #[error("code_dim must be at least 1")]
    CodeDim,
    #[error("speech_dim must be positive")]
    SpeechDim,
    #[error("tau must be positive")]
    Tau,
    #[error("{name} {value} must lie in [0, 1)")]
    Share { name: &'static str, value: f64 },
    #[error("{name} {value} must be a finite weight ≥ 0")]
    Weight { name: &'static str, value: f64 },
    #[error("weights.lip {0} needs the lip metric of a stage 1 trained with w_lip > 0")]
    LipWithoutMetric(f64),
    #[error(
        "guidance {0} needs a model trained with text_dropout > 0 (its latents without the \
         sentence are otherwise untrained)"
    )]
    GuidanceWithoutDropout(f64),
}

/// A share in [0, 1), named in the error.
pub(crate) fn share(name: &'static str, value: f64) -> Result<(), ConfigError> {
    if (0.0..1.0).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::Share { name, value })
    }
}

/// A finite weight ≥ 0, named in the error.
pub(crate) fn weight(name: &'static str, value: f64) -> Result<(), ConfigError> {
    if value >= 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::Weight { name, value })
    }
}

/// A size and recipe of the model: the paper's, the 2-core machine's, or a smoke test's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The reference's sizes and recipe exactly.
    Paper,
    /// Fits the main job's 12 minutes on a 2-core machine.
    Quick,
    /// A smoke-test size for tests.
    Tiny,
}

impl Preset {
    pub const ALL: [Preset; 3] = [Preset::Paper, Preset::Quick, Preset::Tiny];

    /// The name on the command line and in `run.json`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Quick => "quick",
            Preset::Tiny => "tiny",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("preset {s:?}: paper, quick or tiny"))
    }
}

#[cfg(test)]
mod tests {
    use super::{ConfigError, Stage1Config, share, weight};
    use crate::Stage2Config;

    #[test]
    fn shares_and_weights_out_of_range_are_refused_by_name() {
        assert!(share("s", 0.0).is_ok() && share("s", 0.99).is_ok());
        for v in [1.0, -0.1, f64::NAN] {
            let e = share("restart_share", v).unwrap_err();
            assert!(matches!(
                e,
                ConfigError::Share {
                    name: "restart_share",
                    ..
                }
            ));
            assert!(e.to_string().starts_with("restart_share"), "{e}");
        }
        assert!(weight("w", 0.0).is_ok() && weight("w", 3.0).is_ok());
        for v in [-1e-9, f64::INFINITY, f64::NAN] {
            let e = weight("guidance", v).unwrap_err();
            assert!(e.to_string().starts_with("guidance"), "{e}");
        }
        let s1 = Stage1Config {
            w_lip: f64::NAN,
            ..Stage1Config::tiny()
        };
        assert!(matches!(
            s1.validate(),
            Err(ConfigError::Weight { name: "w_lip", .. })
        ));
        let s2 = Stage2Config {
            guidance: -1.0,
            ..Stage2Config::default()
        };
        let e = s2.validate(&Stage1Config::tiny()).unwrap_err();
        assert_eq!(e.to_string(), "guidance -1 must be a finite weight ≥ 0");
        let s2 = Stage2Config {
            n_heads: 3,
            ..Stage2Config::default()
        };
        let e = s2.validate(&Stage1Config::tiny()).unwrap_err();
        assert!(
            matches!(e, ConfigError::Stage2Heads { n_heads: 3, .. }),
            "{e}"
        );
    }
}
