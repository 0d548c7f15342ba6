//! Reading and writing NumPy `.npy` arrays and `.npz` archives.
//!
//! Supports the dtypes real FLAME files and converters use: little-endian (or byte-order-free)
//! float32/float64, signed and unsigned integers of 1–8 bytes and bool, in C or Fortran order.
//! Anything else is reported with what the header said.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// Errors from reading or writing `.npy`/`.npz` files. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a .npy array: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error(
        "{path}: unsupported dtype '{descr}' (supported: little-endian float32/float64, integers, bool)"
    )]
    Dtype { path: PathBuf, descr: String },
    #[error("{path}: {reason}")]
    Zip { path: PathBuf, reason: String },
    #[error("{path}: archive has no array '{key}' (has: {available})")]
    MissingKey {
        path: PathBuf,
        key: String,
        available: String,
    },
    #[error("{path}: expected {expected}, got shape {got:?}")]
    Shape {
        path: PathBuf,
        expected: String,
        got: Vec<usize>,
    },
}

/// Element storage of an array, in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    F32(Vec<f32>),
    F64(Vec<f64>),
    I64(Vec<i64>),
    U64(Vec<u64>),
    Bool(Vec<bool>),
}

impl NpyData {
    pub fn len(&self) -> usize {
        match self {
            NpyData::F32(v) => v.len(),
            NpyData::F64(v) => v.len(),
            NpyData::I64(v) => v.len(),
            NpyData::U64(v) => v.len(),
            NpyData::Bool(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn kind(&self) -> &'static str {
        match self {
            NpyData::F32(_) => "float32",
            NpyData::F64(_) => "float64",
            NpyData::I64(_) => "int64",
            NpyData::U64(_) => "uint64",
            NpyData::Bool(_) => "bool",
        }
    }
}

/// An n-dimensional array as read from or written to `.npy`, always in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl NpyArray {
    pub fn from_f32(shape: Vec<usize>, data: Vec<f32>) -> Self {
        let n = data.len();
        Self::shaped(shape, NpyData::F32(data), n)
    }

    pub fn from_i64(shape: Vec<usize>, data: Vec<i64>) -> Self {
        let n = data.len();
        Self::shaped(shape, NpyData::I64(data), n)
    }

    /// `data` (of `n` values) as an array of `shape`; the caller's sizes must agree.
    fn shaped(shape: Vec<usize>, data: NpyData, n: usize) -> Self {
        assert_eq!(shape.iter().product::<usize>(), n, "shape/data mismatch");
        Self { shape, data }
    }

    /// Values as f32 (floats are rounded, integers converted). `None` for bool arrays.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        Some(match &self.data {
            NpyData::F32(v) => v.clone(),
            NpyData::F64(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::I64(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::U64(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::Bool(_) => return None,
        })
    }

    /// Values as f64. `None` for bool arrays.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        Some(match &self.data {
            NpyData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::F64(v) => v.clone(),
            NpyData::I64(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::U64(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::Bool(_) => return None,
        })
    }

    /// Values as i64 (integers only; u64 values above i64::MAX wrap, as NumPy's cast does).
    pub fn to_i64(&self) -> Option<Vec<i64>> {
        Some(match &self.data {
            NpyData::I64(v) => v.clone(),
            NpyData::U64(v) => v.iter().map(|&x| x as i64).collect(),
            _ => return None,
        })
    }

