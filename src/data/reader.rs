//! Reading a dataset for training: the manifest, checked episode files,
//! and seeded batches of flow samples.

use anyhow::{bail, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

use super::{EpisodeArrays, EpisodeEntry, Manifest};

pub struct Dataset {
    dir: PathBuf,
    pub manifest: Manifest,
}

/// What the flow model trains on: the condition and the target flow.
#[derive(Clone, Debug)]
pub struct FlowSample {
    pub entry: EpisodeEntry,
    pub first_frame: Vec<u8>,
    pub size: usize,
    /// First-frame (u, v) of the H x W grid.
    pub keypoints: Vec<f32>,
    pub flow: crate::flow::Flow,
    pub filtered_indices: Vec<i64>,
}

impl FlowSample {
    /// The first-frame keypoints as (u, v) pairs, the form a flow condition takes.
    pub fn keypoint_pairs(&self) -> Vec<[f32; 2]> {
        self.keypoints.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
    }
}

impl Dataset {
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let manifest = Manifest::load(&dir)?;
        Ok(Self { dir, manifest })
    }

    pub fn len(&self) -> usize {
        self.manifest.episodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.manifest.episodes.is_empty()
    }

    pub fn path_of(&self, i: usize) -> PathBuf {
        self.dir.join(&self.manifest.episodes[i].file)
    }

    /// Episode `i`, with its arrays checked against the manifest.
    pub fn episode(&self, i: usize) -> Result<EpisodeArrays> {
        if i >= self.len() {
            bail!("{}: has {} episodes, asked for episode {i}", self.dir.display(), self.len());
        }
        let path = self.path_of(i);
        let ep = EpisodeArrays::load(&path)?;
        let m = &self.manifest;
        if ep.size != m.size || ep.flow.t != m.t || ep.flow.h != m.h || ep.flow.w != m.w {
            bail!(
                "{}: size {} and flow [3, {}, {}, {}] do not match the manifest's {} and [3, {}, {}, {}]",
                path.display(), ep.size, ep.flow.t, ep.flow.h, ep.flow.w, m.size, m.t, m.h, m.w
            );
        }
        Ok(ep)
    }

    pub fn sample(&self, i: usize) -> Result<FlowSample> {
        let ep = self.episode(i)?;
        Ok(FlowSample {
            entry: self.manifest.episodes[i].clone(),
            first_frame: ep.first_frame,
            size: ep.size,
            keypoints: ep.keypoints,
            flow: ep.flow,
            filtered_indices: ep.filtered_indices,
        })
    }

    /// Episode indices split into batches, shuffled with `seed` (one epoch).
    pub fn batches(&self, batch: usize, seed: u64, indices: &[usize]) -> Vec<Vec<usize>> {
        let mut idx = indices.to_vec();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        idx.chunks(batch.max(1)).map(|c| c.to_vec()).collect()
    }
}
