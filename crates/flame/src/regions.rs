//! Named vertex sets: `lips` for LVE, `upper_face` for FDD, and whatever else a file names.

use std::collections::BTreeMap;
use std::path::Path;

use crate::model::FlameError;
use crate::pickle;

/// Region names every evaluation needs.
pub const LIPS: &str = "lips";
pub const UPPER_FACE: &str = "upper_face";

/// Vertex index sets by name, each checked against the vertex count.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Regions {
    pub sets: BTreeMap<String, Vec<usize>>,
}

impl Regions {
    pub fn get(&self, name: &str) -> Option<&[usize]> {
        self.sets.get(name).map(Vec::as_slice)
    }

    /// The region or an error saying which ones exist.
    pub fn require(&self, name: &str) -> Result<&[usize], FlameError> {
        self.get(name).ok_or_else(|| FlameError::Input {
            what: "regions".into(),
            reason: format!(
                "no region '{name}' (have: {})",
                self.sets.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })
    }

    pub fn insert(&mut self, name: &str, indices: Vec<usize>) {
        self.sets.insert(name.to_string(), indices);
    }

    /// Reads `FLAME_masks.pkl` (a dict of region name → index array).
    pub fn from_masks_pkl(path: &Path, n_verts: usize) -> Result<Self, FlameError> {
        let perr = |reason: String| FlameError::Pickle {
            path: path.to_path_buf(),
            reason,
        };
        let bytes = std::fs::read(path).map_err(|e| FlameError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let root = pickle::unpickle(&bytes).map_err(perr)?;
        let mut out = Regions::default();
        for key in root.keys() {
            let v = root.get(&key).expect("key listed");
            let arr = pickle::to_array(&v).map_err(|e| perr(format!("'{key}': {e}")))?;
            let idx = arr.to_i64().ok_or_else(|| {
                perr(format!(
                    "'{key}' is {}, expected integers",
                    arr.dtype_name()
                ))
            })?;
            out.insert(&key, check(path, &key, idx, n_verts)?);
        }
        if out.sets.is_empty() {
            return Err(perr("no regions in the file".into()));
        }
        Ok(out)
    }

    /// Reads one region from a text file: one vertex index per line (blank lines and `#`
    /// comments allowed).
    pub fn read_index_file(path: &Path, n_verts: usize) -> Result<Vec<usize>, FlameError> {
        let text = std::fs::read_to_string(path).map_err(|e| FlameError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let mut idx = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let i: i64 = line.parse().map_err(|_| FlameError::Invalid {
                path: path.to_path_buf(),
                reason: format!("line {}: {line:?} is not a vertex index", n + 1),
            })?;
            idx.push(i);
        }
        let name = path.display().to_string();
        check(path, &name, idx, n_verts)
    }

    /// Writes one region as an index file.
    pub fn write_index_file(path: &Path, indices: &[usize]) -> std::io::Result<()> {
        let mut s = String::with_capacity(indices.len() * 6);
        for i in indices {
            s.push_str(&i.to_string());
            s.push('\n');
        }
        std::fs::write(path, s)
    }
}

fn check(path: &Path, name: &str, idx: Vec<i64>, n_verts: usize) -> Result<Vec<usize>, FlameError> {
    if idx.is_empty() {
        return Err(FlameError::Invalid {
            path: path.to_path_buf(),
            reason: format!("region '{name}' is empty"),
        });
    }
    if let Some(bad) = idx.iter().find(|&&i| i < 0 || i as usize >= n_verts) {
        return Err(FlameError::Invalid {
            path: path.to_path_buf(),
            reason: format!(
                "region '{name}' has vertex {bad}, but the model has {n_verts} vertices"
            ),
        });
    }
    Ok(idx.into_iter().map(|i| i as usize).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_file_roundtrip_and_range_check() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("lips.txt");
        Regions::write_index_file(&p, &[3, 1, 4]).unwrap();
        assert_eq!(Regions::read_index_file(&p, 5).unwrap(), vec![3, 1, 4]);
        let e = Regions::read_index_file(&p, 4).unwrap_err().to_string();
        assert!(e.contains("lips.txt") && e.contains("vertex 4"), "{e}");
        std::fs::write(&p, "1\nx\n").unwrap();
        let e = Regions::read_index_file(&p, 4).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
    }
}
