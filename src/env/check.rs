//! `genflow envs check`: how often a task's scripted expert (or a random
//! policy) succeeds, with exploration-sized noise on its actions, and what
//! the physics did (objects sunk or launched, failures).

use anyhow::{bail, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

use super::{ActionSpace, Env};
use crate::io::Report;
use crate::robots::RobotKind;
use crate::tasks::ExpertNoise;

/// Which policy `envs check` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ActingPolicy {
    Expert,
    Random,
}

#[derive(Clone, Debug, Serialize)]
pub struct CheckSummary {
    pub task: String,
    pub robot: String,
    pub policy: ActingPolicy,
    pub episodes: usize,
    pub seed: u64,
    /// Std of the Gaussian noise added to every action dimension, in
    /// units of that dimension's half range.
    pub action_noise: f64,
    /// The dimensions the noise goes to (those a policy in this action space drives).
    pub noise_dims: ActionSpace,
    pub success_rate: f64,
    /// Episodes in which an object went through a surface or was launched
    /// (`env::Mishap`), at any step.
    pub sunk_episodes: usize,
    pub launched_episodes: usize,
    /// Episodes in which the task's failure test tripped (`Task::failed`:
    /// the mug knocked over), what `rl.end_on_failure` would have ended.
    pub failed_episodes: usize,
    /// Of those, the ones that succeeded all the same (none, if the test is
    /// sound: a failure state cannot be undone).
    pub failed_then_succeeded: usize,
    pub mean_length: f64,
    pub env_steps_per_s: f64,
    pub physics_steps_per_s: f64,
}

/// `genflow envs check`: runs `episodes` episodes of `policy` and measures success and speed.
/// `action_noise` adds Gaussian noise of that std (in units of each
/// dimension's half range) to every action before it is applied, as a
/// measure of how much exploration noise the task forgives.
#[allow(clippy::too_many_arguments)]
pub fn check(task: &str, robot: RobotKind, episodes: usize, seed: u64, policy: ActingPolicy, noise: ExpertNoise, action_noise: f64, noise_dims: ActionSpace, report: &dyn Report) -> Result<CheckSummary> {
    if episodes == 0 {
        bail!("--episodes: expected at least 1 episode, got 0");
    }
    if !(action_noise.is_finite() && action_noise >= 0.0) {
        bail!("--action-noise: expected a non-negative number, got {action_noise}");
    }
    let mut env = Env::new(task, robot)?;
    let (low, high) = env.robot().action_bounds();
    let bar = report.bar(episodes as u64, "episodes");
    let (mut successes, mut steps, mut physics) = (0usize, 0usize, 0usize);
    let (mut sunk, mut launched, mut failed, mut recovered) = (0usize, 0usize, 0usize, 0usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    let start = Instant::now();
    for ep in 0..episodes {
        let ep_seed = seed.wrapping_add(ep as u64);
        env.reset(ep_seed)?;
        let t0 = env.world().time();
        let mut expert = env.expert(noise, ep_seed);
        // Its own stream per episode, so episode k's noise does not depend on
        // how long the episodes before it ran.
        let mut noise_rng = ChaCha8Rng::seed_from_u64(ep_seed ^ 0xAC71_0000_0015_E000);
        let (mut ep_sunk, mut ep_launched, mut ep_failed) = (false, false, false);
        loop {
            let mut action: Vec<f64> = match policy {
                ActingPolicy::Expert => env.expert_action(expert.as_mut()),
                ActingPolicy::Random => low.iter().zip(&high).map(|(l, h)| rng.random_range(*l..=*h)).collect(),
            };
            if action_noise > 0.0 {
                let dim = action.len();
                for (i, a) in action.iter_mut().enumerate().filter(|(i, _)| noise_dims.drives(*i, dim)) {
                    let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut noise_rng);
                    *a = (*a + action_noise * 0.5 * (high[i] - low[i]) * z).clamp(low[i], high[i]);
                }
            }
            let info = env.step(&action)?;
            ep_sunk |= info.mishap.sunk;
            ep_launched |= info.mishap.launched;
            ep_failed |= info.failed;
            if info.done {
                successes += info.phase.success as usize;
                recovered += (ep_failed && info.phase.success) as usize;
                break;
            }
        }
        sunk += ep_sunk as usize;
        launched += ep_launched as usize;
        failed += ep_failed as usize;
        steps += env.steps();
        physics += ((env.world().time() - t0) / env.world().timestep()).round() as usize;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    let summary = CheckSummary {
        task: task.to_string(),
        robot: robot.name().to_string(),
        policy,
        episodes,
        seed,
        action_noise,
        noise_dims,
        success_rate: successes as f64 / episodes as f64,
        sunk_episodes: sunk,
        launched_episodes: launched,
        failed_episodes: failed,
        failed_then_succeeded: recovered,
        mean_length: steps as f64 / episodes as f64,
        env_steps_per_s: steps as f64 / secs,
        physics_steps_per_s: physics as f64 / secs,
    };
    Ok(summary)
}