    pub fn dtype_name(&self) -> &'static str {
        self.data.kind()
    }

    /// Reads a `.npy` file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, NpyError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| NpyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        read_npy(&mut BufReader::new(file), path)
    }

    /// Writes a `.npy` file (version 1.0 header, C order), via a temporary file and a rename.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), NpyError> {
        let path = path.as_ref();
        let io = |source| NpyError::Io {
            path: path.to_path_buf(),
            source,
        };
        let tmp = tmp_path(path);
        {
            let mut w = BufWriter::new(File::create(&tmp).map_err(io)?);
            self.write_to(&mut w).map_err(io)?;
            w.flush().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Serialises the array as `.npy` bytes.
    pub fn write_to(&self, w: &mut impl Write) -> std::io::Result<()> {
        let descr = match self.data {
            NpyData::F32(_) => "<f4",
            NpyData::F64(_) => "<f8",
            NpyData::I64(_) => "<i8",
            NpyData::U64(_) => "<u8",
            NpyData::Bool(_) => "|b1",
        };
        let shape = match self.shape.len() {
            0 => "()".to_string(),
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header =
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        // Pad so that magic (6) + version (2) + len (2) + header + '\n' is a multiple of 64.
        let total = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - total % 64) % 64));
        header.push('\n');
        w.write_all(b"\x93NUMPY\x01\x00")?;
        w.write_all(&(header.len() as u16).to_le_bytes())?;
        w.write_all(header.as_bytes())?;
        match &self.data {
            NpyData::F32(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            NpyData::F64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            NpyData::I64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            NpyData::U64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            NpyData::Bool(v) => v.iter().try_for_each(|&x| w.write_all(&[x as u8])),
        }
    }

    /// Checks the rank and (where given) each dimension; `None` matches any size.
    pub fn expect_shape(&self, path: &Path, dims: &[Option<usize>]) -> Result<(), NpyError> {
        let ok = self.shape.len() == dims.len()
            && self
                .shape
                .iter()
                .zip(dims)
                .all(|(&s, d)| d.is_none_or(|d| d == s));
        if ok {
            Ok(())
        } else {
            let expected = dims
                .iter()
                .map(|d| d.map_or("N".to_string(), |d| d.to_string()))
                .collect::<Vec<_>>()
                .join(", ");
            Err(NpyError::Shape {
                path: path.to_path_buf(),
                expected: format!("shape ({expected})"),
                got: self.shape.clone(),
            })
        }
    }
}

fn tmp_path(path: &Path) -> PathBuf {
    crate::temp_path(path)
}

/// Parses `.npy` bytes from a reader. `path` is only used in error messages.
pub fn read_npy(r: &mut impl Read, path: &Path) -> Result<NpyArray, NpyError> {
    let fmt = |reason: String| NpyError::Format {
        path: path.to_path_buf(),
        reason,
    };
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)
        .map_err(|_| fmt("file is shorter than the .npy magic string".into()))?;
    if &magic[..6] != b"\x93NUMPY" {
        return Err(fmt("missing the \\x93NUMPY magic string".into()));
    }
    let header_len = match magic[6] {
        1 => {
            let mut b = [0u8; 2];
            r.read_exact(&mut b)
                .map_err(|_| fmt("truncated header".into()))?;
            u16::from_le_bytes(b) as usize
        }
        2 | 3 => {
            let mut b = [0u8; 4];
            r.read_exact(&mut b)
                .map_err(|_| fmt("truncated header".into()))?;
            u32::from_le_bytes(b) as usize
        }
        v => return Err(fmt(format!("unknown format version {v}"))),
    };
    if header_len > 1 << 20 {
        return Err(fmt(format!("implausible header length {header_len}")));
    }
    let mut header = vec![0u8; header_len];
    r.read_exact(&mut header)
        .map_err(|_| fmt("truncated header".into()))?;
    let header = String::from_utf8_lossy(&header).to_string();
    let descr = header_str(&header, "descr")
        .ok_or_else(|| fmt(format!("no 'descr' in header {header:?}")))?;
    let fortran = header_value(&header, "fortran_order")
        .ok_or_else(|| fmt(format!("no 'fortran_order' in header {header:?}")))?
        .starts_with("True");
    let shape =
        parse_shape(&header).ok_or_else(|| fmt(format!("bad 'shape' in header {header:?}")))?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| fmt(format!("shape {shape:?} overflows")))?;

    let dtype_err = || NpyError::Dtype {
        path: path.to_path_buf(),
        descr: descr.clone(),
    };
    let (order, kind, size) = parse_descr(&descr).ok_or_else(dtype_err)?;
    if order == '>' && size > 1 {
        return Err(dtype_err());
    }
    let nbytes = count.checked_mul(size).ok_or_else(dtype_err)?;
    let mut raw = Vec::new();
    r.take(nbytes as u64)
        .read_to_end(&mut raw)
        .map_err(|source| NpyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if raw.len() != nbytes {
        return Err(fmt(format!(
            "truncated data: shape {shape:?} of {descr} needs {nbytes} bytes, file has {}",
            raw.len()
        )));
    }
    let data = decode_raw(&raw, kind, size).ok_or_else(dtype_err)?;
    let mut arr = NpyArray { shape, data };
    if fortran && arr.shape.len() > 1 {
        arr = fortran_to_c(arr);
    }
    Ok(arr)
}

