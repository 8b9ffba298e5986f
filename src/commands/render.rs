//! `genflow render`: one expert episode as a GIF.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::emit;
use crate::io::write_gif;
use crate::robots::RobotKind;
use crate::tasks::ExpertNoise;

#[derive(Serialize)]
struct RenderSummary {
    task: String,
    robot: String,
    seed: u64,
    frames: usize,
    success: bool,
    out: String,
}

pub fn render(task: &str, robot: RobotKind, seed: u64, size: usize, noise: ExpertNoise, out: &Path, json: bool) -> Result<()> {
    if !(16..=640).contains(&size) {
        anyhow::bail!("--size: expected 16..=640 pixels, got {size}");
    }
    let v = crate::env::expert_video(task, robot, seed, size, noise, super::report_for(json))?;
    write_gif(out, &v.frames, size, size, v.fps)?;
    let s = RenderSummary { task: task.into(), robot: robot.name().into(), seed, frames: v.frames.len(), success: v.success, out: out.display().to_string() };
    emit(&s, json, |s| format!("{} frames of {} on {} (seed {}, success {}) written to {}", s.frames, s.task, s.robot, s.seed, s.success, s.out))
}

/// `genflow render --dataset`.
pub fn dataset_episode(dir: &Path, index: usize, out: &Path, json: bool) -> Result<()> {
    let d = crate::data::draw_episode(dir, index, out)?;
    emit(&d, json, |d| format!("episode {} of {}: {} filtered points drawn into {}", d.episode, d.dataset, d.points, d.out))
}
