//! OpenCLIP checkpoints (`open_clip_model.safetensors` + `open_clip_config.json`): the text
//! tower's tensors are renamed to Hugging Face's layout — the fused `in_proj` split into
//! q, k, v and the raw `text_projection` matrix transposed — and then loaded like any CLIP.

use std::collections::BTreeMap;
use std::path::Path;

use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::Device;
/// A float tensor read from safetensors (F32, F16 or BF16), as f32.
use formats::safetensors::Tensor as Raw;

use crate::clip::ClipTextConfig;
use crate::loader::{Clip, LoadError};

fn file(path: &Path, reason: impl std::fmt::Display) -> LoadError {
    LoadError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn read_safetensors(path: &Path) -> Result<BTreeMap<String, Raw>, LoadError> {
    let bytes = std::fs::read(path).map_err(|e| file(path, e))?;
    formats::safetensors::read_floats(&bytes, path).map_err(|e| file(path, e))
}

/// The renamed tensors as safetensors bytes; errors name `source`, the file converted.
fn write_safetensors(tensors: &BTreeMap<String, Raw>, source: &Path) -> Result<Vec<u8>, LoadError> {
    let views = tensors
        .iter()
        .map(|(n, t)| (n.as_str(), &t.shape[..], &t.data[..]));
    formats::safetensors::write_f32(views).map_err(|e| file(source, e))
}

/// The text tower's sizes from `open_clip_config.json` (`model_cfg.text_cfg`, with
/// open_clip's defaults for what it leaves out).
fn open_clip_config(cfg_path: &Path) -> Result<ClipTextConfig, LoadError> {
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(cfg_path).map_err(|e| file(cfg_path, e))?)
            .map_err(|e| file(cfg_path, format!("not JSON: {e}")))?;
    let m = &cfg["model_cfg"];
    let t = &m["text_cfg"];
    let get = |v: &serde_json::Value, k: &str, d: u64| v[k].as_u64().unwrap_or(d) as usize;
    let width = get(t, "width", 512);
    Ok(ClipTextConfig {
        vocab_size: get(t, "vocab_size", 49408),
        hidden_size: width,
        intermediate_size: (t["mlp_ratio"].as_f64().unwrap_or(4.0) * width as f64).round() as usize,
        num_hidden_layers: get(t, "layers", 12),
        num_attention_heads: get(t, "heads", 8),
        max_position_embeddings: get(t, "context_length", 77),
        layer_norm_eps: 1e-5,
        hidden_act: "quick_gelu".into(),
        projection_dim: get(m, "embed_dim", 512),
    })
}

/// The tensors that only change their names: (Hugging Face's, open_clip's).
const OPEN_CLIP_RENAMED: [(&str, &str); 4] = [
    (
        "text_model.embeddings.token_embedding.weight",
        "token_embedding.weight",
    ),
    (
        "text_model.embeddings.position_embedding.weight",
        "positional_embedding",
    ),
    ("text_model.final_layer_norm.weight", "ln_final.weight"),
    ("text_model.final_layer_norm.bias", "ln_final.bias"),
];

/// open_clip's text-tower tensors (`wpath`) under Hugging Face's names: renamed, the
/// projection transposed and each layer's fused q/k/v split.
fn open_clip_to_hf(
    wpath: &Path,
    config: &ClipTextConfig,
) -> Result<BTreeMap<String, Raw>, LoadError> {
    let src = read_safetensors(wpath)?;
    let take = |name: &str| {
        src.get(name)
            .ok_or_else(|| file(wpath, format!("missing tensor {name}")))
    };
    let mut hf: BTreeMap<String, Raw> = BTreeMap::new();
    let copy = |r: &Raw| Raw {
        shape: r.shape.clone(),
        data: r.data.clone(),
    };
    for (to, from) in OPEN_CLIP_RENAMED {
        hf.insert(to.into(), copy(take(from)?));
    }
    hf.insert(
        "text_projection.weight".into(),
        transposed(take("text_projection")?),
    );
    let d = config.hidden_size;
    for i in 0..config.num_hidden_layers {
        let (o, k) = (
            format!("transformer.resblocks.{i}."),
            format!("text_model.encoder.layers.{i}."),
        );
        let w = take(&format!("{o}attn.in_proj_weight"))?;
        let b = take(&format!("{o}attn.in_proj_bias"))?;
        if w.data.len() != 3 * d * d || b.data.len() != 3 * d {
            return Err(file(
                wpath,
                format!(
                    "{o}attn.in_proj has shape {:?}, expected ({}, {d})",
                    w.shape,
                    3 * d
                ),
            ));
        }
        for (n, name) in ["q", "k", "v"].iter().enumerate() {
            let part = |r: &Raw, shape: Vec<usize>| {
                let len: usize = shape.iter().product();
                Raw {
                    data: r.data[n * len..(n + 1) * len].to_vec(),
                    shape,
                }
            };
            hf.insert(
                format!("{k}self_attn.{name}_proj.weight"),
                part(w, vec![d, d]),
            );
            hf.insert(format!("{k}self_attn.{name}_proj.bias"), part(b, vec![d]));
        }
        for (a, bname) in [
            ("attn.out_proj", "self_attn.out_proj"),
            ("mlp.c_fc", "mlp.fc1"),
            ("mlp.c_proj", "mlp.fc2"),
            ("ln_1", "layer_norm1"),
            ("ln_2", "layer_norm2"),
        ] {
            for p in ["weight", "bias"] {
                hf.insert(
                    format!("{k}{bname}.{p}"),
                    copy(take(&format!("{o}{a}.{p}"))?),
                );
            }
        }
    }
    Ok(hf)
}

/// `(width, embed_dim)` (open_clip's `x @ proj`) → `(embed_dim, width)` (a Linear's weight).
fn transposed(proj: &Raw) -> Raw {
    let (r, c) = (proj.shape[0], proj.shape.get(1).copied().unwrap_or(1));
    let mut tr = vec![0.0f32; r * c];
    for i in 0..r {
        for j in 0..c {
            tr[j * r + i] = proj.data[i * c + j];
        }
    }
    Raw {
        shape: vec![c, r],
        data: tr,
    }
}

/// Loads an OpenCLIP folder's text tower. The tokenizer comes from `tokenizer.json`,
/// `vocab.json` + `merges.txt`, or OpenAI's `bpe_simple_vocab_16e6.txt.gz` in the folder.
pub fn load_open_clip(dir: &Path, device: &Device) -> Result<Clip, LoadError> {
    let config = open_clip_config(&dir.join("open_clip_config.json"))?;
    let wpath = dir.join("open_clip_model.safetensors");
    let hf = open_clip_to_hf(&wpath, &config)?;
    let mut model = config.init(device);
    let mut store = SafetensorsStore::from_bytes(Some(write_safetensors(&hf, &wpath)?))
        .with_from_adapter(PyTorchToBurnAdapter)
        .validate(false);
    let result = model.load_from(&mut store).map_err(|e| file(&wpath, e))?;
    if let Some(reason) =
        formats::weights::misfit(result.applied.len(), &result.errors, &result.missing)
    {
        return Err(LoadError::Weights {
            path: wpath,
            reason,
        });
    }
    Ok(Clip {
        config,
        model,
        tokenizer: crate::loader::folder_tokenizer(dir)?,
    })
}
