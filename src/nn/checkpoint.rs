//! Module weights on disk as SafeTensors: written to a temporary file and
//! renamed into place (a kill never leaves a half-written checkpoint), read
//! with errors that name the file. The header is rewritten with its keys
//! sorted, so that the same tensors always give the same bytes (burn-store
//! writes its metadata from a hash map, in an order that changes from run
//! to run).

use anyhow::{bail, Context, Result};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use std::path::Path;

pub fn save_module<M: ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    let mut store = SafetensorsStore::from_file(&tmp);
    m.save_into(&mut store).map_err(|e| anyhow::anyhow!("cannot write {}: {e:?}", tmp.display()))?;
    canonical_header(&tmp)?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot move {} into place", tmp.display()))
}

/// Rewrites a SafeTensors file's JSON header with sorted keys (serde_json's
/// map is ordered), padded with spaces so that the data stays 8-byte
/// aligned; the tensor data is not touched.
fn canonical_header(path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let n = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize);
    let Some(n) = n.filter(|&n| 8 + n <= bytes.len()) else { bail!("{}: not a SafeTensors file", path.display()) };
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).with_context(|| format!("{}: unreadable SafeTensors header", path.display()))?;
    let mut text = serde_json::to_string(&header)?;
    while (8 + text.len()) % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend((text.len() as u64).to_le_bytes());
    out.extend(text.as_bytes());
    out.extend(&bytes[8 + n..]);
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;

    #[test]
    fn the_same_tensors_give_the_same_bytes_and_load_back() {
        let dev = crate::nn::device(crate::nn::ComputeDevice::Flex, 3).unwrap();
        let m: burn::nn::Linear = LinearConfig::new(5, 3).init(&dev);
        let dir = std::env::temp_dir().join(format!("genflow-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files: Vec<Vec<u8>> = (0..6)
            .map(|i| {
                let p = dir.join(format!("m{i}.safetensors"));
                save_module(&m, &p).unwrap();
                std::fs::read(&p).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]), "six saves of one module wrote different bytes");
        let mut back: burn::nn::Linear = LinearConfig::new(5, 3).init(&dev);
        load_module(&mut back, &dir.join("m0.safetensors")).unwrap();
        assert_eq!(back.weight.val().into_data(), m.weight.val().into_data());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

pub fn load_module<M: ModuleSnapshot>(m: &mut M, path: &Path) -> Result<()> {
    if !path.is_file() {
        bail!("checkpoint {} does not exist", path.display());
    }
    let mut store = SafetensorsStore::from_file(path);
    m.load_from(&mut store).map_err(|e| anyhow::anyhow!("cannot load {}: {e:?}", path.display()))?;
    Ok(())
}
