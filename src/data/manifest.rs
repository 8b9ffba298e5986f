//! `manifest.json`: what a dataset holds and how it was made.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

pub const FORMAT_VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEntry {
    pub file: String,
    pub task: String,
    pub robot: String,
    pub index: usize,
    pub seed: u64,
    pub success: bool,
    pub length: usize,
    pub points_passed: usize,
    pub text: String,
    pub domain: String,
    pub sha256: String,
}

/// The camera of one (task, robot) scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraEntry {
    pub task: String,
    pub robot: String,
    pub name: String,
    pub intrinsics: [[f64; 3]; 3],
    pub extrinsics: [[f64; 4]; 4],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub generator: String,
    pub tasks: Vec<String>,
    pub robots: Vec<String>,
    /// "task/robot" -> (kept, dropped).
    pub counts: BTreeMap<String, (usize, usize)>,
    pub size: usize,
    pub t: usize,
    pub h: usize,
    pub w: usize,
    pub points: usize,
    pub seed: u64,
    pub cameras: Vec<CameraEntry>,
    /// The resolved collect configuration.
    pub config: serde_json::Value,
    pub episodes: Vec<EpisodeEntry>,
}

impl Manifest {
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {} (not a genflow dataset?)", path.display()))?;
        let m: Self = serde_json::from_str(&text).with_context(|| format!("{} is not a valid manifest", path.display()))?;
        if m.format_version != FORMAT_VERSION {
            anyhow::bail!("{}: format version {} (this genflow reads {FORMAT_VERSION})", path.display(), m.format_version);
        }
        Ok(m)
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        crate::io::write_atomic(dir.join("manifest.json"), serde_json::to_string_pretty(self)?.as_bytes())
    }
}

/// Hex sha256 of a file's bytes.
pub fn file_sha256(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
