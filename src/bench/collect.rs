//! `genflow bench collect`: collect's throughput.

use anyhow::Result;
use serde::Serialize;

use crate::tasks::ExpertNoise;

#[derive(Serialize)]
pub struct CollectBenchRow {
    pub workers: usize,
    pub size: usize,
    pub episodes: usize,
    pub seconds: f64,
    pub episodes_per_s: f64,
    pub frames_per_s: f64,
}

/// `genflow bench collect`: `collect` throughput with 1 and 2 workers at each size.
pub fn run(cfg: &crate::config::Config, episodes: usize, sizes: &[usize]) -> Result<Vec<CollectBenchRow>> {
    let mut rows = Vec::new();
    for &size in sizes {
        for workers in [1, 2] {
            let dir = std::env::temp_dir().join(format!("genflow-bench-collect-{}-{size}-{workers}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let mut c = cfg.collect.clone();
            c.size = size;
            c.workers = workers;
            c.episodes_per_task = episodes;
            let noise = ExpertNoise { std: cfg.envs.expert_noise_std, offset: cfg.envs.expert_noise_offset };
            let s = crate::collect::collect(&c, cfg.seed, noise, &dir, &crate::io::Console)?;
            std::fs::remove_dir_all(&dir).ok();
            rows.push(CollectBenchRow { workers, size, episodes: s.episodes_run, seconds: s.seconds, episodes_per_s: s.episodes_per_s, frames_per_s: s.frames_per_s });
        }
    }
    Ok(rows)
}

