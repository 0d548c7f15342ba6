//! Loading FLAME from the official `generic_model.pkl` or from a converted `.npz`.
//!
//! Both read the same keys: `v_template (V,3)`, `shapedirs (V,3,K)`, `posedirs (V,3,9(J−1))`,
//! `J_regressor (J,V)` (dense or scipy sparse), `weights (V,J)`, `kintree_table (2,J)` and
//! `f (F,3)`.

use std::path::Path;

use crate::model::{FlameError, FlameModel};
use crate::npy::{NpyArray, NpzReader};
use crate::pickle::{self, Value};

/// Options for reading a model file.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// How many of shapedirs' K components are shape (the rest are expression). `None`: the
    /// file's `n_shape` entry if it has one, else FLAME's 300.
    pub n_shape: Option<usize>,
}

/// Loads a `.pkl` or `.npz` FLAME model, chosen by extension.
pub fn load(path: impl AsRef<Path>) -> Result<FlameModel, FlameError> {
    load_with(path, &LoadOptions::default())
}

pub fn load_with(path: impl AsRef<Path>, opts: &LoadOptions) -> Result<FlameModel, FlameError> {
    let path = path.as_ref();
    match path.extension().and_then(|e| e.to_str()) {
        Some("pkl") => load_pkl(path, opts),
        Some("npz") => load_npz(path, opts),
        _ => Err(FlameError::Invalid {
            path: path.to_path_buf(),
            reason: "unknown model format: expected a .pkl (FLAME generic_model.pkl) or .npz"
                .into(),
        }),
    }
}

const KEYS: [&str; 7] = [
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_table",
    "f",
];

/// Loads a `.npz` with FLAME's key names.
pub fn load_npz(path: &Path, opts: &LoadOptions) -> Result<FlameModel, FlameError> {
    let mut npz = NpzReader::open(path)?;
    let mut arrays = Vec::new();
    for key in KEYS {
        if !npz.contains(key) {
            return Err(FlameError::MissingKey {
                path: path.to_path_buf(),
                key: key.into(),
                available: npz.names().join(", "),
            });
        }
        arrays.push(npz.read(key)?);
    }
    let file_n_shape = if npz.contains("n_shape") {
        let a = npz.read("n_shape")?;
        a.to_i64()
            .and_then(|v| v.first().copied())
            .map(|v| v as usize)
    } else {
        None
    };
    let n_shape = opts.n_shape.or(file_n_shape);
    assemble(path, arrays, n_shape)
}