/// Decodes little-endian raw bytes of the given NumPy kind (`f`, `i`, `u`, `b`) and item size.
pub(crate) fn decode_raw(raw: &[u8], kind: char, size: usize) -> Option<NpyData> {
    macro_rules! le {
        ($t:ty, $n:expr) => {
            raw.chunks_exact($n)
                .map(|c| <$t>::from_le_bytes(c.try_into().unwrap()))
        };
    }
    Some(match (kind, size) {
        ('f', 4) => NpyData::F32(le!(f32, 4).collect()),
        ('f', 8) => NpyData::F64(le!(f64, 8).collect()),
        ('f', 2) => NpyData::F32(
            le!(u16, 2)
                .map(|h| half::f16::from_bits(h).to_f32())
                .collect(),
        ),
        ('i', 1) => NpyData::I64(raw.iter().map(|&b| b as i8 as i64).collect()),
        ('i', 2) => NpyData::I64(le!(i16, 2).map(i64::from).collect()),
        ('i', 4) => NpyData::I64(le!(i32, 4).map(i64::from).collect()),
        ('i', 8) => NpyData::I64(le!(i64, 8).collect()),
        ('u', 1) => NpyData::I64(raw.iter().map(|&b| b as i64).collect()),
        ('u', 2) => NpyData::I64(le!(u16, 2).map(i64::from).collect()),
        ('u', 4) => NpyData::I64(le!(u32, 4).map(i64::from).collect()),
        ('u', 8) => NpyData::U64(le!(u64, 8).collect()),
        ('b', 1) => NpyData::Bool(raw.iter().map(|&b| b != 0).collect()),
        _ => return None,
    })
}

/// Splits a NumPy type string such as `<f4`, `|u1` or `=i8` into (byte order, kind, size).
pub(crate) fn parse_descr(descr: &str) -> Option<(char, char, usize)> {
    let mut chars = descr.chars();
    let first = chars.next()?;
    let (order, rest) = if "<>|=".contains(first) {
        (first, &descr[1..])
    } else {
        ('=', descr)
    };
    let order = if order == '=' {
        if cfg!(target_endian = "little") {
            '<'
        } else {
            '>'
        }
    } else {
        order
    };
    let mut rc = rest.chars();
    let kind = rc.next()?;
    let size: usize = rc.as_str().parse().ok()?;
    let kind = match kind {
        '?' => 'b',
        k => k,
    };
    Some((order, kind, size))
}

fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_a = format!("'{key}'");
    let pat_b = format!("\"{key}\"");
    let pos = header.find(&pat_a).or_else(|| header.find(&pat_b))?;
    let rest = &header[pos + key.len() + 2..];
    let colon = rest.find(':')?;
    Some(rest[colon + 1..].trim_start())
}

fn header_str(header: &str, key: &str) -> Option<String> {
    let v = header_value(header, key)?;
    let quote = v.chars().next()?;
    if quote != '\'' && quote != '"' {
        return None;
    }
    let end = v[1..].find(quote)?;
    Some(v[1..1 + end].to_string())
}

fn parse_shape(header: &str) -> Option<Vec<usize>> {
    let v = header_value(header, "shape")?;
    let inner = v.strip_prefix('(')?;
    let end = inner.find(')')?;
    inner[..end]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse().ok())
        .collect()
}

