//! `cli corpus prepare | synth | stats`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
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
        #[arg(long, default_value_t = 6)]
        subjects: usize,
        /// Sentences per emotion × intensity.
        #[arg(long, default_value_t = 2)]
        sentences: usize,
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
                .with_context(|| format!("preparing {}", out.display()))?;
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
            sentences,
            seed,
            quiet,
        } => {
            anyhow::ensure!(
                subjects > 0 && sentences > 0,
                "--subjects and --sentences must be at least 1"
            );
            let cfg = corpus::synth::SynthConfig {
                subjects,
                sentences,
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

fn stats(dir: &std::path::Path) -> Result<()> {
    let c = Corpus::open(dir)?;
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
    Ok(())
}
