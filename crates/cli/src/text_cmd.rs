use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use burn::tensor::Device;
use flame::npy::NpyArray;
use text::{LearnedText, LearnedVocab, TextEncoder};

use vqface::assets::ensure_parent;

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum EncoderKind {
    Clip,
    Minilm,
    Learned,
}

#[derive(clap::Args)]
pub struct TextArgs {
    #[arg(long, value_enum)]
    encoder: EncoderKind,
    /// Model folder (Hugging Face layout). MiniLM defaults to the copy tools/setup.sh fetches.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Output embeddings (N, D) float32.
    #[arg(long)]
    out: PathBuf,
    /// Width of the `learned` encoder (untrained here: seeded random word vectors; default
    /// 64). The pretrained ones have their own.
    #[arg(long)]
    dim: Option<usize>,
    /// Sentences to encode.
    #[arg(required = true)]
    sentences: Vec<String>,
}

/// Widest embedding the `learned` text encoder makes.
pub const MAX_DIM: usize = 8192;

/// Width of the `learned` encoder without `--dim`.
const DEFAULT_DIM: usize = 64;

pub fn run(a: TextArgs) -> Result<()> {
    let dim = match (a.encoder, a.dim) {
        (EncoderKind::Learned, d) => d.unwrap_or(DEFAULT_DIM),
        (_, Some(d)) => {
            bail!("--dim {d}: the width of --encoder learned; a pretrained encoder has its own")
        }
        (_, None) => DEFAULT_DIM,
    };
    if !(1..=MAX_DIM).contains(&dim) {
        bail!("--dim {dim}: 1 to {MAX_DIM}");
    }
    if let Some(i) = a.sentences.iter().position(|t| t.trim().is_empty()) {
        bail!("sentence {}: empty; give the text to encode", i + 1);
    }
    let device = Device::flex();
    let s: Vec<&str> = a.sentences.iter().map(String::as_str).collect();
    let emb = match a.encoder {
        EncoderKind::Clip => {
            let dir = a
                .weights
                .context("--encoder clip needs --weights DIR (a Hugging Face CLIP folder)")?;
            let clip = text::load_clip(&dir, &device)?;
            clip.encode(&s, &device)?
        }
        EncoderKind::Minilm => {
            let dir = a
                .weights
                .unwrap_or_else(vqface::encoders::default_minilm_dir);
            if !dir.join("config.json").is_file() {
                bail!(
                    "{}: no MiniLM model here; run tools/setup.sh or pass --weights DIR",
                    dir.display()
                );
            }
            let m = text::load_minilm(&dir, &device)?;
            m.encode(&s, &device)?
        }
        EncoderKind::Learned => {
            if a.weights.is_some() {
                bail!("--encoder learned has no pretrained weights; it is trained with the model");
            }
            eprintln!("note: the learned encoder is untrained here (seeded random word vectors)");
            device.seed(0);
            let vocab = LearnedVocab::build(s.iter().copied());
            LearnedText::new(&vocab, dim, &device).forward(&vocab, &s, &device)
        }
    };
    let [n, d] = emb.dims();
    let v = emb
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    ensure_parent(&a.out)?;
    NpyArray::from_f32(vec![n, d], v).write(&a.out)?;
    eprintln!("wrote {} ({n} × {d})", a.out.display());
    Ok(())
}
