//! 3DMEAD as EMOTE publishes it, with MEAD's audio: prepared once into the corpus format.
//!
//! ```text
//! EMOTE: reconstructions/EMICA-MEAD_flame2020/{SUBJECT}/front/{emotion}/level_{k}/{clip}/shape_pose_cam.hdf5
//!        datasets exp (1,T,100), jaw (1,T,3), shape (1,T,300), global_pose (1,T,3), cam
//! MEAD:  {SUBJECT}/audio/{emotion}/level_{k}/{clip}.m4a   (AAC, 48 kHz)
//! ```
//! A clip is kept when `0.038 ≤ audio seconds / frames ≤ 0.040` (the reference filter); its
//! audio is then stretched to exactly `frames × 40 ms`. Every clip that cannot be used is
//! reported with the reason, and the others go on. HDF5 is read by a pure-Rust reader
//! (`hdf5-reader`), so no system library is needed.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::CorpusError;
use crate::clip::{
    Clip, ClipMeta, Emotion, FRAME_DIM, Gender, SAMPLE_RATE, SAMPLES_PER_FRAME, SHAPE_DIM,
};
use crate::store;

pub const RECONSTRUCTIONS: &str = "reconstructions/EMICA-MEAD_flame2020";
pub const HDF5_NAME: &str = "shape_pose_cam.hdf5";
/// The reference's accepted seconds per face frame.
pub const MIN_SECONDS_PER_FRAME: f64 = 0.038;
pub const MAX_SECONDS_PER_FRAME: f64 = 0.040;
pub const DESCRIPTION: &str = "3DMEAD (EMOTE EMICA-MEAD_flame2020 reconstructions) with MEAD audio";

#[derive(Debug, Default)]
pub struct PrepareReport {
    pub prepared: usize,
    pub already: usize,
    /// Each unusable clip (or folder) and why.
    pub skipped: Vec<Skipped>,
}

/// A clip found in EMOTE's tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    pub hdf5: PathBuf,
    pub subject: String,
    pub emotion: Emotion,
    pub level: u8,
    pub clip: String,
}

/// Walks EMOTE's tree; folders that do not fit the layout are reported, not fatal.
/// A path that was not used and why.
pub type Skipped = (PathBuf, String);