/// Loads the official FLAME `generic_model.pkl` (chumpy arrays, scipy sparse regressor).
pub fn load_pkl(path: &Path, opts: &LoadOptions) -> Result<FlameModel, FlameError> {
    let bytes = std::fs::read(path).map_err(|e| FlameError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let perr = |reason: String| FlameError::Pickle {
        path: path.to_path_buf(),
        reason,
    };
    let root = pickle::unpickle(&bytes).map_err(perr)?;
    if !matches!(root, Value::Dict(_)) {
        return Err(perr("top level is not a dict".into()));
    }
    let mut arrays = Vec::new();
    for key in KEYS {
        let v = root.get(key).ok_or_else(|| FlameError::MissingKey {
            path: path.to_path_buf(),
            key: key.into(),
            available: root.keys().join(", "),
        })?;
        arrays.push(pickle::to_array(&v).map_err(|e| perr(format!("'{key}': {e}")))?);
    }
    assemble(path, arrays, opts.n_shape)
}

/// The model from its seven arrays (in [`KEYS`] order), each checked against the others.
fn assemble(
    path: &Path,
    arrays: Vec<NpyArray>,
    n_shape: Option<usize>,
) -> Result<FlameModel, FlameError> {
    let a = Arrays::new(arrays);
    let float = |key: &str, x: &NpyArray| {
        x.to_f32().ok_or_else(|| FlameError::Invalid {
            path: path.to_path_buf(),
            reason: format!("'{key}' is {}, expected numbers", x.dtype_name()),
        })
    };
    let Sizes { v, k, j } = Sizes::check(path, &a)?;
    let n_shape = shape_components(path, n_shape, k)?;
    let model = FlameModel {
        v_template: float("v_template", &a.v_template)?,
        shapedirs: float("shapedirs", &a.shapedirs)?,
        n_shape,
        n_expr: k - n_shape,
        posedirs: float("posedirs", &a.posedirs)?,
        j_regressor: float("J_regressor", &a.j_reg)?,
        weights: float("weights", &a.weights)?,
        parents: parents(path, &a.kintree, j)?,
        faces: triangles(path, &a.faces, v)?,
        n_verts: v,
        n_joints: j,
        source: path.display().to_string(),
    };
    model.validate(path)?;
    Ok(model)
}

/// A model's seven arrays, by their keys.
struct Arrays {
    v_template: NpyArray,
    shapedirs: NpyArray,
    posedirs: NpyArray,
    j_reg: NpyArray,
    weights: NpyArray,
    kintree: NpyArray,
    faces: NpyArray,
}

impl Arrays {
    /// The arrays in [`KEYS`] order (the loaders read exactly those seven).
    fn new(arrays: Vec<NpyArray>) -> Self {
        let mut it = arrays.into_iter();
        let mut next = || it.next().expect("seven arrays");
        Self {
            v_template: next(),
            shapedirs: next(),
            posedirs: next(),
            j_reg: next(),
            weights: next(),
            kintree: next(),
            faces: next(),
        }
    }
}

/// The model's sizes: vertices `v`, blendshape components `k` (shape and expression), joints
/// `j`.
struct Sizes {
    v: usize,
    k: usize,
    j: usize,
}

impl Sizes {
    /// The sizes the arrays (in [`KEYS`] order) agree on, or the first that does not fit.
    fn check(path: &Path, a: &Arrays) -> Result<Self, FlameError> {
        let Arrays {
            v_template,
            shapedirs,
            posedirs,
            j_reg,
            weights,
            kintree,
            faces,
        } = a;
        let bad = |key: &str, expected: &str, got: &[usize]| {
            Err(FlameError::BadShape {
                path: path.to_path_buf(),
                key: key.into(),
                expected: expected.into(),
                got: got.to_vec(),
            })
        };
        if v_template.shape.len() != 2 || v_template.shape[1] != 3 {
            return bad("v_template", "(V, 3)", &v_template.shape);
        }
        let v = v_template.shape[0];
        let s = &shapedirs.shape;
        if s.len() != 3 || s[0] != v || s[1] != 3 {
            return bad("shapedirs", &format!("({v}, 3, K)"), s);
        }
        let k = s[2];
        if kintree.shape.len() != 2 || kintree.shape[0] != 2 {
            return bad("kintree_table", "(2, J)", &kintree.shape);
        }
        let j = kintree.shape[1];
        if j < 1 {
            return bad("kintree_table", "(2, J) with J ≥ 1", &kintree.shape);
        }
        let p = 9 * (j - 1);
        if posedirs.shape != [v, 3, p] {
            return bad("posedirs", &format!("({v}, 3, {p})"), &posedirs.shape);
        }
        if j_reg.shape != [j, v] {
            return bad("J_regressor", &format!("({j}, {v})"), &j_reg.shape);
        }
        if weights.shape != [v, j] {
            return bad("weights", &format!("({v}, {j})"), &weights.shape);
        }
        if faces.shape.len() != 2 || faces.shape[1] != 3 {
            return bad("f", "(F, 3)", &faces.shape);
        }
        Ok(Self { v, k, j })
    }
}

/// How many of the `k` components are shape: `n_shape` when given (at most `k`), else 300
/// (FLAME's split) when there are that many.
fn shape_components(path: &Path, n_shape: Option<usize>, k: usize) -> Result<usize, FlameError> {
    let invalid = |reason: String| {
        Err(FlameError::Invalid {
            path: path.to_path_buf(),
            reason,
        })
    };
    match n_shape {
        Some(n) if n <= k => Ok(n),
        Some(n) => invalid(format!("n_shape {n} exceeds shapedirs' {k} components")),
        None if k >= 300 => Ok(300),
        None => invalid(format!(
            "shapedirs has {k} components: cannot tell how many are shape; store 'n_shape' in \
             the file or pass it"
        )),
    }
}

/// Each joint's parent from the kinematic tree's row 0; the root's parent is -1 (or
/// 2^32 − 1 when stored unsigned).
fn parents(path: &Path, kintree: &NpyArray, j: usize) -> Result<Vec<Option<usize>>, FlameError> {
    let tree = kintree.to_i64().ok_or_else(|| FlameError::Invalid {
        path: path.to_path_buf(),
        reason: "'kintree_table' is not integers".into(),
    })?;
    Ok((0..j)
        .map(|i| {
            let p = tree[i];
            if p < 0 || p as u64 == u32::MAX as u64 || p as usize >= j {
                None
            } else {
                Some(p as usize)
            }
        })
        .collect())
}

/// The triangles, every index a vertex (below `v`).
fn triangles(path: &Path, faces: &NpyArray, v: usize) -> Result<Vec<[u32; 3]>, FlameError> {
    let invalid = |reason: String| FlameError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let fi = (faces.to_i64()).ok_or_else(|| invalid("'f' is not integers".into()))?;
    if let Some(x) = fi.iter().find(|&&x| x < 0 || x as usize >= v) {
        return Err(invalid(format!("'f' has index {x}, outside 0..{v}")));
    }
    Ok(fi
        .chunks_exact(3)
        .map(|c| [c[0] as u32, c[1] as u32, c[2] as u32])
        .collect())
}

/// Writes a model as `.npz` in the layout [`load_npz`] reads (float32, with `n_shape`).
pub fn save_npz(model: &FlameModel, path: impl AsRef<Path>) -> Result<(), FlameError> {
    let (v, j) = (model.n_verts, model.n_joints);
    let k = model.n_shape + model.n_expr;
    let kintree: Vec<i64> = model
        .parents
        .iter()
        .map(|p| p.map_or(-1, |p| p as i64))
        .chain((0..j).map(|i| i as i64))
        .collect();
    let faces: Vec<i64> = model.faces.iter().flatten().map(|&x| x as i64).collect();
    let arrays = [
        NpyArray::from_f32(vec![v, 3], model.v_template.clone()),
        NpyArray::from_f32(vec![v, 3, k], model.shapedirs.clone()),
        NpyArray::from_f32(vec![v, 3, model.n_pose_basis()], model.posedirs.clone()),
        NpyArray::from_f32(vec![j, v], model.j_regressor.clone()),
        NpyArray::from_f32(vec![v, j], model.weights.clone()),
        NpyArray::from_i64(vec![2, j], kintree),
        NpyArray::from_i64(vec![model.faces.len(), 3], faces),
        NpyArray::from_i64(vec![1], vec![model.n_shape as i64]),
    ];
    let names = KEYS.iter().copied().chain(["n_shape"]);
    let pairs: Vec<(&str, &NpyArray)> = names.zip(arrays.iter()).collect();
    crate::npy::write_npz(path, &pairs)?;
    Ok(())
}
