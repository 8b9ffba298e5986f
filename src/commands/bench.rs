//! `genflow bench sim`: throughput of physics, environment steps and
//! rendering.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

use super::emit;
use crate::env::Env;
use crate::robots::RobotKind;
use crate::tasks::ExpertNoise;

#[derive(Serialize)]
pub struct SimBench {
    pub task: String,
    pub robot: String,
    pub physics_steps_per_s: f64,
    pub env_steps_per_s: f64,
    pub render_fps_128: f64,
    pub render_fps_480: f64,
    pub render_depth_seg_fps_128: f64,
}

fn rate(n: usize, start: Instant) -> f64 {
    n as f64 / start.elapsed().as_secs_f64().max(1e-9)
}

pub fn sim(task: &str, robot: RobotKind, seconds: f64, json: bool) -> Result<SimBench> {
    let mut env = Env::new(task, robot)?;
    env.reset(0)?;
    // Physics alone: the robot holds its pose.
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed().as_secs_f64() < seconds {
        env.world_mut().step(100)?;
        n += 100;
    }
    let physics = rate(n, start);

    // Environment steps under the expert, resetting as episodes end.
    let mut expert = env.expert(ExpertNoise::NONE, 0);
    env.reset(0)?;
    let (start, mut n, mut episode) = (Instant::now(), 0, 0);
    while start.elapsed().as_secs_f64() < seconds {
        let a = env.expert_action(expert.as_mut());
        n += 1;
        if env.step(&a)?.done {
            episode += 1;
            env.reset(episode)?;
            expert = env.expert(ExpertNoise::NONE, episode);
        }
    }
    let env_rate = rate(n, start);

    let mut fps = |size: usize, full: bool| -> Result<f64> {
        let mut r = env.renderer(size)?;
        let (start, mut n) = (Instant::now(), 0);
        while start.elapsed().as_secs_f64() < seconds || n < 3 {
            env.render(&mut r, full)?;
            if full {
                env.segment(&mut r)?;
            }
            n += 1;
        }
        Ok(rate(n, start))
    };
    let (f128, f480, fseg) = (fps(128, false)?, fps(480, false)?, fps(128, true)?);
    let b = SimBench {
        task: task.into(),
        robot: robot.name().into(),
        physics_steps_per_s: physics,
        env_steps_per_s: env_rate,
        render_fps_128: f128,
        render_fps_480: f480,
        render_depth_seg_fps_128: fseg,
    };
    emit(&b, json, |b| {
        format!(
            "{} on {}: {:.0} physics steps/s, {:.1} env steps/s (expert, no rendering), render {:.1} frames/s at 128 px, {:.1} at 480 px, {:.1} at 128 px with depth + segmentation",
            b.task, b.robot, b.physics_steps_per_s, b.env_steps_per_s, b.render_fps_128, b.render_fps_480, b.render_depth_seg_fps_128
        )
    })?;
    Ok(b)
}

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
pub fn collect(cfg: &crate::config::Config, episodes: usize, sizes: &[usize], json: bool) -> Result<Vec<CollectBenchRow>> {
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
            let s = crate::collect::collect(&c, cfg.seed, noise, &dir)?;
            std::fs::remove_dir_all(&dir).ok();
            rows.push(CollectBenchRow { workers, size, episodes: s.episodes_run, seconds: s.seconds, episodes_per_s: s.episodes_per_s, frames_per_s: s.frames_per_s });
        }
    }
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        println!("{:>7} {:>5} {:>8} {:>8} {:>11} {:>9}", "workers", "size", "episodes", "seconds", "episodes/s", "frames/s");
        for r in &rows {
            println!("{:>7} {:>5} {:>8} {:>8.1} {:>11.2} {:>9.1}", r.workers, r.size, r.episodes, r.seconds, r.episodes_per_s, r.frames_per_s);
        }
    }
    Ok(rows)
}
