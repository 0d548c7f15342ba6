//! Decoded samples held in memory or spooled to a temporary file, read window by window.
//!
//! An hour of speech at 16 kHz is 230 MB as `f32`: `cli generate` keeps it on disk while
//! the speech encoder reads it 30 s at a time, so its memory does not grow with the audio.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::sync::Mutex;

use crate::AudioError;

/// Mono samples at one rate, in a temporary file of little-endian `f32` values (deleted when
/// dropped). Made by [`crate::load_spooled`].
#[derive(Debug)]
pub struct Spooled {
    file: Mutex<File>,
    len: usize,
    pub sample_rate: u32,
}

/// Samples read from memory or from a [`Spooled`] file, with the same values either way.
#[derive(Clone, Copy, Debug)]
pub enum Samples<'a> {
    Memory(&'a [f32]),
    Spooled(&'a Spooled),
}

/// Samples read from a spooled file at a time (256 KiB).
const CHUNK: usize = 1 << 16;

impl Samples<'_> {
    pub fn len(&self) -> usize {
        match self {
            Samples::Memory(s) => s.len(),
            Samples::Spooled(s) => s.len,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Samples `[start, end)` (clamped to the length) into `out`, replacing its contents.
    pub fn read(&self, start: usize, end: usize, out: &mut Vec<f32>) -> Result<(), AudioError> {
        let end = end.min(self.len());
        let start = start.min(end);
        out.clear();
        match self {
            Samples::Memory(s) => out.extend_from_slice(&s[start..end]),
            Samples::Spooled(s) => s.read(start, end, out)?,
        }
        Ok(())
    }

    /// Calls `f` on consecutive chunks that together are every sample, in order.
    pub fn for_each_chunk(&self, mut f: impl FnMut(&[f32])) -> Result<(), AudioError> {
        match self {
            Samples::Memory(s) => f(s),
            Samples::Spooled(s) => {
                let mut buf = Vec::with_capacity(CHUNK);
                for start in (0..s.len).step_by(CHUNK) {
                    self.read(start, start + CHUNK, &mut buf)?;
                    f(&buf);
                }
            }
        }
        Ok(())
    }

    /// Every sample in memory.
    pub fn to_vec(&self) -> Result<Vec<f32>, AudioError> {
        let mut out = Vec::new();
        self.read(0, self.len(), &mut out)?;
        Ok(out)
    }
}

impl Spooled {
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn samples(&self) -> Samples<'_> {
        Samples::Spooled(self)
    }

    fn read(&self, start: usize, end: usize, out: &mut Vec<f32>) -> Result<(), AudioError> {
        let mut file = self.file.lock().unwrap_or_else(|p| p.into_inner());
        let mut bytes = vec![0u8; (end - start) * 4];
        file.seek(SeekFrom::Start(start as u64 * 4))
            .and_then(|_| file.read_exact(&mut bytes))
            .map_err(AudioError::Spool)?;
        out.extend(
            bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        );
        Ok(())
    }
}

/// Where a decoder's resampled output goes: a vector, or a temporary file.
pub(crate) enum Sink {
    Memory(Vec<f32>),
    File { w: BufWriter<File>, len: usize },
}

impl Sink {
    /// A sink writing to a new anonymous temporary file.
    pub(crate) fn temp_file() -> Result<Self, AudioError> {
        let f = tempfile::tempfile().map_err(AudioError::Spool)?;
        Ok(Sink::File {
            w: BufWriter::with_capacity(CHUNK * 4, f),
            len: 0,
        })
    }

    pub(crate) fn len(&self) -> usize {
        match self {
            Sink::Memory(v) => v.len(),
            Sink::File { len, .. } => *len,
        }
    }

    pub(crate) fn reserve(&mut self, n: usize) {
        if let Sink::Memory(v) = self {
            let _ = v.try_reserve_exact(n);
        }
    }

    pub(crate) fn extend(&mut self, s: &[f32]) -> Result<(), AudioError> {
        match self {
            Sink::Memory(v) => v.extend_from_slice(s),
            Sink::File { w, len } => {
                for v in s {
                    w.write_all(&v.to_le_bytes()).map_err(AudioError::Spool)?;
                }
                *len += s.len();
            }
        }
        Ok(())
    }

    /// Cut to, or padded with silence to, exactly `n` samples.
    pub(crate) fn resize(&mut self, n: usize) -> Result<(), AudioError> {
        match self {
            Sink::Memory(v) => v.resize(n, 0.0),
            Sink::File { w, len } => {
                if *len < n {
                    let pad = vec![0.0f32; n - *len];
                    return self.extend(&pad);
                }
                w.flush().map_err(AudioError::Spool)?;
                w.get_ref()
                    .set_len(n as u64 * 4)
                    .map_err(AudioError::Spool)?;
                *len = n;
            }
        }
        Ok(())
    }

    pub(crate) fn into_vec(self) -> Result<Vec<f32>, AudioError> {
        match self {
            Sink::Memory(v) => Ok(v),
            file => file.into_spooled(0)?.samples().to_vec(),
        }
    }

    pub(crate) fn into_spooled(self, sample_rate: u32) -> Result<Spooled, AudioError> {
        match self {
            Sink::Memory(v) => {
                let mut s = Sink::temp_file()?;
                s.extend(&v)?;
                s.into_spooled(sample_rate)
            }
            Sink::File { w, len } => {
                let file = w
                    .into_inner()
                    .map_err(|e| AudioError::Spool(e.into_error()))?;
                Ok(Spooled {
                    file: Mutex::new(file),
                    len,
                    sample_rate,
                })
            }
        }
    }
}
