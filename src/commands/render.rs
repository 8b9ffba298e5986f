//! `genflow render`: one expert episode as a GIF.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::{emit, progress};
use crate::env::Env;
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
    let mut env = Env::new(task, robot)?;
    let mut renderer = env.renderer(size)?;
    env.reset(seed)?;
    let mut expert = env.expert(noise, seed);
    let mut frames = vec![env.render(&mut renderer, false)?.rgb];
    let bar = progress(env.max_steps() as u64, "steps");
    let success = loop {
        let action = env.expert_action(expert.as_mut());
        let info = env.step(&action)?;
        frames.push(env.render(&mut renderer, false)?.rgb);
        bar.inc(1);
        if info.done {
            break info.phase.success;
        }
    };
    bar.finish_and_clear();
    let fps = 1.0 / env.robot().control_period(env.world());
    write_gif(out, &frames, size, size, fps)?;
    let s = RenderSummary { task: task.into(), robot: robot.name().into(), seed, frames: frames.len(), success, out: out.display().to_string() };
    emit(&s, json, |s| format!("{} frames of {} on {} (seed {}, success {}) written to {}", s.frames, s.task, s.robot, s.seed, s.success, s.out))
}
