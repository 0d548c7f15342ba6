//! What a loader says when a weights file does not fit the model built from its
//! configuration: one line for every loader (checkpoints, Hugging Face and CTranslate2
//! folders), however many tensors are off. burn's own validation lists every mismatch, which
//! for weights of another model size ran to tens of thousands of characters.

use std::fmt::Display;

/// How many of each kind are named before "…".
pub const NAMED: usize = 3;

/// `None` when nothing is off; else how many of the model's tensors (`applied` that loaded,
/// plus the rest) do not fit (`mismatched`: each described, as burn's `ApplyError` displays
/// itself) and how many are not in the file (`missing`: `(path, what)` pairs as burn's
/// `ApplyResult::missing` holds them), the first [`NAMED`] of each named.
pub fn misfit(
    applied: usize,
    mismatched: &[impl Display],
    missing: &[(String, String)],
) -> Option<String> {
    let total = applied + mismatched.len() + missing.len();
    // The first NAMED of `items` (of `count`), then "…" if there are more.
    let list = |count: usize, items: &mut dyn Iterator<Item = String>| {
        let named: Vec<String> = items.take(NAMED).collect();
        let more = if count > NAMED { "; …" } else { "" };
        format!("{}{more}", named.join("; "))
    };
    let mut parts = Vec::new();
    if !mismatched.is_empty() {
        parts.push(format!(
            "{} of {total} tensors do not fit the model ({}); were these weights made for \
             another configuration?",
            mismatched.len(),
            list(
                mismatched.len(),
                &mut mismatched.iter().map(ToString::to_string)
            )
        ));
    }
    if !missing.is_empty() {
        parts.push(format!(
            "{} of {total} tensors of the model are not in the file ({})",
            missing.len(),
            list(
                missing.len(),
                &mut missing.iter().map(|(path, _)| path.clone())
            )
        ));
    }
    (!parts.is_empty()).then(|| parts.join("; "))
}

/// Loads `model.safetensors` (else `pytorch_model.bin`) of the Hugging Face folder `dir` into
/// `model`, PyTorch layouts adapted to burn's and names through `remap`. Tensors the file has
/// beyond the model's are ignored; any of the model's that does not fit or is missing is an
/// error in [`misfit`]'s words. `Ok`: the weights file read; `Err`: the file (or `dir`) and
/// what is wrong.
pub fn load_hf_weights<M: burn::store::ModuleSnapshot>(
    model: &mut M,
    dir: &std::path::Path,
    remap: burn::store::KeyRemapper,
) -> Result<std::path::PathBuf, (std::path::PathBuf, String)> {
    use burn::store::{PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
    let st = dir.join("model.safetensors");
    let pt = dir.join("pytorch_model.bin");
    let (path, result) = if st.is_file() {
        let mut store = SafetensorsStore::from_file(&st)
            .with_from_adapter(PyTorchToBurnAdapter)
            .remap(remap)
            .allow_partial(true)
            .validate(false);
        (
            st.clone(),
            model.load_from(&mut store).map_err(|e| e.to_string()),
        )
    } else if pt.is_file() {
        let mut store = PytorchStore::from_file(&pt)
            .remap(remap)
            .allow_partial(true)
            .validate(false);
        (
            pt.clone(),
            model.load_from(&mut store).map_err(|e| e.to_string()),
        )
    } else {
        return Err((
            dir.to_path_buf(),
            "no model.safetensors or pytorch_model.bin".into(),
        ));
    };
    let result = result.map_err(|e| (path.clone(), e))?;
    match misfit(result.applied.len(), &result.errors, &result.missing) {
        None => Ok(path),
        Some(reason) => Err((path, reason)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_first_three_of_each_kind_and_counts_the_rest() {
        assert_eq!(misfit(5, &[] as &[String], &[]), None);
        let off: Vec<String> = (0..5).map(|i| format!("t{i}: off")).collect();
        assert_eq!(
            misfit(3, &off, &[("m0".into(), "Tensor".into())]).unwrap(),
            "5 of 9 tensors do not fit the model (t0: off; t1: off; t2: off; …); were these \
             weights made for another configuration?; 1 of 9 tensors of the model are not in \
             the file (m0)"
        );
    }
}
