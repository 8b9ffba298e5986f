//! `genflow collect`: a collection run and its printed summary.

use anyhow::Result;
use std::path::Path;

use crate::collect::{CollectConfig, CollectSummary};
use crate::tasks::ExpertNoise;

/// Runs (or resumes) a collection into `out` and prints its summary.
pub fn run(cfg: &CollectConfig, seed: u64, noise: ExpertNoise, out: &Path, json: bool) -> Result<CollectSummary> {
    let summary = crate::collect::collect(cfg, seed, noise, out, super::report_for(json))?;
    super::emit(&summary, json, |s| {
        let per: Vec<String> = s.kept.iter().map(|(k, n)| format!("{k}: {n} kept, {} dropped", s.dropped[k])).collect();
        format!(
            "collected into {} ({}; {} run, {} resumed) in {:.1} s: {:.2} episodes/s, {:.1} frames/s",
            s.out, per.join("; "), s.episodes_run, s.episodes_resumed, s.seconds, s.episodes_per_s, s.frames_per_s
        )
    })?;
    Ok(summary)
}

