//! One clip, one format: what every corpus (3DMEAD or synthetic) is made of.

use serde::{Deserialize, Serialize};

/// Face parameters per frame: expression ψ (100) then jaw pose θ_jaw (3).
pub const FRAME_DIM: usize = 103;
pub const SHAPE_DIM: usize = 300;
pub const FPS: u32 = 25;
pub const SAMPLE_RATE: u32 = 16_000;
/// 40 ms of 16 kHz audio per face frame.
pub const SAMPLES_PER_FRAME: usize = (SAMPLE_RATE / FPS) as usize;

/// MEAD's eight emotions, in MEAD's folder spelling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Emotion {
    Neutral,
    Happy,
    Sad,
    Surprised,
    Fear,
    Disgusted,
    Angry,
    Contempt,
}

impl Emotion {
    pub const ALL: [Emotion; 8] = [
        Emotion::Neutral,
        Emotion::Happy,
        Emotion::Sad,
        Emotion::Surprised,
        Emotion::Fear,
        Emotion::Disgusted,
        Emotion::Angry,
        Emotion::Contempt,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Emotion::Neutral => "neutral",
            Emotion::Happy => "happy",
            Emotion::Sad => "sad",
            Emotion::Surprised => "surprised",
            Emotion::Fear => "fear",
            Emotion::Disgusted => "disgusted",
            Emotion::Angry => "angry",
            Emotion::Contempt => "contempt",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.name() == name)
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// Intensity levels MEAD records for this emotion (neutral has level 1 only).
    pub fn levels(self) -> std::ops::RangeInclusive<u8> {
        if self == Emotion::Neutral {
            1..=1
        } else {
            1..=3
        }
    }
}

impl std::fmt::Display for Emotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gender {
    Male,
    Female,
}

impl Gender {
    /// MEAD's subject ids start with M (men) or W (women).
    pub fn from_subject(id: &str) -> Option<Self> {
        match id.chars().next() {
            Some('M') | Some('m') => Some(Gender::Male),
            Some('W') | Some('w') | Some('F') | Some('f') => Some(Gender::Female),
            _ => None,
        }
    }

    pub fn noun(self) -> &'static str {
        match self {
            Gender::Male => "man",
            Gender::Female => "woman",
        }
    }
}

/// Everything about a clip except its arrays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipMeta {
    /// `{SUBJECT}_front_{emotion}_level{k}_{clip}` (the reference's processed name).
    pub name: String,
    pub subject: String,
    pub gender: Gender,
    pub emotion: Emotion,
    pub intensity: u8,
    /// MEAD's per-emotion sentence number (1-based).
    pub sentence: u32,
    pub frames: usize,
    /// Where the face parameters and the audio came from.
    #[serde(default)]
    pub source_face: Option<String>,
    #[serde(default)]
    pub source_audio: Option<String>,
    /// What was said, when known (the synthetic corpus knows).
    #[serde(default)]
    pub transcript: Option<String>,
}

impl ClipMeta {
    pub fn clip_name(subject: &str, emotion: Emotion, level: u8, clip: &str) -> String {
        format!("{subject}_front_{}_level{level}_{clip}", emotion.name())
    }

    pub fn duration_s(&self) -> f64 {
        self.frames as f64 / FPS as f64
    }
}

/// A clip with its arrays: face `(frames, 103)`, shape `(300,)`, audio `frames × 640` samples
/// of mono 16 kHz.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    pub meta: ClipMeta,
    pub face: Vec<f32>,
    pub shape: Vec<f32>,
    pub audio: Vec<f32>,
}

impl Clip {
    /// Checks the array sizes against each other and the metadata.
    pub fn check(&self) -> Result<(), String> {
        let t = self.meta.frames;
        if t == 0 {
            return Err("clip has no frames".into());
        }
        if self.face.len() != t * FRAME_DIM {
            return Err(format!(
                "face has {} values, want {t} frames × {FRAME_DIM}",
                self.face.len()
            ));
        }
        if self.shape.len() != SHAPE_DIM {
            return Err(format!(
                "shape has {} values, want {SHAPE_DIM}",
                self.shape.len()
            ));
        }
        if self.audio.len() != t * SAMPLES_PER_FRAME {
            return Err(format!(
                "audio has {} samples, want {t} frames × {SAMPLES_PER_FRAME}",
                self.audio.len()
            ));
        }
        if self.face.iter().any(|v| !v.is_finite()) {
            return Err("face parameters contain NaN or infinity".into());
        }
        Ok(())
    }
}
