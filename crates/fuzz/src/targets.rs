//! The parsers and their seeds.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use burn::tensor::Device;

use crate::{Parser, Target, repo_root};

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("fuzz seed {}", path.display()))
}

/// A scratch folder that lives as long as the parser closure.
fn scratch() -> Result<Arc<tempfile::TempDir>> {
    Ok(Arc::new(tempfile::tempdir()?))
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let dst = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dst)?;
        } else {
            std::fs::copy(e.path(), &dst)?;
        }
    }
    Ok(())
}

/// A target whose parser reads one file at `dir/name`.
fn file_target(
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    file: &str,
    parse: impl Fn(&Path) -> Result<(), String> + Send + Sync + 'static,
) -> Result<Target> {
    let dir = scratch()?;
    let path: PathBuf = dir.path().join(file);
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let _keep = &dir;
        std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
        parse(&path)
    });
    Ok(Target { name, seeds, run })
}

/// A target whose parser reads a folder in which `file` is replaced by the input.
fn folder_target(
    name: &'static str,
    template: &Path,
    file: &str,
    parse: impl Fn(&Path) -> Result<(), String> + Send + Sync + 'static,
) -> Result<Target> {
    let dir = scratch()?;
    copy_dir(template, dir.path())?;
    let seeds = vec![read(&template.join(file))?];
    let path = dir.path().join(file);
    let root = dir.path().to_path_buf();
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let _keep = &dir;
        std::fs::write(&path, bytes).map_err(|e| e.to_string())?;
        parse(&root)
    });
    Ok(Target { name, seeds, run })
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// A parser's verdict: what it returned is dropped, its error kept as text.
fn done<T>(r: std::result::Result<T, impl std::fmt::Display>) -> Result<(), String> {
    r.map(|_| ()).map_err(err)
}

/// A tiny WordPiece `tokenizer.json` in Hugging Face's layout.
fn tokenizer_json() -> Vec<u8> {
    serde_json::json!({
        "normalizer": {"type": "BertNormalizer", "lowercase": true},
        "model": {"type": "WordPiece", "unk_token": "[UNK]", "continuing_subword_prefix": "##",
                  "vocab": {"[PAD]": 0, "[UNK]": 1, "[CLS]": 2, "[SEP]": 3, "a": 4, "man": 5,
                            "feels": 6, "happy": 7, "##ly": 8, ".": 9}}
    })
    .to_string()
    .into_bytes()
}

/// Every target: each file format and folder layout a user can hand the tools, seeded from
/// the fixtures and shipped data that the loaders' own tests read.
pub fn all() -> Result<Vec<Target>> {
    let root = repo_root();
    let mut t = file_targets(&root)?;
    t.push(hdf5_target(&root)?);
    t.push(burnpack_target()?);
    t.push(run_json_target()?);
    t.extend(audio_targets(&root)?);
    t.extend(corpus_targets(&root)?);
    t.extend(tokenizer_targets(&root)?);
    Ok(t)
}

