//! Module weights on disk as SafeTensors: written to a temporary file and
//! renamed into place (a kill never leaves a half-written checkpoint), read
//! with errors that name the file.

use anyhow::{bail, Context, Result};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use std::path::Path;

pub fn save_module<M: ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    let mut store = SafetensorsStore::from_file(&tmp);
    m.save_into(&mut store).map_err(|e| anyhow::anyhow!("cannot write {}: {e:?}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot move {} into place", tmp.display()))
}

pub fn load_module<M: ModuleSnapshot>(m: &mut M, path: &Path) -> Result<()> {
    if !path.is_file() {
        bail!("checkpoint {} does not exist", path.display());
    }
    let mut store = SafetensorsStore::from_file(path);
    m.load_from(&mut store).map_err(|e| anyhow::anyhow!("cannot load {}: {e:?}", path.display()))?;
    Ok(())
}
