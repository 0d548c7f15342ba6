//! The prepared-corpus format: one directory, read by one loader for every corpus.
//!
//! ```text
//! DIR/index.json            {"format": "vqface-corpus/1", "synthetic": bool, "description", "clips": [ClipMeta…]}
//! DIR/clips/NAME.npz        face (T, 103) float32, shape (300,) float32
//! DIR/audio/NAME.flac       mono 16 kHz, 16-bit, exactly T × 640 samples
//! DIR/clips/NAME.json       the clip's ClipMeta, written last: its presence marks the clip done
//! ```
//! HDF5 and AAC are decoded once, at preparation; training only reads these files.

use std::path::{Path, PathBuf};

use flacenc::component::BitRepr;
use flacenc::error::Verify;
use flame::npy::{NpyArray, NpzReader, write_npz};
use serde::{Deserialize, Serialize};

use crate::CorpusError;
use crate::clip::{Clip, ClipMeta, FRAME_DIM, SAMPLE_RATE, SHAPE_DIM};

pub const FORMAT: &str = "vqface-corpus/1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Index {
    pub format: String,
    /// True for generated corpora: numbers measured on them are not paper numbers.
    pub synthetic: bool,
    pub description: String,
    /// Sentence-id ranges of a sentence-disjoint split (ProbTalk3D-style), where the corpus
    /// was built for one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sentence_split: Option<SentenceSplit>,
    /// Subjects whose clips are never trained on (the unseen-voice test).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub held_out_subjects: Vec<String>,
    pub clips: Vec<ClipMeta>,
}

/// Inclusive ranges of `ClipMeta::sentence` ids: every id is in at most one part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SentenceSplit {
    pub train: [u32; 2],
    pub val: [u32; 2],
    pub test: [u32; 2],
}

impl SentenceSplit {
    /// Consecutive ranges: ids `1..=train`, then `val` ids, then `test` ids.
    pub fn consecutive(train: u32, val: u32, test: u32) -> Self {
        Self {
            train: [1, train],
            val: [train + 1, train + val],
            test: [train + val + 1, train + val + test],
        }
    }
}

/// An opened corpus directory.
#[derive(Clone, Debug)]
pub struct Corpus {
    pub root: PathBuf,
    pub index: Index,
}

