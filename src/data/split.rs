//! The train / held-out split of a dataset's episodes, and the check that a
//! resumed run trains on the dataset it started on; shared by the trainers.

use anyhow::{bail, Result};
use std::path::Path;

/// The episodes of a dataset split into training and held-out ones.
pub fn split(n: usize, holdout_every: usize) -> (Vec<usize>, Vec<usize>) {
    if holdout_every < 2 || n < 2 {
        return ((0..n).collect(), vec![]);
    }
    (0..n).partition(|i| (i % holdout_every) != holdout_every - 1)
}

/// The dataset a run folder records it was trained on.
pub struct TrainedOn<'a> {
    pub path: &'a str,
    /// sha256 of its `manifest.json` (older runs lack it).
    pub sha256: Option<&'a str>,
    /// The highest episode index the run's split uses.
    pub episodes: Option<usize>,
}

impl TrainedOn<'_> {
    /// Fails unless `dataset` (its manifest's sha256, its episode count) is
    /// the recorded one; runs without a recorded sha256 are held to their split.
    pub fn ensure_same(&self, run: &Path, dataset: &Path, sha256: &str, episodes: usize) -> Result<()> {
        let other = match self.sha256 {
            Some(h) => h != sha256,
            None => self.episodes.is_some_and(|e| e >= episodes),
        };
        if other {
            bail!("{} was trained on the dataset {}, not on {}; train into a new --out folder", run.display(), self.path, dataset.display());
        }
        Ok(())
    }
}