/// Reorders a Fortran-order array (first index fastest) into C order.
pub(crate) fn fortran_to_c(arr: NpyArray) -> NpyArray {
    let shape = arr.shape.clone();
    let n: usize = shape.iter().product();
    // Index map: C position -> Fortran position.
    let rank = shape.len();
    let mut fstride = vec![1usize; rank];
    for d in 1..rank {
        fstride[d] = fstride[d - 1] * shape[d - 1];
    }
    let mut idx = vec![0usize; rank];
    let mut map = Vec::with_capacity(n);
    for _ in 0..n {
        map.push(idx.iter().zip(&fstride).map(|(i, s)| i * s).sum::<usize>());
        for d in (0..rank).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    fn gather<T: Copy>(v: &[T], map: &[usize]) -> Vec<T> {
        map.iter().map(|&i| v[i]).collect()
    }
    let data = match &arr.data {
        NpyData::F32(v) => NpyData::F32(gather(v, &map)),
        NpyData::F64(v) => NpyData::F64(gather(v, &map)),
        NpyData::I64(v) => NpyData::I64(gather(v, &map)),
        NpyData::U64(v) => NpyData::U64(gather(v, &map)),
        NpyData::Bool(v) => NpyData::Bool(gather(v, &map)),
    };
    NpyArray { shape, data }
}

/// A `.npz` archive opened for reading arrays by name.
pub struct NpzReader {
    path: PathBuf,
    archive: zip::ZipArchive<BufReader<File>>,
}

impl NpzReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self, NpyError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| NpyError::Io {
            path: path.clone(),
            source,
        })?;
        let archive = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| NpyError::Zip {
            path: path.clone(),
            reason: format!("not a readable .npz (zip) archive: {e}"),
        })?;
        Ok(Self { path, archive })
    }

    /// Array names (the member names without `.npy`), sorted.
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .archive
            .file_names()
            .filter_map(Result::ok)
            .map(|n| n.strip_suffix(".npy").unwrap_or(&n).to_string())
            .collect();
        v.sort();
        v
    }

    pub fn contains(&self, key: &str) -> bool {
        self.archive.index_for_name(&format!("{key}.npy")).is_some()
            || self.archive.index_for_name(key).is_some()
    }

    /// Reads one array; a missing key lists what the archive has.
    pub fn read(&mut self, key: &str) -> Result<NpyArray, NpyError> {
        let member = format!("{key}.npy");
        let idx = self
            .archive
            .index_for_name(&member)
            .or_else(|| self.archive.index_for_name(key));
        let Some(idx) = idx else {
            return Err(NpyError::MissingKey {
                path: self.path.clone(),
                key: key.to_string(),
                available: self.names().join(", "),
            });
        };
        let label = PathBuf::from(format!("{}[{key}]", self.path.display()));
        let mut f = self.archive.by_index(idx).map_err(|e| NpyError::Zip {
            path: label.clone(),
            reason: format!("cannot read member: {e}"),
        })?;
        read_npy(&mut f, &label)
    }
}