/// Arrays (.npy, .npz), the FLAME model and mask files, and the speech models' folders.
fn file_targets(root: &Path) -> Result<Vec<Target>> {
    let flame_fx = root.join("crates/flame/tests/fixtures");
    let speech_fx = root.join("crates/speech/tests/fixtures");
    let mut t = Vec::new();

    // .npy: one array written by our own writer.
    let mut npy = Vec::new();
    flame::npy::NpyArray::from_f32(vec![2, 3], vec![0.5; 6]).write_to(&mut npy)?;
    t.push(file_target("npy", vec![npy], "a.npy", |p| {
        done(flame::npy::NpyArray::read(p))
    })?);
    t.push(file_target(
        "npz",
        vec![read(&flame_fx.join("tiny_flame_cases.npz"))?],
        "a.npz",
        |p| {
            let mut z = flame::npy::NpzReader::open(p).map_err(err)?;
            for n in z.names() {
                z.read(&n).map_err(err)?;
            }
            Ok(())
        },
    )?);
    // The fixture model has 6 shape components (as its test loads it).
    const SIX: flame::loader::LoadOptions = flame::loader::LoadOptions { n_shape: Some(6) };
    type Parse = fn(&Path) -> Result<(), String>;
    let flame_files: [(&'static str, &str, &str, Parse); 3] = [
        ("flame-pkl", "tiny_flame.pkl", "model.pkl", |p| {
            done(flame::loader::load_pkl(p, &SIX))
        }),
        ("masks-pkl", "tiny_masks.pkl", "FLAME_masks.pkl", |p| {
            done(flame::Regions::from_masks_pkl(p, 40))
        }),
        ("flame-npz", "tiny_flame.npz", "model.npz", |p| {
            done(flame::loader::load_npz(p, &SIX))
        }),
    ];
    for (name, fixture, file, parse) in flame_files {
        let seeds = vec![read(&flame_fx.join(fixture))?];
        t.push(file_target(name, seeds, file, parse)?);
    }
    for (name, file) in [
        ("safetensors", "model.safetensors"),
        ("hf-config", "config.json"),
    ] {
        let hubert = |dir: &Path| done(speech::wav2vec2::load(dir, &Device::flex()));
        t.push(folder_target(
            name,
            &speech_fx.join("hubert_tiny"),
            file,
            hubert,
        )?);
    }
    let whisper = |dir: &Path| done(speech::whisper::load(dir, &Device::flex()));
    let ct2 = speech_fx.join("whisper_tiny_ct2");
    t.push(folder_target("ctranslate2", &ct2, "model.bin", whisper)?);
    Ok(t)
}

/// HDF5 through the 3DMEAD preparer: the first good clip's file is replaced.
fn hdf5_target(root: &Path) -> Result<Target> {
    let corpus_fx = root.join("crates/corpus/tests/fixtures/emote");
    let dir = scratch()?;
    copy_dir(&corpus_fx, dir.path())?;
    // A clip the preparer accepts as it is (the fixture also holds deliberately bad ones).
    let pristine = corpus::emote::prepare(
        dir.path(),
        &dir.path().join("mead"),
        tempfile::tempdir()?.path(),
        true,
    )
    .map_err(anyhow::Error::msg)?;
    let h5 = hdf5_files(&dir.path().join("reconstructions"))?
        .into_iter()
        .find(|h| {
            !pristine
                .skipped
                .iter()
                .any(|(p, _)| h.starts_with(p) || p.starts_with(h.parent().unwrap_or(h)))
        })
        .context("no good clip in the 3DMEAD fixture")?;
    let seeds = vec![read(&h5)?];
    let emote = dir.path().to_path_buf();
    let mead = dir.path().join("mead");
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let _keep = &dir;
        std::fs::write(&h5, bytes).map_err(err)?;
        let out = tempfile::tempdir().map_err(err)?;
        let report = corpus::emote::prepare(&emote, &mead, out.path(), true).map_err(err)?;
        // Accepted only if the replaced clip itself was prepared.
        if report
            .skipped
            .iter()
            .any(|(p, _)| h5.starts_with(p) || p.starts_with(h5.parent().unwrap_or(&h5)))
        {
            return Err("the clip was skipped".into());
        }
        Ok(())
    });
    Ok(Target {
        name: "hdf5",
        seeds,
        run,
    })
}

/// Burnpack checkpoints of the tiny stage-1 model, from bytes.
fn burnpack_target() -> Result<Target> {
    let c = vqvae2::Stage1Config::tiny();
    let seed = vqvae2::train::model_bytes(&c.init(&Device::flex())).map_err(anyhow::Error::msg)?;
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let mut m = c.init(&Device::flex());
        vqvae2::train::load_model_bytes(&mut m, bytes.to_vec())
    });
    Ok(Target {
        name: "burnpack",
        seeds: vec![seed],
        run,
    })
}

/// Run files: state.json and the model / recipe configurations of config.json.
fn run_json_target() -> Result<Target> {
    let state = serde_json::to_vec(&vqvae2::train::RunState::default())?;
    let cfg = serde_json::to_vec(&serde_json::json!({
        "model": vqvae2::Stage1Config::quick(),
        "train": vqvae2::train::TrainConfig::default(),
        "stage2": vqvae2::Stage2Config::default(),
    }))?;
    let run: Parser = Arc::new(|bytes: &[u8]| {
        let _ = serde_json::from_slice::<vqvae2::train::RunState>(bytes);
        let v: serde_json::Value = serde_json::from_slice(bytes).map_err(err)?;
        if let Ok(c) = serde_json::from_value::<vqvae2::Stage1Config>(v["model"].clone()) {
            // A configuration that parses is validated before anything is built.
            c.validate().map_err(err)?;
        }
        let _ = serde_json::from_value::<vqvae2::train::TrainConfig>(v["train"].clone());
        let _ = serde_json::from_value::<vqvae2::Stage2Config>(v["stage2"].clone());
        Ok(())
    });
    Ok(Target {
        name: "run-json",
        seeds: vec![state, cfg],
        run,
    })
}

