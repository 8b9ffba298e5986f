//! `genflow collect`: a collection run and its printed summary.

use anyhow::Result;
use std::path::{Path, PathBuf};

use crate::collect::{CollectConfig, CollectSummary, Shard};
use crate::tasks::ExpertNoise;

/// Runs (or resumes) a collection into `out` and prints its summary.
pub fn run(cfg: &CollectConfig, seed: u64, noise: ExpertNoise, out: &Path, shard: Shard, json: bool) -> Result<CollectSummary> {
    let summary = crate::collect::collect_shard(cfg, seed, noise, out, shard, super::report_for(json))?;
    print(&summary, json)?;
    Ok(summary)
}

/// `genflow data merge`: the shards of a collection joined into `out`.
pub fn merge(shards: &[PathBuf], out: &Path, json: bool) -> Result<CollectSummary> {
    let summary = crate::collect::merge(shards, out)?;
    print(&summary, json)?;
    Ok(summary)
}

fn print(summary: &CollectSummary, json: bool) -> Result<()> {
    super::emit(summary, json, |s| {
        let per: Vec<String> = s.kept.iter().map(|(k, n)| format!("{k}: {n} kept, {} dropped", s.dropped[k])).collect();
        format!(
            "collected into {} ({}; {} run, {} resumed) in {:.1} s: {:.2} episodes/s, {:.1} frames/s",
            s.out, per.join("; "), s.episodes_run, s.episodes_resumed, s.seconds, s.episodes_per_s, s.frames_per_s
        )
    })
}

