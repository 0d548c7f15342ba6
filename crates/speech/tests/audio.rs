//! Decoding every container and sample format (fixtures from `tools/make_corpus_fixtures.py`)
//! and the resampler's behaviour.

mod common;

use std::path::{Path, PathBuf};

use speech::audio::{self, SPEECH_RATE};

fn fx(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Amplitude of `freq` in `x` (single-bin DFT), and the RMS of the rest.
fn tone_level(x: &[f32], rate: u32, freq: f64) -> (f64, f64) {
    let n = x.len() as f64;
    let (mut re, mut im) = (0.0, 0.0);
    for (i, &v) in x.iter().enumerate() {
        let p = 2.0 * std::f64::consts::PI * freq * i as f64 / rate as f64;
        re += v as f64 * p.cos();
        im -= v as f64 * p.sin();
    }
    let amp = 2.0 * (re * re + im * im).sqrt() / n;
    let total: f64 = x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / n;
    let rest = (total - amp * amp / 2.0).max(0.0).sqrt();
    (amp, rest)
}

#[test]
fn every_format_decodes_to_a_1khz_tone_at_16khz() {
    for (name, exact) in [
        ("tone_s16.wav", true),
        ("tone_s24.wav", true),
        ("tone_s32.wav", true),
        ("tone_f32.wav", true),
        ("tone_u8.wav", true),
        ("tone.flac", true),
        ("tone.mp3", false),
        ("tone.m4a", false),
        ("tone.ogg", false),
    ] {
        let a = audio::load_16k(&fx(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(a.sample_rate, SPEECH_RATE);
        if exact {
            assert_eq!(a.samples.len(), 8000, "{name}: 0.5 s at 16 kHz");
        } else {
            // Lossy codecs add priming and padding of up to a few frames.
            assert!(
                (a.samples.len() as i64 - 8000).abs() < 2000,
                "{name}: {}",
                a.samples.len()
            );
        }
        // Skip the edges (codec priming, filter ramps).
        let mid = &a.samples[1000..a.samples.len().min(7000)];
        let (amp, rest) = tone_level(mid, SPEECH_RATE, 1000.0);
        let tol = if name.contains("u8") { 0.02 } else { 0.01 };
        assert!(
            (amp - 0.5).abs() < tol + if exact { 0.0 } else { 0.02 },
            "{name}: 1 kHz level {amp}"
        );
        assert!(rest < 0.03, "{name}: residual {rest}");
    }
}

#[test]
fn resampler_keeps_frequency_and_level_and_removes_content_above_nyquist() {
    let rate = 44_100;
    let sig = |f: f64| -> Vec<f32> {
        (0..rate)
            .map(|i| (0.5 * (2.0 * std::f64::consts::PI * f * i as f64 / rate as f64).sin()) as f32)
            .collect()
    };
    let out = audio::resample(&sig(1000.0), rate, 16_000).unwrap();
    assert_eq!(out.len(), 16_000);
    let (amp, rest) = tone_level(&out[2000..14000], 16_000, 1000.0);
    assert!((amp - 0.5).abs() < 0.005, "level {amp}");
    assert!(rest < 0.005, "residual {rest}");
    // 10 kHz is above the new Nyquist (8 kHz): it must not alias into the output.
    let out = audio::resample(&sig(10_000.0), rate, 16_000).unwrap();
    let rms = (out[2000..14000]
        .iter()
        .map(|v| (*v as f64).powi(2))
        .sum::<f64>()
        / 12000.0)
        .sqrt();
    assert!(rms < 0.005, "aliased energy {rms}");
    // Upsampling and stretching keep length exact.
    assert_eq!(audio::resample(&out, 16_000, 48_000).unwrap().len(), 48_000);
    let s = audio::stretch(&sig(1000.0), 46_000).unwrap();
    assert_eq!(s.len(), 46_000);
}

#[test]
fn bad_audio_gives_an_error_naming_the_file() {
    for name in [
        "not_audio.wav",
        "empty.flac",
        "truncated.wav",
        "missing.flac",
    ] {
        let e = audio::load_16k(&fx(name)).unwrap_err().to_string();
        assert!(e.contains(name), "{name}: {e}");
    }
    let e = audio::load(&fx("tone.flac"), 0).unwrap_err().to_string();
    assert!(e.contains("sample rate"), "{e}");
    // A folder is named as a folder (it used to say "no suitable format reader found").
    let dir = tempfile::tempdir().unwrap();
    let e = audio::load_16k(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("is a folder") && e.contains(&dir.path().display().to_string()),
        "{e}"
    );
}

#[test]
fn audio_whose_length_is_an_exact_multiple_of_the_resampler_block_resamples() {
    // 43 × 1024 samples at 44.1 kHz once failed ("Insufficient buffer size 0"): the last,
    // empty partial block was handed to the resampler. One sample more always worked.
    for (rate, n) in [
        (44_100u32, 43 * 1024usize),
        (44_100, 43 * 1024 + 1),
        (96_000, 96 * 1024),
    ] {
        let x: Vec<f32> = (0..n)
            .map(|i| 0.5 * (2.0 * std::f32::consts::PI * 1000.0 * i as f32 / rate as f32).sin())
            .collect();
        let y = audio::resample(&x, rate, SPEECH_RATE)
            .unwrap_or_else(|e| panic!("{n} samples at {rate} Hz: {e}"));
        let want = (n as u64 * SPEECH_RATE as u64 + rate as u64 / 2) / rate as u64;
        assert_eq!(y.len() as u64, want, "{n} samples at {rate} Hz");
        let (amp, _) = tone_level(&y[200..y.len() - 200], SPEECH_RATE, 1000.0);
        assert!((amp - 0.5).abs() < 0.01, "{n} at {rate} Hz: level {amp}");
        // The same through a file, as `generate` reads it.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("block.wav");
        audio::write_wav(&path, &x, rate).unwrap();
        assert_eq!(audio::load_16k(&path).unwrap().samples.len() as u64, want);
    }
    // The exact-length stretch has the same boundary.
    let x = vec![0.1f32; 4 * 1024];
    assert_eq!(audio::stretch(&x, 3000).unwrap().len(), 3000);
}

#[test]
fn a_file_cut_short_is_an_error_not_a_shorter_clip() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["tone.flac", "tone.mp3"] {
        let bytes = std::fs::read(fx(name)).unwrap();
        let cut = dir.path().join(format!("cut_{name}"));
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = audio::load_16k(&cut).unwrap_err().to_string();
        assert!(
            e.contains("truncated") && e.contains(&format!("cut_{name}")),
            "{name}: {e}"
        );
        // The whole file still loads.
        assert!(audio::load_16k(&fx(name)).is_ok());
    }
}

/// `tone.m4a` with `edit` applied at the offset of its `atom`, written as `name` in a fresh
/// folder; `load_16k`'s error message.
fn load_edited_m4a(atom: &[u8; 4], name: &str, edit: impl FnOnce(&mut [u8])) -> String {
    let mut bytes = std::fs::read(fx("tone.m4a")).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == atom)
        .expect("tone.m4a has the atom");
    edit(&mut bytes[at..]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    audio::load_16k(&path).unwrap_err().to_string()
}

/// An M4A whose `esds` atom lacks its ES descriptor (a fuzzer finding: symphonia unwraps a
/// `None` there) is an error naming the file, not a panic.
#[test]
fn a_malformed_m4a_is_an_error_not_a_panic() {
    let e = load_edited_m4a(b"esds", "broken.m4a", |atom| {
        // After "esds": version and flags (4 bytes), then the ES descriptor's tag (0x03).
        assert_eq!(atom[8], 0x03);
        atom[8] = 0x7f;
    });
    assert!(
        e.contains("broken.m4a") && e.contains("the decoder failed"),
        "{e}"
    );
}

/// An M4A whose `stsc` table claims more entries than its atom holds (a fuzzer finding:
/// symphonia allocated 68 GB for it and the process aborted) is refused by name.
#[test]
fn an_m4a_with_an_impossible_table_count_is_refused_before_decoding() {
    let e = load_edited_m4a(b"stsc", "huge.m4a", |atom| {
        // After "stsc": version and flags (4 bytes), then the entry count.
        atom[8..12].copy_from_slice(&0x4000_0000u32.to_be_bytes());
    });
    assert!(
        e.contains("huge.m4a") && e.contains("stsc atom claims 1073741824 entries"),
        "{e}"
    );
}

/// The same table count inside a `moov` box whose size runs past the end of the file (the
/// fuzzer's 64-bit mutation found it: the check stopped at the box that did not fit and let
/// symphonia, which reads such a box to the end of the file, ask for 32 GB and abort).
#[test]
fn a_table_count_in_a_box_cut_short_is_refused_too() {
    let mut bytes = std::fs::read(fx("tone.m4a")).unwrap();
    let moov = bytes.windows(4).position(|w| w == b"moov").unwrap();
    let size = u32::from_be_bytes(bytes[moov - 4..moov].try_into().unwrap());
    bytes[moov - 4..moov].copy_from_slice(&(size + 64).to_be_bytes());
    let stsc = bytes.windows(4).position(|w| w == b"stsc").unwrap();
    bytes[stsc + 8..stsc + 12].copy_from_slice(&0x4000_0000u32.to_be_bytes());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut_short.m4a");
    std::fs::write(&path, bytes).unwrap();
    let e = audio::load_16k(&path).unwrap_err().to_string();
    assert!(
        e.contains("cut_short.m4a") && e.contains("stsc atom claims 1073741824 entries"),
        "{e}"
    );
}

/// A 16 kHz mono float WAV (hound writes any value, NaN and ±Inf included: a file may hold
/// anything).
fn float_wav(path: &Path, samples: &[f32]) {
    common::float_wav(path, 1, 16_000, samples);
}

/// NaN or ±Inf samples in a float file are refused with the file's name and where, not
/// passed on (NaN and Inf animated alike before).
#[test]
fn non_finite_samples_are_refused_by_name_and_time() {
    let dir = tempfile::tempdir().unwrap();
    for (bad, word) in [
        (f32::NAN, "NaN"),
        (f32::INFINITY, "inf"),
        (f32::NEG_INFINITY, "-inf"),
    ] {
        let mut x = vec![0.1f32; 16_000];
        x[8_000] = bad;
        let p = dir.path().join(format!("bad_{word}.wav"));
        float_wav(&p, &x);
        let e = audio::load_16k(&p).unwrap_err().to_string();
        assert!(e.contains(&p.display().to_string()), "{e}");
        assert!(e.contains("0.500 s") && e.contains(word), "{e}");
        // The same data at another rate goes through the resampler's path: refused too.
        let e48 = audio::load(&p, 48_000).unwrap_err().to_string();
        assert!(e48.contains("finite"), "{e48}");
    }
}

/// A named pipe is read once, to its end (it hung before: the decoder opened it twice), and
/// decodes to the same samples as the file.
#[test]
fn a_named_pipe_decodes_like_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("speech.fifo");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    for name in ["tone_s16.wav", "tone.flac", "tone.m4a"] {
        let src = fx(name);
        let writer = {
            let (src, fifo) = (src.clone(), fifo.clone());
            std::thread::spawn(move || std::fs::write(&fifo, std::fs::read(&src).unwrap()))
        };
        let piped = audio::load_16k(&fifo).unwrap_or_else(|e| panic!("{name}: {e}"));
        writer.join().unwrap().unwrap();
        let file = audio::load_16k(&src).unwrap();
        assert_eq!(piped, file, "{name}");
    }
}

/// `load_spooled` decodes into a temporary file what `load` decodes into memory: the same
/// samples for every container, with and without resampling (the resampler's delay and the
/// exact length are handled as the samples stream out), and read back window by window.
#[test]
fn spooled_decoding_gives_the_samples_of_decoding_into_memory() {
    for name in [
        "tone_s16.wav",
        "tone_f32.wav",
        "tone.flac",
        "tone.mp3",
        "tone.m4a",
    ] {
        for rate in [SPEECH_RATE, 44_100, 8_000] {
            let whole = audio::load(&fx(name), rate).unwrap();
            let spooled = audio::load_spooled(&fx(name), rate).unwrap();
            assert_eq!(spooled.len(), whole.samples.len(), "{name} at {rate} Hz");
            assert_eq!(spooled.samples().to_vec().unwrap(), whole.samples, "{name}");
            let mut part = Vec::new();
            spooled.samples().read(100, 400, &mut part).unwrap();
            assert_eq!(part, whole.samples[100..400], "{name}: a window");
        }
    }
}

/// Longer than one read chunk (65,536 samples) and resampled from a stereo 44.1 kHz WAV:
/// the chunks cover every sample once, in order, and a window across a chunk edge reads
/// back exactly.
#[test]
fn spooled_samples_are_read_back_in_chunks_and_windows() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.wav");
    let n = 44_100 * 5;
    let stereo: Vec<f32> = (0..2 * n)
        .map(|i| ((i / 2) as f32 * 0.013 + (i % 2) as f32).sin() * 0.4)
        .collect();
    common::float_wav(&path, 2, 44_100, &stereo);
    let whole = audio::load_16k(&path).unwrap().samples;
    let spooled = audio::load_16k_spooled(&path).unwrap();
    assert_eq!(whole.len(), 80_000);
    let mut chunks = Vec::new();
    let mut joined = Vec::new();
    spooled
        .samples()
        .for_each_chunk(|c| {
            chunks.push(c.len());
            joined.extend_from_slice(c);
        })
        .unwrap();
    assert_eq!(chunks, [65_536, 14_464]);
    assert_eq!(joined, whole);
    let mut window = Vec::new();
    spooled.samples().read(65_000, 70_000, &mut window).unwrap();
    assert_eq!(window, whole[65_000..70_000]);
    // Clamped at the end, as a window past the last sample is.
    spooled.samples().read(79_990, 90_000, &mut window).unwrap();
    assert_eq!(window, whole[79_990..]);
}
