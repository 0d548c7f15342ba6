//! `cli corpus prepare | synth | stats`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use corpus::{Corpus, SAMPLES_PER_FRAME};

#[derive(Args)]
pub struct CorpusArgs {
    #[command(subcommand)]
    command: CorpusCommand,
}

#[derive(Subcommand)]
enum CorpusCommand {
    /// Prepare 3DMEAD (EMOTE's reconstructions) + MEAD audio into the corpus format.
    Prepare {
        /// EMOTE's `reconstructions/EMICA-MEAD_flame2020` (or a folder above it).
        #[arg(long)]
        emote_root: PathBuf,
        /// MEAD root: `{SUBJECT}/audio/{emotion}/level_{k}/{clip}.m4a`.
        #[arg(long)]
        mead_root: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        quiet: bool,
    },
    /// Generate the synthetic talking corpus (espeak-ng speech, rule-based faces).
    Synth {
        #[arg(long, default_value = corpus::synth::DEFAULT_DIR)]
        out: PathBuf,
        /// Training subjects (ids MS01, WS01, MS02, …, each with its own voice).
        #[arg(long, default_value_t = 6)]
        subjects: usize,
        /// Further subjects only ever tested on (the unseen-voice test).
        #[arg(long, default_value_t = 1)]
        held_out: usize,
        /// Sentences per training subject and emotion × intensity.
        #[arg(long, default_value_t = 2)]
        sentences: usize,
        /// Speak these sentences (one per line) instead of the built-in Harvard sentences;
        /// split by line order into train / validation / test ranges (80 / 10 / 10).
        #[arg(long)]
        sentence_file: Option<PathBuf>,
        #[arg(long, default_value_t = 7)]
        seed: u64,
        #[arg(long)]
        quiet: bool,
    },
    /// Clips per subject, emotion and intensity; durations; alignment checks.
    Stats { dir: PathBuf },
}

pub fn run(args: CorpusArgs) -> Result<()> {
    match args.command {
        CorpusCommand::Prepare {
            emote_root,
            mead_root,
            out,
            quiet,
        } => {
            let report = corpus::emote::prepare(&emote_root, &mead_root, &out, quiet)
                .with_context(|| {
                    format!(
                        "preparing {} from {} (audio from {})",
                        out.display(),
                        emote_root.display(),
                        mead_root.display()
                    )
                })?;
            println!(
                "prepared {} clips ({} already there), skipped {}",
                report.prepared,
                report.already,
                report.skipped.len()
            );
            for (path, why) in &report.skipped {
                println!("  skipped {}: {why}", path.display());
            }
            println!("index: {}", out.join("index.json").display());
            Ok(())
        }
        CorpusCommand::Synth {
            out,
            subjects,
            held_out,
            sentences,
            sentence_file,
            seed,
            quiet,
        } => {
            anyhow::ensure!(
                (1..=100).contains(&subjects) && (1..=100).contains(&sentences) && held_out <= 100,
                "--subjects and --sentences must be 1 to 100, --held-out at most 100"
            );
            let sentence_list = match &sentence_file {
                Some(path) => Some(read_sentences(path)?),
                None => None,
            };
            let cfg = corpus::synth::SynthConfig {
                subjects,
                held_out,
                sentences,
                sentence_list,
                seed,
                quiet,
            };
            let index = corpus::synth::generate(&out, &cfg)?;
            println!(
                "SYNTHETIC corpus: {} clips in {}",
                index.clips.len(),
                out.display()
            );
            Ok(())
        }
        CorpusCommand::Stats { dir } => stats(&dir),
    }
}

/// One sentence per line; blank lines and lines starting with `#` are skipped.
fn read_sentences(path: &std::path::Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading sentence file {}", path.display()))?;
    let list: Vec<String> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_string)
        .collect();
    if list.len() < 3 {
        bail!(
            "{}: {} sentence(s); at least 3 are needed (train, validation and test ranges)",
            path.display(),
            list.len()
        );
    }
    if let Some(l) = list.iter().find(|l| l.chars().count() > 500) {
        bail!(
            "{}: a sentence of {} characters (at most 500): {:.40}…",
            path.display(),
            l.chars().count(),
            l
        );
    }
    Ok(list)
}

fn stats(dir: &std::path::Path) -> Result<()> {
    let c = Corpus::open(dir)?;
    print_counts(dir, &c);
    // Every clip's arrays are opened and checked against the index (not only counted).
    let bad_faces = check_faces(&c);
    let bad = check_audio(&c);
    if bad_faces + bad > 0 {
        bail!(
            "{}: {} clip(s) with unreadable faces and {} with unreadable or misaligned audio (listed above)",
            dir.display(),
            bad_faces,
            bad
        );
    }
    Ok(())
}

/// Clips per subject and per emotion × intensity, and the total length.
fn print_counts(dir: &std::path::Path, c: &Corpus) {
    let clips = c.clips();
    println!(
        "{}: {} clips{}",
        dir.display(),
        clips.len(),
        if c.index.synthetic {
            " (SYNTHETIC)"
        } else {
            ""
        }
    );
    let mut by_subject: BTreeMap<&str, usize> = BTreeMap::new();
    let mut by_condition: BTreeMap<(String, u8), usize> = BTreeMap::new();
    let mut frames = 0usize;
    for m in clips {
        *by_subject.entry(&m.subject).or_default() += 1;
        *by_condition
            .entry((m.emotion.to_string(), m.intensity))
            .or_default() += 1;
        frames += m.frames;
    }
    println!("subjects ({}):", by_subject.len());
    for (s, n) in &by_subject {
        println!("  {s:<8} {n}");
    }
    println!("emotion × intensity:");
    for ((e, l), n) in &by_condition {
        println!("  {e:<10} level {l}  {n}");
    }
    println!(
        "total: {frames} frames, {:.1} s ({:.1} min)",
        frames as f64 / 25.0,
        frames as f64 / 25.0 / 60.0
    );
}

/// Opens every clip's face arrays against the index; how many fail (each listed).
fn check_faces(c: &Corpus) -> usize {
    let clips = c.clips();
    let mut bad = 0usize;
    for m in clips {
        if let Err(e) = c.load_face(m) {
            bad += 1;
            println!("  unreadable face: {e}");
        }
    }
    println!(
        "faces: {}/{} clips open with the frames and shape the index records",
        clips.len() - bad,
        clips.len()
    );
    bad
}

/// Decodes every clip's audio: how many are unreadable or not exactly 640 samples a face
/// frame (each listed).
fn check_audio(c: &Corpus) -> usize {
    let clips = c.clips();
    let mut bad = 0usize;
    for m in clips {
        let path = c.audio_path(m);
        match speech::audio::load(&path, corpus::SAMPLE_RATE) {
            Ok(a) if a.samples.len() == m.frames * SAMPLES_PER_FRAME => {}
            Ok(a) => {
                bad += 1;
                println!(
                    "  misaligned {}: {} samples for {} frames (want {})",
                    m.name,
                    a.samples.len(),
                    m.frames,
                    m.frames * SAMPLES_PER_FRAME
                );
            }
            Err(e) => {
                bad += 1;
                println!("  unreadable: {e}");
            }
        }
    }
    println!(
        "alignment: {}/{} clips have exactly frames × 640 samples at 16 kHz",
        clips.len() - bad,
        clips.len()
    );
    bad
}