impl Corpus {
    pub fn open(root: impl AsRef<Path>) -> Result<Self, CorpusError> {
        let root = root.as_ref().to_path_buf();
        let path = root.join("index.json");
        let text = std::fs::read_to_string(&path).map_err(|e| CorpusError::io(&path, e))?;
        let index: Index = serde_json::from_str(&text).map_err(|e| CorpusError::Format {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if index.format != FORMAT {
            return Err(CorpusError::Format {
                path,
                reason: format!("format is {:?}, this build reads {FORMAT:?}", index.format),
            });
        }
        if let Some(c) = index.clips.iter().find(|c| !is_plain_name(&c.name)) {
            return Err(CorpusError::Format {
                path,
                reason: format!(
                    "clip name {:?}: a clip's files must lie inside the corpus, so its name is \
                     one file name (no '/', '\\', leading '.', or control characters)",
                    c.name
                ),
            });
        }
        Ok(Self { root, index })
    }

    pub fn clips(&self) -> &[ClipMeta] {
        &self.index.clips
    }

    pub fn find(&self, name: &str) -> Option<&ClipMeta> {
        self.index.clips.iter().find(|c| c.name == name)
    }

    /// Reads a clip's arrays and checks them against its metadata.
    pub fn load(&self, meta: &ClipMeta) -> Result<Clip, CorpusError> {
        load_clip(&self.root, meta)
    }

    /// Reads the face parameters and shape only (no audio decoding).
    pub fn load_face(&self, meta: &ClipMeta) -> Result<(Vec<f32>, Vec<f32>), CorpusError> {
        load_face(&self.root, meta)
    }

    pub fn audio_path(&self, meta: &ClipMeta) -> PathBuf {
        audio_path(&self.root, &meta.name)
    }
}

/// A name that stays one file name when joined to a folder: `NAME.npz` cannot leave `clips/`.
fn is_plain_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 255
        && !name.starts_with('.')
        && !name
            .chars()
            .any(|c| matches!(c, '/' | '\\') || c.is_control())
}

pub fn npz_path(root: &Path, name: &str) -> PathBuf {
    root.join("clips").join(format!("{name}.npz"))
}

pub fn meta_path(root: &Path, name: &str) -> PathBuf {
    root.join("clips").join(format!("{name}.json"))
}

pub fn audio_path(root: &Path, name: &str) -> PathBuf {
    root.join("audio").join(format!("{name}.flac"))
}

fn load_face(root: &Path, meta: &ClipMeta) -> Result<(Vec<f32>, Vec<f32>), CorpusError> {
    let path = npz_path(root, &meta.name);
    let fmt = |reason: String| CorpusError::Format {
        path: path.clone(),
        reason,
    };
    // The reader's errors name the file themselves (wrapping them printed the path twice).
    let mut npz = NpzReader::open(&path)?;
    let face = npz.read("face")?;
    if face.shape != [meta.frames, FRAME_DIM] {
        return Err(fmt(format!(
            "face is {:?}, index says ({}, {FRAME_DIM})",
            face.shape, meta.frames
        )));
    }
    let shape = npz.read("shape")?;
    if shape.shape != [SHAPE_DIM] {
        return Err(fmt(format!(
            "shape is {:?}, want ({SHAPE_DIM},)",
            shape.shape
        )));
    }
    let face = face
        .to_f32()
        .ok_or_else(|| fmt("face is not numeric".into()))?;
    let shape = shape
        .to_f32()
        .ok_or_else(|| fmt("shape is not numeric".into()))?;
    Ok((face, shape))
}

fn load_clip(root: &Path, meta: &ClipMeta) -> Result<Clip, CorpusError> {
    let (face, shape) = load_face(root, meta)?;
    let apath = audio_path(root, &meta.name);
    let audio = audio::load(&apath, SAMPLE_RATE).map_err(CorpusError::Audio)?;
    let clip = Clip {
        meta: meta.clone(),
        face,
        shape,
        audio: audio.samples,
    };
    clip.check().map_err(|reason| CorpusError::Format {
        path: apath,
        reason,
    })?;
    Ok(clip)
}

/// True when the clip's files are complete (its metadata sidecar is the commit point).
pub fn is_prepared(root: &Path, name: &str) -> bool {
    meta_path(root, name).is_file()
        && npz_path(root, name).is_file()
        && audio_path(root, name).is_file()
}

/// Writes a clip's three files, each atomically, the metadata last.
pub fn write_clip(root: &Path, clip: &Clip) -> Result<(), CorpusError> {
    clip.check().map_err(|reason| CorpusError::Format {
        path: npz_path(root, &clip.meta.name),
        reason,
    })?;
    for dir in ["clips", "audio"] {
        let d = root.join(dir);
        std::fs::create_dir_all(&d).map_err(|e| CorpusError::io(&d, e))?;
    }
    let name = &clip.meta.name;
    let face = NpyArray::from_f32(vec![clip.meta.frames, FRAME_DIM], clip.face.clone());
    let shape = NpyArray::from_f32(vec![SHAPE_DIM], clip.shape.clone());
    let npz = npz_path(root, name);
    write_npz(&npz, &[("face", &face), ("shape", &shape)]).map_err(|e| CorpusError::Format {
        path: npz.clone(),
        reason: e.to_string(),
    })?;
    write_flac(&audio_path(root, name), &clip.audio, SAMPLE_RATE)?;
    let json = serde_json::to_vec_pretty(&clip.meta).expect("metadata serialises");
    write_atomic(&meta_path(root, name), &json)
}

/// Collects every prepared clip's sidecar into `index.json`, sorted by name.
pub fn write_index(root: &Path, synthetic: bool, description: &str) -> Result<Index, CorpusError> {
    write_index_with(root, synthetic, description, None, Vec::new())
}

/// [`write_index`] with a sentence split and held-out subjects recorded.
pub fn write_index_with(
    root: &Path,
    synthetic: bool,
    description: &str,
    sentence_split: Option<SentenceSplit>,
    held_out_subjects: Vec<String>,
) -> Result<Index, CorpusError> {
    let dir = root.join("clips");
    let mut clips = Vec::new();
    let entries = std::fs::read_dir(&dir).map_err(|e| CorpusError::io(&dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| CorpusError::io(&dir, e))?.path();
        if path.extension().and_then(|e| e.to_str()) != Some("json") {
            continue;
        }
        let text = std::fs::read_to_string(&path).map_err(|e| CorpusError::io(&path, e))?;
        let meta: ClipMeta = serde_json::from_str(&text).map_err(|e| CorpusError::Format {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if is_prepared(root, &meta.name) {
            clips.push(meta);
        }
    }
    clips.sort_by(|a, b| a.name.cmp(&b.name));
    let index = Index {
        format: FORMAT.into(),
        synthetic,
        description: description.into(),
        sentence_split,
        held_out_subjects,
        clips,
    };
    let json = serde_json::to_vec_pretty(&index).expect("index serialises");
    write_atomic(&root.join("index.json"), &json)?;
    Ok(index)
}

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CorpusError> {
    formats::write_atomic(path, bytes).map_err(|e| CorpusError::io(path, e))
}

/// Mono 16-bit FLAC (lossless: what is read back is the 16-bit rounding of `samples`).
pub fn write_flac(path: &Path, samples: &[f32], rate: u32) -> Result<(), CorpusError> {
    let fmt = |reason: String| CorpusError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let pcm: Vec<i32> = samples.iter().map(|&s| audio::to_i16(s) as i32).collect();
    // The encoder pads its last block, and not every decoder trims to STREAMINFO's length;
    // a block size that divides the signal keeps the file exact everywhere.
    let block = (1..=7)
        .rev()
        .map(|k| 640 * k)
        .find(|b| pcm.len().is_multiple_of(*b))
        .unwrap_or(4096);
    let mut config = flacenc::config::Encoder::default();
    config.block_size = block;
    let config = config.into_verified().map_err(|e| fmt(format!("{e:?}")))?;
    let source = flacenc::source::MemSource::from_samples(&pcm, 1, 16, rate as usize);
    let stream = flacenc::encode_with_fixed_block_size(&config, source, config.block_size)
        .map_err(|e| fmt(format!("{e:?}")))?;
    let mut sink = flacenc::bitsink::ByteSink::new();
    stream.write(&mut sink).map_err(|e| fmt(format!("{e:?}")))?;
    write_atomic(path, sink.as_slice())
}
