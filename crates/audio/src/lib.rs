//! Audio in: any common container and sample format → mono `f32` at a chosen rate.
//!
//! WAV goes through hound; FLAC, MP3, AAC in MP4/M4A (MEAD's format) and Ogg Vorbis go
//! through symphonia. Channels are averaged; the rate is changed with rubato's FFT
//! resampler (band-limited, anti-aliased), streaming packet by packet so that memory stays
//! bounded by the output, not the decoded source.

mod samples;

use std::fs::File;
use std::path::{Path, PathBuf};

use samples::Sink;
pub use samples::{Samples, Spooled};

use rubato::{FftFixedIn, Resampler};
use symphonia::core::audio::{AudioBufferRef, SampleBuffer};
use symphonia::core::codecs::{CODEC_TYPE_NULL, Decoder, DecoderOptions};
use symphonia::core::errors::Error as SymError;
use symphonia::core::formats::{FormatOptions, FormatReader};
use symphonia::core::io::MediaSourceStream;
use symphonia::core::meta::MetadataOptions;
use symphonia::core::probe::Hint;

/// The rate every speech encoder here expects.
pub const SPEECH_RATE: u32 = 16_000;

#[derive(Debug, thiserror::Error)]
pub enum AudioError {
    #[error("{path}: cannot open: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a readable audio file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: contains no audio samples")]
    Empty { path: PathBuf },
    #[error("{path}: invalid sample rate {rate}")]
    Rate { path: PathBuf, rate: u32 },
    #[error("sample at {at_s:.3} s is {value}: audio must hold finite samples")]
    NonFinite { at_s: f64, value: f32 },
    #[error("resampling {from} Hz → {to} Hz failed: {reason}")]
    Resample { from: u32, to: u32, reason: String },
    #[error("the decoded audio's temporary file: {0}")]
    Spool(std::io::Error),
    #[error("{}: the temporary file its decoded samples go to: {source}", path.display())]
    SpoolOf {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Mono samples in [−1, 1] and their rate.
#[derive(Clone, Debug, PartialEq)]
pub struct Audio {
    pub samples: Vec<f32>,
    pub sample_rate: u32,
}

impl Audio {
    pub fn duration_s(&self) -> f64 {
        self.samples.len() as f64 / self.sample_rate as f64
    }
}

/// Decodes `path` to mono at `rate` Hz.
pub fn load(path: &Path, rate: u32) -> Result<Audio, AudioError> {
    Ok(Audio {
        samples: decode(path, rate, Sink::Memory(Vec::new()))?.into_vec()?,
        sample_rate: rate,
    })
}

/// Decodes `path` to mono at `rate` Hz into a temporary file instead of memory: the same
/// samples as [`load`], read back window by window ([`Samples`]).
pub fn load_spooled(path: &Path, rate: u32) -> Result<Spooled, AudioError> {
    let name = |e| match e {
        AudioError::Spool(source) => AudioError::SpoolOf {
            path: path.to_path_buf(),
            source,
        },
        e => e,
    };
    let sink = Sink::temp_file().map_err(name)?;
    decode(path, rate, sink)
        .and_then(|s| s.into_spooled(rate))
        .map_err(name)
}

/// [`load_spooled`] at 16 kHz.
pub fn load_16k_spooled(path: &Path) -> Result<Spooled, AudioError> {
    load_spooled(path, SPEECH_RATE)
}

fn decode(path: &Path, rate: u32, sink: Sink) -> Result<Sink, AudioError> {
    let fmt_err = |reason: String| AudioError::Format {
        path: path.to_path_buf(),
        reason,
    };
    if rate == 0 {
        return Err(AudioError::Rate {
            path: path.to_path_buf(),
            rate,
        });
    }
    if path.is_dir() {
        return Err(fmt_err(
            "is a folder; give one audio file (WAV, FLAC, MP3, M4A/AAC or Ogg Vorbis)".into(),
        ));
    }
    // A named pipe or `<(…)` can be read once only, and the decoders below open their file
    // more than once: such a stream is read to its end into a temporary file first.
    if let Some(spool) = spool_stream(path)? {
        return decode(spool.path(), rate, sink).map_err(|e| rename_path(e, spool.path(), path));
    }
    let is_wav = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("wav"));
    let out = if is_wav {
        load_wav(path, rate, sink).map_err(fmt_err)?
    } else {
        if let Err(reason) = check_mp4_tables(path) {
            return Err(fmt_err(format!("malformed MP4: {reason}")));
        }
        // symphonia 0.5 can panic on malformed containers (found by `crates/fuzz`: an MP4
        // `esds` atom without its ES descriptor unwraps a `None`); a bad file must be an error
        // naming it, not a crash.
        catch_quietly(|| load_symphonia(path, rate, sink)).map_err(|p| {
            let what = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown".into());
            fmt_err(format!("malformed file: the decoder failed ({what})"))
        })??
    };
    if out.len() == 0 {
        return Err(AudioError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

/// Reads `path` into a temporary file named by its content's container when it is not a
/// regular file (a pipe, a process substitution, a character device); `None` for a file.
fn spool_stream(path: &Path) -> Result<Option<tempfile::NamedTempFile>, AudioError> {
    let io = |error| AudioError::Io {
        path: path.to_path_buf(),
        error,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(io)?;
    let mut spool = tempfile::Builder::new()
        .suffix(&format!(".{}", sniff_extension(&bytes)))
        .tempfile()
        .map_err(io)?;
    std::io::Write::write_all(&mut spool, &bytes).map_err(io)?;
    Ok(Some(spool))
}

/// The error of decoding `spooled` as the error of `original`.
fn rename_path(e: AudioError, spooled: &Path, original: &Path) -> AudioError {
    let swap = |p: PathBuf| {
        if p == spooled {
            original.to_path_buf()
        } else {
            p
        }
    };
    match e {
        AudioError::Io { path, error } => AudioError::Io {
            path: swap(path),
            error,
        },
        AudioError::Format { path, reason } => AudioError::Format {
            path: swap(path),
            reason,
        },
        AudioError::Empty { path } => AudioError::Empty { path: swap(path) },
        AudioError::Rate { path, rate } => AudioError::Rate {
            path: swap(path),
            rate,
        },
        other => other,
    }
}

/// The container an audio file's first bytes name (the decoders pick the codec by content;
/// the extension only routes WAV to its own reader).
pub fn sniff_extension(b: &[u8]) -> &'static str {
    if b.starts_with(b"RIFF") || b.starts_with(b"RIFX") {
        "wav"
    } else if b.starts_with(b"fLaC") {
        "flac"
    } else if b.starts_with(b"OggS") {
        "ogg"
    } else if b.len() > 8 && &b[4..8] == b"ftyp" {
        "m4a"
    } else {
        "mp3"
    }
}

/// Decodes `path` to mono at 16 kHz.
pub fn load_16k(path: &Path) -> Result<Audio, AudioError> {
    load(path, SPEECH_RATE)
}

fn load_wav(path: &Path, rate: u32, sink: Sink) -> Result<Sink, String> {
    let mut reader = hound::WavReader::open(path).map_err(|e| e.to_string())?;
    let spec = reader.spec();
    if spec.sample_rate == 0 || spec.channels == 0 {
        return Err(format!(
            "header says {} Hz, {} channels",
            spec.sample_rate, spec.channels
        ));
    }
    let channels = spec.channels as usize;
    let mut stream =
        Stream::new(spec.sample_rate, rate, channels, sink).map_err(|e| e.to_string())?;
    stream.expect(reader.duration() as u64);
    let mut block = Vec::with_capacity(4096 * channels);
    macro_rules! pump {
        ($iter:expr, $scale:expr) => {
            for s in $iter {
                let s = s.map_err(|e| format!("truncated or corrupt samples: {e}"))?;
                block.push(s as f32 * $scale);
                if block.len() == 4096 * channels {
                    stream.push_interleaved(&block).map_err(|e| e.to_string())?;
                    block.clear();
                }
            }
        };
    }
    match spec.sample_format {
        hound::SampleFormat::Float => pump!(reader.samples::<f32>(), 1.0),
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample - 1)) as f32;
            pump!(reader.samples::<i32>(), scale)
        }
    }
    stream.push_interleaved(&block).map_err(|e| e.to_string())?;
    stream.finish().map_err(|e| e.to_string())
}

/// Samples a decoded file may fall short of its header's length (encoder priming and padding)
/// before it counts as truncated.
const TRUNCATION_SLACK: usize = 4608;

fn load_symphonia(path: &Path, rate: u32, sink: Sink) -> Result<Sink, AudioError> {
    let fmt_err = |reason: String| AudioError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let mut format = open_format(path)?;
    let track = format
        .tracks()
        .iter()
        .find(|t| t.codec_params.codec != CODEC_TYPE_NULL)
        .ok_or_else(|| fmt_err("no audio track".into()))?;
    let track_id = track.id;
    // Containers whose last block is padded (FLAC) state the true length here.
    let n_frames = track.codec_params.n_frames.map(|n| n as usize);
    let source_rate = track.codec_params.sample_rate.unwrap_or(0);
    if source_rate == 0 {
        return Err(AudioError::Rate {
            path: path.to_path_buf(),
            rate: source_rate,
        });
    }
    let mut decoder = symphonia::default::get_codecs()
        .make(&track.codec_params, &DecoderOptions::default())
        .map_err(|e| fmt_err(e.to_string()))?;
    let mut sink = Some(sink);
    let mut stream: Option<Stream> = None;
    let mut buf: Option<SampleBuffer<f32>> = None;
    while let Some(decoded) = next_block(format.as_mut(), decoder.as_mut(), track_id, path)? {
        let spec = *decoded.spec();
        let channels = spec.channels.count();
        if buf
            .as_ref()
            .is_none_or(|b| b.capacity() < decoded.capacity() * channels)
        {
            buf = Some(SampleBuffer::new(decoded.capacity() as u64, spec));
        }
        let b = buf.as_mut().expect("sample buffer was just made");
        b.copy_interleaved_ref(decoded);
        if let Some(sink) = sink.take() {
            let mut s = Stream::new(source_rate, rate, channels, sink)
                .map_err(|e| fmt_err(e.to_string()))?;
            s.limit = n_frames;
            if let Some(n) = n_frames {
                s.expect(n as u64);
            }
            stream = Some(s);
        }
        let s = stream.as_mut().expect("stream was just made");
        s.push_interleaved(b.samples())
            .map_err(|e| fmt_err(e.to_string()))?;
    }
    // A file cut short decodes without error up to where it stops: compare with the length
    // its header states (allowing one block of slack), so it is not silently half a clip.
    if let (Some(n), Some(s)) = (n_frames, stream.as_ref())
        && s.received + TRUNCATION_SLACK < n
    {
        return Err(fmt_err(format!(
            "truncated: the header says {n} samples at {source_rate} Hz, only {} could be decoded",
            s.received
        )));
    }
    match stream {
        Some(s) => s.finish().map_err(|e| fmt_err(e.to_string())),
        None => Err(AudioError::Empty {
            path: path.to_path_buf(),
        }),
    }
}

/// The file's container, probed (its extension as the hint).
fn open_format(path: &Path) -> Result<Box<dyn FormatReader>, AudioError> {
    let file = File::open(path).map_err(|error| AudioError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let mss = MediaSourceStream::new(Box::new(file), Default::default());
    let mut hint = Hint::new();
    if let Some(ext) = path.extension().and_then(|e| e.to_str()) {
        hint.with_extension(ext);
    }
    let probed = symphonia::default::get_probe()
        .format(
            &hint,
            mss,
            &FormatOptions::default(),
            &MetadataOptions::default(),
        )
        .map_err(|e| AudioError::Format {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    Ok(probed.format)
}

/// The next decoded block of track `track_id`, or `None` at the end of the stream. A damaged
/// packet is skipped, as every player does.
fn next_block<'d>(
    format: &mut dyn FormatReader,
    decoder: &'d mut dyn Decoder,
    track_id: u32,
    path: &Path,
) -> Result<Option<AudioBufferRef<'d>>, AudioError> {
    let fmt_err = |reason: String| AudioError::Format {
        path: path.to_path_buf(),
        reason,
    };
    loop {
        let packet = match format.next_packet() {
            Ok(p) => p,
            Err(SymError::IoError(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                return Ok(None);
            }
            Err(SymError::ResetRequired) => return Ok(None),
            Err(e) => return Err(fmt_err(format!("reading packets: {e}"))),
        };
        if packet.track_id() != track_id {
            continue;
        }
        match decoder.decode(&packet) {
            Ok(_) => break,
            Err(SymError::DecodeError(_)) => continue,
            Err(e) => return Err(fmt_err(format!("decoding: {e}"))),
        }
    }
    Ok(Some(decoder.last_decoded()))
}

/// Downmixes interleaved input and resamples it in fixed chunks as it arrives.
struct Stream {
    from: u32,
    to: u32,
    channels: usize,
    pending: Vec<f32>,
    /// Input frames accepted so far, and the most that will be accepted.
    received: usize,
    limit: Option<usize>,
    consumed: usize,
    out: Sink,
    /// Output samples still to drop: the resampler's delay.
    skip: usize,
    resampler: Option<FftFixedIn<f32>>,
}

impl Stream {
    fn new(from: u32, to: u32, channels: usize, out: Sink) -> Result<Self, AudioError> {
        let resampler: Option<FftFixedIn<f32>> = if from == to {
            None
        } else {
            Some(
                FftFixedIn::<f32>::new(from as usize, to as usize, 1024, 2, 1).map_err(|e| {
                    AudioError::Resample {
                        from,
                        to,
                        reason: e.to_string(),
                    }
                })?,
            )
        };
        Ok(Self {
            from,
            to,
            channels: channels.max(1),
            pending: Vec::new(),
            received: 0,
            limit: None,
            consumed: 0,
            out,
            skip: resampler.as_ref().map_or(0, |r| r.output_delay()),
            resampler,
        })
    }

    /// Reserves the output for `input_frames` frames at the source rate (a header's count),
    /// so an hour of speech is not grown by doubling (up to twice its 230 MB at 16 kHz, three
    /// times while a growth copies). A count past a day is not trusted; a reservation the
    /// system refuses is skipped (the vector then grows as it would have).
    fn expect(&mut self, input_frames: u64) {
        const DAY_S: u64 = 86_400;
        if input_frames == 0 || input_frames > DAY_S * self.from as u64 {
            return;
        }
        let out = input_frames as u128 * self.to as u128 / self.from as u128;
        // The resampler's delay and its last block come on top before they are cut.
        self.out.reserve(out as usize + 8192);
    }

    fn push_interleaved(&mut self, data: &[f32]) -> Result<(), AudioError> {
        let c = self.channels;
        // Float formats can hold NaN and ±Inf, which would pass through every encoder to a
        // face of NaN (or an arbitrary one): refused by position.
        if let Some(i) = data.iter().position(|x| !x.is_finite()) {
            return Err(AudioError::NonFinite {
                at_s: (self.received + i / c) as f64 / self.from as f64,
                value: data[i],
            });
        }
        let room = self
            .limit
            .map_or(usize::MAX, |l| l.saturating_sub(self.received));
        let before = self.pending.len();
        self.pending.extend(
            data.chunks_exact(c)
                .take(room)
                .map(|frame| frame.iter().sum::<f32>() / c as f32),
        );
        self.received += self.pending.len() - before;
        self.drain(false)
    }

    fn drain(&mut self, last: bool) -> Result<(), AudioError> {
        let (from, to) = (self.from, self.to);
        let err = |e: rubato::ResampleError| AudioError::Resample {
            from,
            to,
            reason: e.to_string(),
        };
        let Some(r) = self.resampler.as_mut() else {
            self.consumed += self.pending.len();
            self.out.extend(&self.pending)?;
            self.pending.clear();
            return Ok(());
        };
        let mut start = 0;
        while self.pending.len() - start >= r.input_frames_next() {
            let n = r.input_frames_next();
            let chunk = &self.pending[start..start + n];
            let res = r.process(&[chunk], None).map_err(err)?;
            emit(&mut self.out, &mut self.skip, &res[0])?;
            start += n;
        }
        self.consumed += start;
        self.pending.drain(..start);
        // An empty remainder (the input was an exact multiple of the block) has nothing to
        // add: rubato refuses a zero-length partial block, and `finish` flushes the tail.
        if last && !self.pending.is_empty() {
            let rest = std::mem::take(&mut self.pending);
            self.consumed += rest.len();
            let res = r
                .process_partial(Some(&[rest.as_slice()]), None)
                .map_err(err)?;
            emit(&mut self.out, &mut self.skip, &res[0])?;
        }
        Ok(())
    }

    /// The output, exactly the input's length at the new rate (the filter's delay removed).
    fn finish(mut self) -> Result<Sink, AudioError> {
        self.drain(true)?;
        let want = ((self.consumed as u128 * self.to as u128 + self.from as u128 / 2)
            / self.from as u128) as usize;
        if let Some(r) = self.resampler.as_mut() {
            // Flush the filter's tail with silence until the delayed output is complete.
            let (from, to) = (self.from, self.to);
            while self.out.len() < want {
                let res =
                    r.process_partial::<&[f32]>(None, None)
                        .map_err(|e| AudioError::Resample {
                            from,
                            to,
                            reason: e.to_string(),
                        })?;
                if res[0].is_empty() {
                    break;
                }
                emit(&mut self.out, &mut self.skip, &res[0])?;
            }
        }
        self.out.resize(want)?;
        Ok(self.out)
    }
}

/// Appends a resampled block to `out`, dropping what is left of the filter's delay first.
fn emit(out: &mut Sink, skip: &mut usize, block: &[f32]) -> Result<(), AudioError> {
    let k = (*skip).min(block.len());
    *skip -= k;
    out.extend(&block[k..])
}

/// Resamples a mono signal held in memory.
pub fn resample(samples: &[f32], from: u32, to: u32) -> Result<Vec<f32>, AudioError> {
    resample_interleaved(samples, 1, from, to)
}

/// Interleaved samples of `channels` channels held in memory → mono at `to` Hz, exactly as
/// [`load`] makes a file of them (channels averaged, the same resampler); non-finite samples
/// are refused by time.
pub fn resample_interleaved(
    samples: &[f32],
    channels: usize,
    from: u32,
    to: u32,
) -> Result<Vec<f32>, AudioError> {
    let mut s = Stream::new(from, to, channels, Sink::Memory(Vec::new()))?;
    s.push_interleaved(samples)?;
    s.finish()?.into_vec()
}

/// Writes mono samples as a 16-bit PCM WAV file.
pub fn write_wav(path: &Path, samples: &[f32], rate: u32) -> Result<(), AudioError> {
    let io = |e: hound::Error| AudioError::Format {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut w = hound::WavWriter::create(path, spec).map_err(io)?;
    for &s in samples {
        w.write_sample(to_i16(s)).map_err(io)?;
    }
    w.finalize().map_err(io)
}

/// Rounds a [−1, 1] sample to 16-bit PCM with clipping.
pub fn to_i16(s: f32) -> i16 {
    (s * 32768.0).round().clamp(-32768.0, 32767.0) as i16
}

/// Stretches (or squeezes) a signal to exactly `target` samples with band-limited sinc
/// interpolation — what the reference pipeline does to make audio cover `T × 40 ms`.
pub fn stretch(samples: &[f32], target: usize) -> Result<Vec<f32>, AudioError> {
    use rubato::{SincFixedIn, SincInterpolationParameters, SincInterpolationType, WindowFunction};
    if samples.is_empty() || target == 0 {
        return Ok(vec![0.0; target]);
    }
    if samples.len() == target {
        return Ok(samples.to_vec());
    }
    let ratio = target as f64 / samples.len() as f64;
    let err = |e: String| AudioError::Resample {
        from: samples.len() as u32,
        to: target as u32,
        reason: e,
    };
    let params = SincInterpolationParameters {
        sinc_len: 128,
        f_cutoff: 0.95,
        oversampling_factor: 128,
        interpolation: SincInterpolationType::Cubic,
        window: WindowFunction::BlackmanHarris2,
    };
    let mut r =
        SincFixedIn::<f32>::new(ratio, 1.0, params, 1024, 1).map_err(|e| err(e.to_string()))?;
    let mut out = Vec::with_capacity(target + 2048);
    let mut pos = 0;
    while samples.len() - pos >= r.input_frames_next() {
        let n = r.input_frames_next();
        let res = r
            .process(&[&samples[pos..pos + n]], None)
            .map_err(|e| err(e.to_string()))?;
        out.extend_from_slice(&res[0]);
        pos += n;
    }
    if pos < samples.len() {
        let res = r
            .process_partial(Some(&[&samples[pos..]]), None)
            .map_err(|e| err(e.to_string()))?;
        out.extend_from_slice(&res[0]);
    }
    let delay = r.output_delay();
    while out.len() < delay + target {
        let res = r
            .process_partial::<&[f32]>(None, None)
            .map_err(|e| err(e.to_string()))?;
        if res[0].is_empty() {
            break;
        }
        out.extend_from_slice(&res[0]);
    }
    out.drain(..delay.min(out.len()));
    out.resize(target, 0.0);
    Ok(out)
}

thread_local! {
    /// Set while [`catch_quietly`] runs on this thread.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` and catches a panic in it, without the panic hook printing "thread … panicked"
/// and a backtrace for it: the caller turns the panic into an error that names the file, and
/// a user (or a server's log) should see that error alone, not what reads as a crash. The
/// hook is wrapped once per process and stays quiet only on this thread while `f` runs, so
/// a panic anywhere else is printed as before.
fn catch_quietly<R>(f: impl FnOnce() -> R) -> std::thread::Result<R> {
    static WRAP: std::sync::Once = std::sync::Once::new();
    WRAP.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(std::cell::Cell::get) {
                previous(info)
            }
        }));
    });
    let was = QUIET.with(|q| q.replace(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    result
}

/// For MP4/M4A files (an `ftyp` box first): every sample-table atom's entry count must fit in
/// the atom. symphonia 0.5 allocates `count × entry` bytes before reading them, so a corrupt
/// count (found by `crates/fuzz`: an `stsc` atom asking for 68 GB) aborts the process; this
/// walk refuses such a file first. Hand-written because it is the one check the decoder lacks.
fn check_mp4_tables(path: &Path) -> Result<(), String> {
    let mut head = [0u8; 8];
    {
        use std::io::Read;
        let Ok(mut f) = std::fs::File::open(path) else {
            return Ok(()); // the decoder reports it
        };
        if f.read_exact(&mut head).is_err() || &head[4..8] != b"ftyp" {
            return Ok(());
        }
    }
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    walk_mp4(&bytes, 0)
}

fn walk_mp4(b: &[u8], depth: usize) -> Result<(), String> {
    const CONTAINERS: [&[u8; 4]; 5] = [b"moov", b"trak", b"mdia", b"minf", b"stbl"];
    let mut at = 0usize;
    while at + 8 <= b.len() {
        let mut size = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as u64;
        let kind: [u8; 4] = [b[at + 4], b[at + 5], b[at + 6], b[at + 7]];
        let mut header = 8usize;
        if size == 1 {
            if at + 16 > b.len() {
                return Err("truncated 64-bit box size".into());
            }
            size = u64::from_be_bytes(b[at + 8..at + 16].try_into().expect("8 bytes"));
            header = 16;
        } else if size == 0 {
            size = (b.len() - at) as u64;
        }
        if size < header as u64 {
            // Let the decoder describe box-level damage; only table counts are checked here.
            return Ok(());
        }
        // A box that runs past the end of the file is checked as far as it goes: symphonia
        // reads such a box to the end of the file too (the fuzzer found a `moov` 23 bytes too
        // long around an `stsc` count that made it ask for 32 GB).
        let end = (at as u64).saturating_add(size).min(b.len() as u64) as usize;
        let body = &b[at + header..end];
        if depth < 8 && CONTAINERS.iter().any(|c| **c == kind) {
            walk_mp4(body, depth + 1)?;
        } else {
            let entry = match &kind {
                b"stsc" => Some((4, 12)),
                b"stts" | b"ctts" | b"co64" => Some((4, 8)),
                b"stco" | b"stss" => Some((4, 4)),
                b"stsz" => Some((8, 4)),
                _ => None,
            };
            if let Some((count_at, width)) = entry
                && body.len() >= count_at + 4
            {
                let count =
                    u32::from_be_bytes(body[count_at..count_at + 4].try_into().expect("4 bytes"))
                        as u64;
                // stsz with a fixed sample size has no table.
                let fixed = &kind == b"stsz"
                    && body.len() >= 8
                    && u32::from_be_bytes(body[4..8].try_into().expect("4 bytes")) != 0;
                let room = (body.len() - count_at - 4) as u64;
                if !fixed && count * width > room {
                    return Err(format!(
                        "its {} atom claims {count} entries in {room} bytes",
                        String::from_utf8_lossy(&kind)
                    ));
                }
            }
        }
        at = end;
    }
    Ok(())
}
