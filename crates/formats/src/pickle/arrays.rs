//! Pickled array-likes as [`NpyArray`]s: NumPy arrays, chumpy `Ch` wrappers and scipy sparse
//! matrices.

use crate::npy::{NpyArray, NpyData, decode_raw, fortran_to_c, parse_descr};

use super::Value;

/// Converts a pickled array-like to an [`NpyArray`]: a NumPy `ndarray`, a chumpy `Ch`
/// (its `x`, recursively), or a scipy sparse matrix (densified).
pub fn to_array(v: &Value) -> Result<NpyArray, String> {
    let class = v.class_name().unwrap_or_else(|| v.describe());
    if class.ends_with("multiarray._reconstruct") || class.ends_with("numpy.ndarray") {
        return ndarray(v);
    }
    let Value::Object(o) = v else {
        return Err(format!("expected an array, found a {}", v.describe()));
    };
    let state = o.borrow().state.clone();
    let state = state.ok_or_else(|| format!("{class} object has no state"))?;
    // Some __setstate__ payloads are (dict, slotstate).
    let state = match &state {
        Value::Tuple(t) if matches!(t.first(), Some(Value::Dict(_))) => t[0].clone(),
        _ => state,
    };
    if class.starts_with("chumpy") {
        let x = state.get("x").ok_or_else(|| {
            format!(
                "{class} state has no 'x' (has: {})",
                state.keys().join(", ")
            )
        })?;
        return to_array(&x);
    }
    if class.starts_with("scipy.sparse") {
        return sparse(&state, &class);
    }
    Err(format!("cannot read a {class} as an array"))
}

fn ndarray(v: &Value) -> Result<NpyArray, String> {
    let Value::Object(o) = v else {
        return Err("malformed ndarray".into());
    };
    let o = o.borrow();
    let state = o.state.as_ref().ok_or("ndarray without state")?;
    let Value::Tuple(st) = state else {
        return Err("ndarray state is not a tuple".into());
    };
    // (version, shape, dtype, is_fortran, rawdata) or, for version-less, (shape, dtype, ...).
    let st: &[Value] = if st.len() == 5 { &st[1..] } else { st };
    if st.len() < 4 {
        return Err(format!("ndarray state has {} fields", st.len()));
    }
    let shape = match &st[0] {
        Value::Tuple(t) => t
            .iter()
            .map(|d| d.as_int().and_then(|d| usize::try_from(d).ok()))
            .collect::<Option<Vec<_>>>()
            .ok_or("ndarray shape is not non-negative integers")?,
        _ => return Err("ndarray shape is not a tuple".into()),
    };
    let (kind, size, order) = dtype(&st[1])?;
    if order == '>' && size > 1 {
        return Err("big-endian arrays are not supported".into());
    }
    let fortran = matches!(st[2], Value::Bool(true)) || st[2].as_int() == Some(1);
    let raw = match &st[3] {
        Value::Bytes(b) => b.clone(),
        Value::Str(s) => s.chars().map(|c| c as u32 as u8).collect(),
        other => return Err(format!("ndarray data is a {}", other.describe())),
    };
    let bytes = shape
        .iter()
        .try_fold(size, |a, &d| a.checked_mul(d))
        .ok_or_else(|| format!("ndarray shape {shape:?} is too large"))?;
    if raw.len() != bytes {
        return Err(format!(
            "ndarray of shape {shape:?} needs {bytes} bytes, has {}",
            raw.len()
        ));
    }
    let data = decode_raw(&raw, kind, size).ok_or(format!("unsupported dtype {kind}{size}"))?;
    let arr = NpyArray { shape, data };
    Ok(if fortran && arr.shape.len() > 1 {
        fortran_to_c(arr)
    } else {
        arr
    })
}

/// Reads `numpy.dtype(('f8', False, True))` with its `BUILD` state `(3, '<', ...)`.
fn dtype(v: &Value) -> Result<(char, usize, char), String> {
    let Value::Object(o) = v else {
        return Err(format!("ndarray dtype is a {}", v.describe()));
    };
    let o = o.borrow();
    let code = o
        .args
        .first()
        .and_then(Value::as_str)
        .ok_or("dtype without a type code")?;
    let order = match &o.state {
        Some(Value::Tuple(t)) => t.get(1).and_then(Value::as_str).unwrap_or("|".into()),
        _ => "|".into(),
    };
    let (_, kind, size) = parse_descr(&code).ok_or(format!("unsupported dtype {code}"))?;
    let order = order.chars().next().unwrap_or('|');
    let order = if order == '=' { '<' } else { order };
    Ok((kind, size, order))
}

fn sparse(state: &Value, class: &str) -> Result<NpyArray, String> {
    let get = |k: &str| {
        state.get(k).ok_or_else(|| {
            format!(
                "{class} state has no '{k}' (has: {})",
                state.keys().join(", ")
            )
        })
    };
    let shape = match get("_shape").or_else(|_| get("shape"))? {
        Value::Tuple(t) if t.len() == 2 => (
            t[0].as_int().ok_or("bad sparse shape")? as usize,
            t[1].as_int().ok_or("bad sparse shape")? as usize,
        ),
        _ => return Err("sparse shape is not a pair".into()),
    };
    let data = to_array(&get("data")?)?
        .to_f64()
        .ok_or("sparse data is not numeric")?;
    let indices = to_array(&get("indices")?)?
        .to_i64()
        .ok_or("sparse indices are not integers")?;
    let indptr = to_array(&get("indptr")?)?
        .to_i64()
        .ok_or("sparse indptr is not integers")?;
    let format = state
        .get("format")
        .and_then(|f| f.as_str())
        .unwrap_or_else(|| {
            if class.contains("csr") {
                "csr".into()
            } else {
                "csc".into()
            }
        });
    let (rows, cols) = shape;
    let mut dense = vec![0.0f64; rows * cols];
    let major = if format == "csr" { rows } else { cols };
    if indptr.len() != major + 1 {
        return Err(format!(
            "{format} indptr has {} entries, expected {}",
            indptr.len(),
            major + 1
        ));
    }
    for m in 0..major {
        let (a, b) = (indptr[m] as usize, indptr[m + 1] as usize);
        if a > b || b > data.len() || b > indices.len() {
            return Err(format!("{format} indptr is inconsistent"));
        }
        for k in a..b {
            let minor = indices[k] as usize;
            let (r, c) = if format == "csr" {
                (m, minor)
            } else {
                (minor, m)
            };
            if r >= rows || c >= cols {
                return Err(format!("{format} index out of range"));
            }
            dense[r * cols + c] += data[k];
        }
    }
    Ok(NpyArray {
        shape: vec![rows, cols],
        data: NpyData::F64(dense),
    })
}
