//! numpy arrays on disk: `.npz` archives written atomically (each array is
//! `np.load`-able), and readers that name the file and array in errors.

use anyhow::{anyhow, bail, Context, Result};
use npyz::npz::NpzArchive;
use npyz::WriterBuilder;
use std::path::{Path, PathBuf};

use super::AtomicFile;

/// An `.npz` archive under construction: add arrays, then `save`.
#[derive(Default)]
pub struct Npz {
    arrays: Vec<(String, Vec<u64>, Data)>,
}

enum Data {
    F64(Vec<f64>),
    F32(Vec<f32>),
    U8(Vec<u8>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
}

impl Npz {
    pub fn new() -> Self {
        Self::default()
    }
    fn push(&mut self, name: &str, shape: &[usize], len: usize, data: Data) -> &mut Self {
        assert_eq!(shape.iter().product::<usize>(), len, "array '{name}': shape {shape:?} does not match {len} values");
        self.arrays.push((name.to_string(), shape.iter().map(|&s| s as u64).collect(), data));
        self
    }
    pub fn f64(&mut self, name: &str, shape: &[usize], v: Vec<f64>) -> &mut Self {
        let n = v.len();
        self.push(name, shape, n, Data::F64(v))
    }
    pub fn f32(&mut self, name: &str, shape: &[usize], v: Vec<f32>) -> &mut Self {
        let n = v.len();
        self.push(name, shape, n, Data::F32(v))
    }
    pub fn u8(&mut self, name: &str, shape: &[usize], v: Vec<u8>) -> &mut Self {
        let n = v.len();
        self.push(name, shape, n, Data::U8(v))
    }
    pub fn i64(&mut self, name: &str, shape: &[usize], v: Vec<i64>) -> &mut Self {
        let n = v.len();
        self.push(name, shape, n, Data::I64(v))
    }
    pub fn bool(&mut self, name: &str, shape: &[usize], v: Vec<bool>) -> &mut Self {
        let n = v.len();
        self.push(name, shape, n, Data::Bool(v))
    }

    /// Writes the archive to `path` atomically (deflate-compressed).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        use std::io::Write;
        let path = path.as_ref();
        let mut out = AtomicFile::create(path)?;
        {
            let err = |e: &dyn std::fmt::Display| anyhow!("cannot write {}: {e}", path.display());
            let mut zip = npyz::zip::ZipWriter::new(std::io::BufWriter::new(out.file()));
            // A fixed timestamp, so that the same arrays always give the same bytes.
            let opts = npyz::zip::write::FileOptions::default()
                .compression_method(npyz::zip::CompressionMethod::Deflated)
                .compression_level(Some(1))
                .last_modified_time(npyz::zip::DateTime::default());
            for (name, shape, data) in &self.arrays {
                zip.start_file(format!("{name}.npy"), opts).map_err(|e| err(&e))?;
                let (descr, bytes): (&str, std::borrow::Cow<[u8]>) = match data {
                    Data::F64(v) => ("<f8", bytemuck::cast_slice(v).into()),
                    Data::F32(v) => ("<f4", bytemuck::cast_slice(v).into()),
                    Data::U8(v) => ("|u1", v.as_slice().into()),
                    Data::I64(v) => ("<i8", bytemuck::cast_slice(v).into()),
                    Data::Bool(v) => ("|b1", v.iter().map(|&b| b as u8).collect::<Vec<u8>>().into()),
                };
                zip.write_all(&npy_header(descr, shape)).map_err(|e| err(&e))?;
                zip.write_all(&bytes).map_err(|e| err(&e))?;
            }
            zip.finish().map_err(|e| err(&e))?;
        }
        out.commit()
    }
}

