//! Mesh and vertex-sequence output: OBJ, binary PLY, and `(T, V, 3)` float32 `.npy`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::npy::{NpyArray, NpyError};

/// Writes one frame as a Wavefront OBJ (vertices in metres, 1-based faces), atomically.
pub fn write_obj(path: &Path, verts: &[f32], faces: &[[u32; 3]]) -> std::io::Result<()> {
    atomic(path, |w| {
        writeln!(
            w,
            "# vqface FLAME mesh: {} vertices, {} faces",
            verts.len() / 3,
            faces.len()
        )?;
        for v in verts.chunks_exact(3) {
            writeln!(w, "v {:.7} {:.7} {:.7}", v[0], v[1], v[2])?;
        }
        for f in faces {
            writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
        }
        Ok(())
    })
}

/// Writes one frame as a binary little-endian PLY, atomically.
pub fn write_ply(path: &Path, verts: &[f32], faces: &[[u32; 3]]) -> std::io::Result<()> {
    atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment vqface FLAME mesh\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            verts.len() / 3,
            faces.len()
        )?;
        for x in verts {
            w.write_all(&x.to_le_bytes())?;
        }
        for f in faces {
            w.write_all(&[3u8])?;
            for &i in f {
                w.write_all(&(i as i32).to_le_bytes())?;
            }
        }
        Ok(())
    })
}

/// Writes a vertex sequence `(T, V, 3)` as float32 `.npy`.
pub fn write_vertex_sequence(
    path: &Path,
    verts: &[f32],
    frames: usize,
    n_verts: usize,
) -> Result<(), NpyError> {
    NpyArray::from_f32(vec![frames, n_verts, 3], verts.to_vec()).write(path)
}

fn atomic(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    formats::write_atomic_with(path, body)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obj_and_ply_contents() {
        let dir = tempfile::tempdir().unwrap();
        let v = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let f = [[0u32, 1, 2]];
        let obj = dir.path().join("a.obj");
        write_obj(&obj, &v, &f).unwrap();
        let s = std::fs::read_to_string(&obj).unwrap();
        assert_eq!(s.lines().filter(|l| l.starts_with("v ")).count(), 3);
        assert!(s.contains("f 1 2 3"));
        let ply = dir.path().join("a.ply");
        write_ply(&ply, &v, &f).unwrap();
        let b = std::fs::read(&ply).unwrap();
        let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(b.len() - end, 9 * 4 + 1 + 3 * 4);
    }
}
