//! Weight files: burnpack bytes of a module, with the key-remapping table that lets
//! checkpoints written before the modules were grouped (`Stage1 { encoder, quantizers,
//! decoder }`, `Stage2 { speech_proj, encoder }`) load into today's models.

use burn::module::Module;
use burn::store::{ApplyResult, BurnpackStore, KeyRemapper, ModuleSnapshot};
use burn::tensor::Bytes;

/// Names of earlier layouts → today's module paths (regular expressions on the full key,
/// applied in order): the first layout's flat fields, and the quantizer's flat optional
/// parts. Stage 1 and stage 2 shared the encoder names, so one table serves both.
pub const KEY_REMAP: &[(&str, &str)] = &[
    (r"^down_bottom\.", "encoder.down."),
    (r"^down_top\.", "encoder.top.down."),
    (r"^fusion_top\.", "encoder.top.fusion."),
    (r"^transformer_top\.", "encoder.top.transformer."),
    (r"^up_top_bottom\.", "encoder.bottom.up_top."),
    (r"^linear_top_bottom\.", "encoder.bottom.linear_top."),
    (r"^fusion_bottom\.", "encoder.bottom.fusion."),
    (r"^transformer_bottom\.", "encoder.bottom.transformer."),
    (r"^quantizer_top\.", "quantizers.top."),
    (r"^quantizer_bottom\.", "quantizers.bottom."),
    (r"^up_top_decoder\.", "decoder.up_top."),
    (r"^linear_top_decoder\.", "decoder.linear_top."),
    (r"^up_bottom_decoder\.", "decoder.up_bottom."),
    (r"^fusion_decoder\.", "decoder.fusion."),
    (r"^transformer_decoder\.", "decoder.transformer."),
    (r"^output\.", "decoder.output."),
    // The quantizer's optional parts as flat pairs (both layouts before `Ema` and
    // `Projection` were modules of their own).
    (r"\.ema_count$", ".ema.count"),
    (r"\.ema_sum$", ".ema.sum"),
    (r"\.proj_in\.", ".projection.to_code."),
    (r"\.proj_out\.", ".projection.from_code."),
];

fn remapper() -> KeyRemapper {
    KEY_REMAP.iter().fold(KeyRemapper::new(), |r, (from, to)| {
        r.add_pattern(*from, *to)
            .expect("the remapping table's patterns are valid")
    })
}

/// A digest of a checkpoint file's weights: every tensor's name and bytes, in name order.
/// The file's own bytes also hold the parameter ids burn draws per process, so two runs that
/// trained the same weights write different files; their digests are equal.
pub fn weights_digest(path: &std::path::Path) -> Result<u64, String> {
    let r = burn::store::burn_pack::Reader::from_file(path)
        .map_err(|e| format!("{}: {e:?}", path.display()))?;
    let mut names = r.tensor_names();
    names.sort_unstable();
    let mut h = formats::Fnv1a::default();
    for n in names {
        h.update(n.as_bytes());
        let data = r
            .tensor_data(n)
            .map_err(|e| format!("{}: {n}: {e:?}", path.display()))?;
        h.update(&data);
    }
    Ok(h.finish())
}

/// Serialises a model's weights (burnpack, parameter ids kept so optimiser state matches).
pub fn model_bytes<M: Module>(model: &M) -> Result<Vec<u8>, String> {
    let mut store = BurnpackStore::from_bytes(None);
    model.save_into(&mut store).map_err(|e| e.to_string())?;
    store
        .get_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| e.to_string())
}

/// Loads weights saved by [`model_bytes`] into `model` built from the same config: today's
/// names as they are, else the first layout's through [`KEY_REMAP`] (tried only when the
/// names as saved do not fit, so other models — a baseline's `transformer_decoder` — are
/// never renamed). Weights that do not fit are refused in a few lines: how many tensors have
/// other shapes or are missing, with the first ones named (burn's own message lists every
/// mismatch; weights of another model size made that 30,000 characters).
pub fn load_model_bytes<M: Module>(model: &mut M, bytes: Vec<u8>) -> Result<(), String> {
    let bytes = Bytes::from_bytes_vec(bytes);
    let (trial, as_saved) = apply(model, BurnpackStore::from_bytes(Some(bytes.clone())))?;
    let Some(as_saved_misfit) = misfit(&as_saved) else {
        *model = trial;
        return Ok(());
    };
    let store = BurnpackStore::from_bytes(Some(bytes)).remap(remapper());
    let (trial, remapped) = apply(model, store)?;
    let Some(remapped_misfit) = misfit(&remapped) else {
        *model = trial;
        return Ok(());
    };
    // Describe the reading that matched more of the model.
    Err(if remapped.applied.len() > as_saved.applied.len() {
        remapped_misfit
    } else {
        as_saved_misfit
    })
}

/// `model` with the store's tensors applied (burn's checks off, so that [`misfit`] sees
/// them all), and what was applied; `Err` when the bytes are not a burnpack file.
fn apply<M: Module>(model: &M, store: BurnpackStore) -> Result<(M, ApplyResult), String> {
    let mut store = store.validate(false).allow_partial(true);
    let mut trial = model.clone();
    let result = trial.load_from(&mut store).map_err(|e| e.to_string())?;
    Ok((trial, result))
}

/// What did not fit, in [`formats::weights::misfit`]'s words; `None` when every tensor of the
/// model was found with its shape (tensors the file has beyond the model's are allowed, as
/// burn allows them).
fn misfit(r: &ApplyResult) -> Option<String> {
    formats::weights::misfit(r.applied.len(), &r.errors, &r.missing)
}