/// The header of a version 1.0 `.npy` file: magic, version, and the
/// dictionary padded with spaces to a multiple of 64 bytes.
fn npy_header(descr: &str, shape: &[u64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Reads arrays from an `.npz` file, checking names and shapes.
pub struct NpzReader {
    path: PathBuf,
    archive: NpzArchive<std::io::BufReader<std::fs::File>>,
}

impl NpzReader {
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let archive = NpzArchive::open(&path).with_context(|| format!("cannot open {} as .npz", path.display()))?;
        Ok(Self { path, archive })
    }

    pub fn names(&self) -> Vec<String> {
        self.archive.array_names().map(String::from).collect()
    }

    /// Whether the file holds array `name` (for arrays that older files lack).
    pub fn has(&self, name: &str) -> bool {
        self.archive.array_names().any(|n| n == name)
    }

    /// Array `name` as f64 values (converted from its stored type) and its shape.
    pub fn f64(&mut self, name: &str) -> Result<(Vec<f64>, Vec<usize>)> {
        let path = self.path.display().to_string();
        let npy = self
            .archive
            .by_name(name)
            .with_context(|| format!("{path}: cannot read array '{name}' (truncated or corrupt file?)"))?
            .ok_or_else(|| anyhow!("{path}: has no array '{name}'"))?;
        npy_to_f64(npy, &format!("{path}: array '{name}'"))
    }

    /// Like `f64`, but fails unless the shape is `expected` (use 0 for any size).
    pub fn f64_shaped(&mut self, name: &str, expected: &[usize]) -> Result<Vec<f64>> {
        let (v, shape) = self.f64(name)?;
        let ok = shape.len() == expected.len() && shape.iter().zip(expected).all(|(s, e)| *e == 0 || s == e);
        if !ok {
            bail!("{}: array '{name}' has shape {shape:?}, expected {expected:?} (0 = any)", self.path.display());
        }
        Ok(v)
    }
}

/// A read error of an array's data, with the file named (npyz's own says
/// only "failed to fill whole buffer" when the data is cut short).
fn truncated(what: &str, e: std::io::Error) -> anyhow::Error {
    anyhow::anyhow!("{what}: cannot read the array's data ({e}); is the file truncated?")
}

fn npy_to_f64<R: std::io::Read>(npy: npyz::NpyFile<R>, what: &str) -> Result<(Vec<f64>, Vec<usize>)> {
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    // Column-major data read as row-major would be silently scrambled.
    if npy.header().order() == npyz::Order::Fortran && shape.iter().filter(|&&d| d > 1).count() > 1 {
        bail!("{what}: a Fortran-order (column-major) array; expected C order (numpy: np.ascontiguousarray(a) before np.save)");
    }
    let dtype = npy.dtype();
    let npyz::DType::Plain(ts) = &dtype else { bail!("{what}: structured arrays are not supported") };
    let values: Vec<f64> = match (ts.type_char(), ts.size_field()) {
        (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(|e| truncated(what, e))?,
        (npyz::TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(|e| truncated(what, e))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(|e| truncated(what, e))?.into_iter().map(|v| v as f64).collect(),
        (npyz::TypeChar::Int, 4) => npy.into_vec::<i32>().map_err(|e| truncated(what, e))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Uint, 1) => npy.into_vec::<u8>().map_err(|e| truncated(what, e))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Bool, 1) => npy.into_vec::<bool>().map_err(|e| truncated(what, e))?.into_iter().map(|b| b as u8 as f64).collect(),
        _ => bail!("{what}: unsupported dtype {}", dtype.descr()),
    };
    let n: usize = shape.iter().product();
    if values.len() != n {
        bail!("{what}: holds {} values, its shape {shape:?} says {n} (truncated?)", values.len());
    }
    Ok((values, shape))
}

/// Reads a `.npy` file as f64 values and shape; errors name the file.
pub fn read_npy_f64(path: impl AsRef<Path>) -> Result<(Vec<f64>, Vec<usize>)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let npy = npyz::NpyFile::new(&bytes[..]).with_context(|| format!("{} is not a .npy file", path.display()))?;
    npy_to_f64(npy, &path.display().to_string())
}

/// Writes f64 values with `shape` as a `.npy` file, atomically.
pub fn write_npy_f64(path: impl AsRef<Path>, shape: &[usize], values: &[f64]) -> Result<()> {
    let path = path.as_ref();
    if shape.iter().product::<usize>() != values.len() {
        bail!("{}: shape {shape:?} does not match {} values", path.display(), values.len());
    }
    let mut out = AtomicFile::create(path)?;
    {
        let shape: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
        let mut w = npyz::WriteOptions::new().default_dtype().shape(&shape).writer(std::io::BufWriter::new(out.file())).begin_nd()?;
        w.extend(values.iter().copied())?;
        w.finish()?;
    }
    out.commit()
}