pub fn discover(emote_root: &Path) -> Result<(Vec<Found>, Vec<Skipped>), CorpusError> {
    let root = if emote_root.join(RECONSTRUCTIONS).is_dir() {
        emote_root.join(RECONSTRUCTIONS)
    } else {
        emote_root.to_path_buf()
    };
    let mut found = Vec::new();
    let mut skipped = Vec::new();
    for subject_dir in sorted_dirs(&root)? {
        let subject = file_name(&subject_dir);
        if Gender::from_subject(&subject).is_none() {
            skipped.push((subject_dir, "subject id does not start with M or W".into()));
            continue;
        }
        let front = subject_dir.join("front");
        if !front.is_dir() {
            skipped.push((subject_dir, "no front/ folder".into()));
            continue;
        }
        for emo_dir in sorted_dirs(&front)? {
            let Some(emotion) = Emotion::from_name(&file_name(&emo_dir)) else {
                skipped.push((
                    emo_dir.clone(),
                    format!("unknown emotion folder {:?}", file_name(&emo_dir)),
                ));
                continue;
            };
            for level_dir in sorted_dirs(&emo_dir)? {
                let level = file_name(&level_dir)
                    .strip_prefix("level_")
                    .and_then(|l| l.parse::<u8>().ok())
                    .filter(|l| (1..=3).contains(l));
                let Some(level) = level else {
                    skipped.push((level_dir, "not a level_1..level_3 folder".into()));
                    continue;
                };
                for clip_dir in sorted_dirs(&level_dir)? {
                    let hdf5 = clip_dir.join(HDF5_NAME);
                    if !hdf5.is_file() {
                        skipped.push((clip_dir, format!("no {HDF5_NAME}")));
                        continue;
                    }
                    found.push(Found {
                        hdf5,
                        subject: subject.clone(),
                        emotion,
                        level,
                        clip: file_name(&clip_dir),
                    });
                }
            }
        }
    }
    Ok((found, skipped))
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>, CorpusError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| CorpusError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// EMOTE's arrays for one clip: face `(T, 103)`, shape `(300,)` (first frame's).
pub fn read_hdf5(path: &Path) -> Result<(Vec<f32>, Vec<f32>, usize), CorpusError> {
    let fmt = |reason: String| CorpusError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let file = hdf5_reader::Hdf5File::open(path)
        .map_err(|e| fmt(format!("not a readable HDF5 file: {e}")))?;
    let read = |name: &str, width: usize| -> Result<(Vec<f32>, usize), CorpusError> {
        let ds = file
            .dataset(name)
            .map_err(|e| fmt(format!("dataset {name}: {e}")))?;
        let shape: Vec<usize> = ds.shape().iter().map(|&d| d as usize).collect();
        let t = match shape.as_slice() {
            [1, t, w] | [t, w] if *w == width => *t,
            _ => {
                return Err(fmt(format!(
                    "dataset {name} is {shape:?}, want (1, T, {width})"
                )));
            }
        };
        let arr = ds
            .read_array::<f32>()
            .map_err(|e| fmt(format!("dataset {name}: {e}")))?;
        let v: Vec<f32> = arr.iter().copied().collect();
        Ok((v, t))
    };
    let (exp, t) = read("exp", 100)?;
    let (jaw, tj) = read("jaw", 3)?;
    let (shape, ts) = read("shape", SHAPE_DIM)?;
    if t == 0 {
        return Err(fmt("exp has no frames".into()));
    }
    if tj != t || ts != t {
        return Err(fmt(format!(
            "frame counts differ: exp {t}, jaw {tj}, shape {ts}"
        )));
    }
    let mut face = Vec::with_capacity(t * FRAME_DIM);
    for i in 0..t {
        face.extend_from_slice(&exp[i * 100..(i + 1) * 100]);
        face.extend_from_slice(&jaw[i * 3..(i + 1) * 3]);
    }
    if face.iter().any(|v| !v.is_finite()) {
        return Err(fmt("exp or jaw contains NaN or infinity".into()));
    }
    Ok((face, shape[..SHAPE_DIM].to_vec(), t))
}

pub fn mead_audio_path(mead_root: &Path, f: &Found) -> PathBuf {
    mead_root
        .join(&f.subject)
        .join("audio")
        .join(f.emotion.name())
        .join(format!("level_{}", f.level))
        .join(format!("{}.m4a", f.clip))
}

/// Reads and aligns one clip.
pub fn prepare_clip(f: &Found, mead_root: &Path) -> Result<Clip, CorpusError> {
    let (face, shape, frames) = read_hdf5(&f.hdf5)?;
    let apath = mead_audio_path(mead_root, f);
    if !apath.is_file() {
        return Err(CorpusError::Format {
            path: apath,
            reason: "missing MEAD audio for this clip".into(),
        });
    }
    let audio = audio::load(&apath, SAMPLE_RATE)?;
    let ratio = audio.duration_s() / frames as f64;
    if !(MIN_SECONDS_PER_FRAME..=MAX_SECONDS_PER_FRAME).contains(&ratio) {
        return Err(CorpusError::Format {
            path: apath,
            reason: format!(
                "length mismatch: {:.3} s of audio for {frames} frames ({ratio:.4} s/frame, kept only in [{MIN_SECONDS_PER_FRAME}, {MAX_SECONDS_PER_FRAME}])",
                audio.duration_s()
            ),
        });
    }
    let audio = audio::stretch(&audio.samples, frames * SAMPLES_PER_FRAME)?;
    let gender = Gender::from_subject(&f.subject).expect("discover checked the id");
    Ok(Clip {
        meta: ClipMeta {
            name: ClipMeta::clip_name(&f.subject, f.emotion, f.level, &f.clip),
            subject: f.subject.clone(),
            gender,
            emotion: f.emotion,
            intensity: f.level,
            sentence: f.clip.parse().unwrap_or(0),
            frames,
            source_face: Some(f.hdf5.display().to_string()),
            source_audio: Some(apath.display().to_string()),
            transcript: None,
        },
        face,
        shape,
        audio,
    })
}

/// Prepares every clip (in parallel); clips already in `out` are skipped.
pub fn prepare(
    emote_root: &Path,
    mead_root: &Path,
    out: &Path,
    quiet: bool,
) -> Result<PrepareReport, CorpusError> {
    let (found, mut skipped) = discover(emote_root)?;
    if found.is_empty() {
        return Err(CorpusError::Format {
            path: emote_root.to_path_buf(),
            reason: format!(
                "no clips found ({} folders skipped): expected \
                 SUBJECT/front/EMOTION/level_K/CLIP/shape_pose_cam.hdf5 under it (EMOTE's \
                 reconstructions/EMICA-MEAD_flame2020 or the folder above it)",
                skipped.len()
            ),
        });
    }
    std::fs::create_dir_all(out).map_err(|e| CorpusError::io(out, e))?;
    let bar = crate::clip_bar("preparing", found.len(), quiet);
    let prepared = AtomicUsize::new(0);
    let already = AtomicUsize::new(0);
    let mut failures: Vec<Skipped> = found
        .par_iter()
        .filter_map(|f| {
            let name = ClipMeta::clip_name(&f.subject, f.emotion, f.level, &f.clip);
            let result = if store::is_prepared(out, &name) {
                already.fetch_add(1, Ordering::Relaxed);
                None
            } else {
                match prepare_clip(f, mead_root).and_then(|c| store::write_clip(out, &c)) {
                    Ok(()) => {
                        prepared.fetch_add(1, Ordering::Relaxed);
                        None
                    }
                    Err(e) => Some((f.hdf5.clone(), e.to_string())),
                }
            };
            bar.inc(1);
            result
        })
        .collect();
    bar.finish_and_clear();
    failures.sort();
    skipped.extend(failures);
    store::write_index(out, false, DESCRIPTION)?;
    Ok(PrepareReport {
        prepared: prepared.into_inner(),
        already: already.into_inner(),
        skipped,
    })
}
