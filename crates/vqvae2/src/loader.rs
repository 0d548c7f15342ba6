//! Weight files: burnpack bytes of a module, with the key-remapping table that lets
//! checkpoints written before the modules were grouped (`Stage1 { encoder, quantizers,
//! decoder }`, `Stage2 { speech_proj, encoder }`) load into today's models.

use burn::module::Module;
use burn::store::{BurnpackStore, KeyRemapper, ModuleSnapshot};
use burn::tensor::Bytes;

/// Flat names of the first layout → today's module paths (regular expressions on the full
/// key). Stage 1 and stage 2 shared the encoder names, so one table serves both.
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
];

fn remapper() -> KeyRemapper {
    KEY_REMAP.iter().fold(KeyRemapper::new(), |r, (from, to)| {
        r.add_pattern(*from, *to)
            .expect("the remapping table's patterns are valid")
    })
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
/// never renamed).
pub fn load_model_bytes<M: Module>(model: &mut M, bytes: Vec<u8>) -> Result<(), String> {
    let bytes = Bytes::from_bytes_vec(bytes);
    let mut plain = BurnpackStore::from_bytes(Some(bytes.clone()));
    let mut trial = model.clone();
    match trial.load_from(&mut plain) {
        Ok(_) => {
            *model = trial;
            Ok(())
        }
        Err(as_saved) => {
            let mut store = BurnpackStore::from_bytes(Some(bytes)).remap(remapper());
            model.load_from(&mut store).map(|_| ()).map_err(|remapped| {
                format!("{as_saved} (with the first layout's names: {remapped})")
            })
        }
    }
}