/// Every audio container the loader reads.
fn audio_targets(root: &Path) -> Result<Vec<Target>> {
    let speech_fx = root.join("crates/speech/tests/fixtures");
    let mut t = Vec::new();
    for (name, file) in [
        ("audio-wav", "tone_s16.wav"),
        ("audio-flac", "tone.flac"),
        ("audio-mp3", "tone.mp3"),
        ("audio-ogg", "tone.ogg"),
        ("audio-m4a", "tone.m4a"),
    ] {
        let ext = file.rsplit('.').next().unwrap_or("wav");
        t.push(file_target(
            name,
            vec![read(&speech_fx.join(file))?],
            &format!("a.{ext}"),
            |p| done(speech::load_16k(p)),
        )?);
    }
    Ok(t)
}

/// The corpus index and one clip's arrays.
fn corpus_targets(root: &Path) -> Result<Vec<Target>> {
    let data = root.join("data");
    let mut t = Vec::new();
    let shipped = data.join("synthetic_talking_corpus");
    let index = read(&shipped.join("index.json"))?;
    let c = corpus::Corpus::open(&shipped).map_err(anyhow::Error::msg)?;
    let meta = c.clips()[0].clone();
    let dir = scratch()?;
    let npz_seed = read(&corpus::store::npz_path(&shipped, &meta.name))?;
    let root = dir.path().to_path_buf();
    let index_path = root.join("index.json");
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let _keep = &dir;
        std::fs::write(&index_path, bytes).map_err(err)?;
        done(corpus::Corpus::open(&root))
    });
    t.push(Target {
        name: "corpus-index",
        seeds: vec![index],
        run,
    });
    // The clip target reads its own copy of the corpus (the index target rewrites the
    // first copy's index).
    let clip_dir = scratch()?;
    std::fs::create_dir_all(clip_dir.path().join("clips"))?;
    std::fs::copy(
        shipped.join("index.json"),
        clip_dir.path().join("index.json"),
    )?;
    std::fs::copy(
        corpus::store::meta_path(&shipped, &meta.name),
        corpus::store::meta_path(clip_dir.path(), &meta.name),
    )?;
    let npz = corpus::store::npz_path(clip_dir.path(), &meta.name);
    let clip_root = clip_dir.path().to_path_buf();
    let run: Parser = Arc::new(move |bytes: &[u8]| {
        let _keep = &clip_dir;
        std::fs::write(&npz, bytes).map_err(err)?;
        let c = corpus::Corpus::open(&clip_root).map_err(err)?;
        done(c.load_face(&meta))
    });
    t.push(Target {
        name: "corpus-clip",
        seeds: vec![npz_seed],
        run,
    });
    Ok(t)
}

/// The tokenizers: WordPiece's tokenizer.json and CLIP's BPE folder.
fn tokenizer_targets(root: &Path) -> Result<Vec<Target>> {
    let text_fx = root.join("crates/text/tests/fixtures");
    let mut t = Vec::new();
    t.push(file_target(
        "tokenizer-json",
        vec![tokenizer_json()],
        "tokenizer.json",
        |p| {
            text::WordPiece::from_tokenizer_json(p)
                .map(|w| {
                    w.encode("A man feels happily.", 16);
                })
                .map_err(err)
        },
    )?);
    t.push(folder_target(
        "clip-bpe",
        &text_fx.join("clip_tiny"),
        "vocab.json",
        |dir| {
            text::loader::folder_tokenizer(dir)
                .map(|tok| {
                    let _ = tok.encode("A woman feels furious.");
                })
                .map_err(err)
        },
    )?);
    Ok(t)
}

fn hdf5_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut stack = vec![dir.to_path_buf()];
    let mut found = Vec::new();
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().and_then(|e| e.to_str()) == Some("hdf5") {
                found.push(p);
            }
        }
    }
    found.sort();
    Ok(found)
}