/// Writes a `.npz` archive (deflate-compressed, as `numpy.savez_compressed`), atomically.
pub fn write_npz(path: impl AsRef<Path>, arrays: &[(&str, &NpyArray)]) -> Result<(), NpyError> {
    let path = path.as_ref();
    let zerr = |e: zip::result::ZipError| NpyError::Zip {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let io = |source| NpyError::Io {
        path: path.to_path_buf(),
        source,
    };
    let tmp = tmp_path(path);
    {
        let file = File::create(&tmp).map_err(io)?;
        let mut zw = zip::ZipWriter::new(BufWriter::new(file));
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .large_file(true);
        for (name, arr) in arrays {
            zw.start_file(format!("{name}.npy"), opts).map_err(zerr)?;
            arr.write_to(&mut zw).map_err(io)?;
        }
        let mut inner = zw.finish().map_err(zerr)?;
        inner.flush().map_err(io)?;
        inner.get_mut().sync_all().ok();
    }
    std::fs::rename(&tmp, path).map_err(io)
}

/// Writes an `f32` `.npy` of a known shape in pieces, so a large array never has to be in
/// memory at once: the header first, then [`NpyStreamWriter::push`] chunks in row-major order,
/// then [`NpyStreamWriter::finish`], which checks the count and renames the temporary file
/// into place (an interrupted write leaves no truncated array behind).
pub struct NpyStreamWriter {
    file: std::io::BufWriter<File>,
    tmp: PathBuf,
    path: PathBuf,
    expected: usize,
    written: usize,
}

impl NpyStreamWriter {
    pub fn create(path: impl AsRef<Path>, shape: Vec<usize>) -> Result<Self, NpyError> {
        let path = path.as_ref().to_path_buf();
        let tmp = path.with_extension("npy.tmp");
        let io = |source: std::io::Error| NpyError::Io {
            path: path.clone(),
            source,
        };
        let expected = shape.iter().product();
        let header = NpyArray {
            shape,
            data: NpyData::F32(Vec::new()),
        };
        let mut file = std::io::BufWriter::new(File::create(&tmp).map_err(io)?);
        header.write_to(&mut file).map_err(io)?;
        Ok(Self {
            file,
            tmp,
            path,
            expected,
            written: 0,
        })
    }

    pub fn push(&mut self, values: &[f32]) -> Result<(), NpyError> {
        let io = |source: std::io::Error| NpyError::Io {
            path: self.path.clone(),
            source,
        };
        if self.written + values.len() > self.expected {
            return Err(io(std::io::Error::other(format!(
                "more than the {} values of the array's shape",
                self.expected
            ))));
        }
        for x in values {
            self.file.write_all(&x.to_le_bytes()).map_err(io)?;
        }
        self.written += values.len();
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), NpyError> {
        let path = self.path.clone();
        let io = |source: std::io::Error| NpyError::Io {
            path: path.clone(),
            source,
        };
        if self.written != self.expected {
            return Err(io(std::io::Error::other(format!(
                "{} of {} values written",
                self.written, self.expected
            ))));
        }
        self.file.flush().map_err(io)?;
        drop(self.file);
        std::fs::rename(&self.tmp, &self.path).map_err(io)
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_streamed_array_reads_back_and_a_short_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.npy");
        let mut w = NpyStreamWriter::create(&path, vec![3, 2]).unwrap();
        w.push(&[1.0, 2.0]).unwrap();
        w.push(&[3.0, 4.0, 5.0, 6.0]).unwrap();
        assert!(w.push(&[7.0]).is_err(), "more than the shape holds");
        w.finish().unwrap();
        let a = NpyArray::read(&path).unwrap();
        assert_eq!(a.shape, vec![3, 2]);
        assert_eq!(a.to_f32().unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        // Fewer values than the shape: an error, and no file left at the path.
        let short = dir.path().join("short.npy");
        let mut w = NpyStreamWriter::create(&short, vec![4]).unwrap();
        w.push(&[1.0]).unwrap();
        assert!(w.finish().is_err());
        assert!(!short.exists());
    }
    use super::*;

    #[test]
    fn roundtrip_f32_and_header_alignment() {
        let a = NpyArray::from_f32(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        let mut buf = Vec::new();
        a.write_to(&mut buf).unwrap();
        let header_len = u16::from_le_bytes([buf[8], buf[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let b = read_npy(&mut buf.as_slice(), Path::new("x.npy")).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn fortran_order_is_reordered() {
        // A 2x3 array [[0,1,2],[3,4,5]] stored column-major: 0,3,1,4,2,5.
        let header = "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }";
        let mut buf = b"\x93NUMPY\x01\x00".to_vec();
        buf.extend((header.len() as u16).to_le_bytes());
        buf.extend(header.as_bytes());
        for x in [0.0f64, 3.0, 1.0, 4.0, 2.0, 5.0] {
            buf.extend(x.to_le_bytes());
        }
        let a = read_npy(&mut buf.as_slice(), Path::new("f.npy")).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.to_f32().unwrap(), vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn truncated_and_big_endian_are_errors() {
        let a = NpyArray::from_f32(vec![4], vec![1.0; 4]);
        let mut buf = Vec::new();
        a.write_to(&mut buf).unwrap();
        buf.truncate(buf.len() - 3);
        let e = read_npy(&mut buf.as_slice(), Path::new("t.npy")).unwrap_err();
        assert!(
            e.to_string().contains("t.npy") && e.to_string().contains("truncated"),
            "{e}"
        );

        let header = "{'descr': '>f4', 'fortran_order': False, 'shape': (1,), }";
        let mut buf = b"\x93NUMPY\x01\x00".to_vec();
        buf.extend((header.len() as u16).to_le_bytes());
        buf.extend(header.as_bytes());
        buf.extend([0u8; 4]);
        let e = read_npy(&mut buf.as_slice(), Path::new("b.npy")).unwrap_err();
        assert!(e.to_string().contains(">f4"), "{e}");

        let e = read_npy(&mut &b"hello world"[..], Path::new("n.npy")).unwrap_err();
        assert!(e.to_string().contains("magic"), "{e}");
    }

    #[test]
    fn npz_roundtrip_and_missing_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npz");
        let a = NpyArray::from_f32(vec![3], vec![1.0, 2.0, 3.0]);
        let b = NpyArray::from_i64(vec![1, 2], vec![-1, 7]);
        write_npz(&p, &[("a", &a), ("b", &b)]).unwrap();
        let mut r = NpzReader::open(&p).unwrap();
        assert_eq!(r.names(), vec!["a", "b"]);
        assert_eq!(r.read("a").unwrap(), a);
        assert_eq!(r.read("b").unwrap(), b);
        let e = r.read("c").unwrap_err().to_string();
        assert!(e.contains("'c'") && e.contains("a, b"), "{e}");
    }
}
