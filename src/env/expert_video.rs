//! `genflow render`: one scripted-expert episode, frame by frame.

use anyhow::Result;

use super::Env;
use crate::io::Report;
use crate::robots::RobotKind;
use crate::tasks::ExpertNoise;

/// The frames of one expert episode (RGB, `size` x `size`, the reset's first).
pub struct ExpertVideo {
    pub frames: Vec<Vec<u8>>,
    pub success: bool,
    /// Frames per second of simulated time (one per control period).
    pub fps: f64,
}

/// Renders the scripted expert's episode of `seed` at `size` pixels.
pub fn expert_video(task: &str, robot: RobotKind, seed: u64, size: usize, noise: ExpertNoise, report: &dyn Report) -> Result<ExpertVideo> {
    let mut env = Env::new(task, robot)?;
    let mut renderer = env.renderer(size)?;
    env.reset(seed)?;
    let mut expert = env.expert(noise, seed);
    let mut frames = vec![env.render(&mut renderer, false)?.rgb];
    let bar = report.bar(env.max_steps() as u64, "steps");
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
    Ok(ExpertVideo { frames, success, fps })
}
