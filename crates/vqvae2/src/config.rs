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

fn d256() -> usize {
    256
}
fn d1024() -> usize {
    1024
}
fn face_dim() -> usize {
    flame_dims::FRAME
}
fn n_ids() -> usize {
    46
}
fn text_dim() -> usize {
    512
}
fn top_layers() -> usize {
    6
}
fn four() -> usize {
    4
}
fn heads() -> usize {
    32
}
fn dropout() -> f64 {
    0.1
}
fn top_codes() -> usize {
    64
}
fn bottom_codes() -> usize {
    256
}
fn beta() -> f64 {
    0.25
}
fn w_top() -> f64 {
    2.0
}
fn w_bottom() -> f64 {
    1.0
}
fn w_exp() -> f64 {
    6.0
}
fn w_jaw() -> f64 {
    8.0
}

/// Width of one face frame, `[expression 100 | jaw 3]` (kept here so the crate does not depend
/// on `flame`).
pub mod flame_dims {
    pub const EXPR: usize = 100;
    pub const FRAME: usize = 103;
}

/// Stage-1 model configuration (SPEC.md §3). `Default` is the paper's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage1Config {
    /// Width `d` of every feature.
    #[serde(default = "d256")]
    pub d_model: usize,
    #[serde(default = "d1024")]
    pub d_ff: usize,
    /// Face frame width (103 = expression 100 + jaw 3).
    #[serde(default = "face_dim")]
    pub face_dim: usize,
    /// Number of training subjects (identity one-hot width).
    #[serde(default = "n_ids")]
    pub n_ids: usize,
    /// Text-embedding width (512 for CLIP ViT-B/32).
    #[serde(default = "text_dim")]
    pub text_dim: usize,
    /// Transformer layers of the top path (the reference code's wiring: 6).
    #[serde(default = "top_layers")]
    pub top_layers: usize,
    #[serde(default = "four")]
    pub bottom_layers: usize,
    #[serde(default = "four")]
    pub decoder_layers: usize,
    #[serde(default = "heads")]
    pub n_heads: usize,
    #[serde(default = "dropout")]
    pub dropout: f64,
    #[serde(default = "top_codes")]
    pub top_codes: usize,
    #[serde(default = "bottom_codes")]
    pub bottom_codes: usize,
    /// Commitment weight β.
    #[serde(default = "beta")]
    pub beta: f64,
    #[serde(default = "w_top")]
    pub w_top: f64,
    #[serde(default = "w_bottom")]
    pub w_bottom: f64,
    #[serde(default = "w_exp")]
    pub w_exp: f64,
    #[serde(default = "w_jaw")]
    pub w_jaw: f64,
    #[serde(default)]
    pub variant: Variant,
}

impl Default for Stage1Config {
    fn default() -> Self {
        serde_json::from_str("{}").expect("defaults")
    }
}

impl Stage1Config {
    /// The paper's model.
    pub fn paper() -> Self {
        Self::default()
    }

    /// Small enough to train on the synthetic corpus in about ten minutes on 2 cores.
    pub fn quick() -> Self {
        Self {
            d_model: 128,
            d_ff: 256,
            top_layers: 2,
            bottom_layers: 2,
            decoder_layers: 2,
            n_heads: 8,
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

    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "quick" => Some(Self::quick()),
            "tiny" => Some(Self::tiny()),
            _ => None,
        }
    }

    pub fn with_variant(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }

    /// Checks the sizes fit together.
    pub fn validate(&self) -> Result<(), String> {
        if self.d_model == 0 || self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return Err(format!(
                "d_model {} must be a positive multiple of n_heads {}",
                self.d_model, self.n_heads
            ));
        }
        if !self.d_model.is_multiple_of(2) {
            return Err("d_model must be even (sinusoidal positions)".into());
        }
        if self.face_dim <= flame_dims::EXPR {
            return Err(format!(
                "face_dim {} must exceed the {} expression components",
                self.face_dim,
                flame_dims::EXPR
            ));
        }
        if self.top_codes == 0 || self.bottom_codes == 0 {
            return Err("codebooks need at least one code".into());
        }
        Ok(())
    }
}
