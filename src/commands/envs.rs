//! `genflow envs list | check | rollout`.

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::{emit, progress};
use crate::config::parse_yaml;
use crate::env::Env;
use crate::io::{read_npy_f64, Npz};
use crate::rl::ActionSpace;
use crate::robots::RobotKind;
use crate::tasks::{self, ExpertNoise, Init};

#[derive(Serialize)]
struct TaskRow {
    task: &'static str,
    robot: &'static str,
    domain: &'static str,
    description: &'static str,
}

pub fn list(json: bool) -> Result<()> {
    let rows: Vec<TaskRow> = tasks::registry()
        .iter()
        .flat_map(|t| {
            t.robots.iter().map(move |r| TaskRow { task: t.name, robot: r.name(), domain: t.domain.name(), description: t.description })
        })
        .collect();
    if json {
        println!("{}", serde_json::to_string(&rows)?);
        return Ok(());
    }
    println!("{:<14} {:<7} {:<12} description", "task", "robot", "domain");
    for r in &rows {
        println!("{:<14} {:<7} {:<12} {}", r.task, r.robot, r.domain, r.description);
    }
    Ok(())
}

/// Which policy `envs check` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ActingPolicy {
    Expert,
    Random,
}

#[derive(Serialize)]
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

/// Runs `episodes` episodes of `policy` and measures success and speed.
/// `action_noise` adds Gaussian noise of that std (in units of each
/// dimension's half range) to every action before it is applied, as a
/// measure of how much exploration noise the task forgives.
pub fn check(task: &str, robot: RobotKind, episodes: usize, seed: u64, policy: ActingPolicy, noise: ExpertNoise, action_noise: f64, noise_dims: ActionSpace, json: bool) -> Result<CheckSummary> {
    if episodes == 0 {
        bail!("--episodes: expected at least 1 episode, got 0");
    }
    if !(action_noise.is_finite() && action_noise >= 0.0) {
        bail!("--action-noise: expected a non-negative number, got {action_noise}");
    }
    let mut env = Env::new(task, robot)?;
    let (low, high) = env.robot().action_bounds();
    let bar = progress(episodes as u64, "episodes");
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
    emit(&summary, json, |s| {
        format!(
            "{} on {} ({:?} policy, action noise {} on {:?} dims, {} episodes, seed {}): success {:.1}%, sunk {} / launched {} / failed {} episodes ({} of them succeeded), mean length {:.1} steps, {:.0} env steps/s, {:.0} physics steps/s",
            s.task, s.robot, s.policy, s.action_noise, s.noise_dims, s.episodes, s.seed, 100.0 * s.success_rate, s.sunk_episodes, s.launched_episodes, s.failed_episodes, s.failed_then_succeeded, s.mean_length, s.env_steps_per_s, s.physics_steps_per_s
        )
    })?;
    Ok(summary)
}

/// Where a rollout starts.
pub enum Start<'a> {
    Seed(u64),
    InitFile(&'a Path),
}

/// Replays an action sequence (`.npy`, shape [T, action_dim]) and dumps
/// every step's robot state, object poses and success flag to `.npz`.
pub fn rollout(task: &str, robot: RobotKind, start: Start, actions: &Path, dump: &Path, json: bool) -> Result<()> {
    if dump.is_dir() {
        bail!("--dump {}: a folder; expected the path of an .npz file to write", dump.display());
    }
    let mut env = Env::new(task, robot)?;
    let (values, shape) = read_npy_f64(actions)?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!("{}: action value {} (row {}) is {}; expected finite numbers", actions.display(), i, i / shape.get(1).copied().unwrap_or(1).max(1), values[i]);
    }
    let dim = env.robot().action_dim();
    if shape.len() != 2 || shape[1] != dim {
        bail!("{}: expected actions of shape [T, {dim}] for {robot}, got {shape:?}", actions.display());
    }
    match start {
        Start::Seed(s) => {
            env.reset(s)?;
        }
        Start::InitFile(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            let init: Init = parse_yaml(&text, &p.display().to_string())?;
            let expected = env.task().sample_init(&mut ChaCha8Rng::seed_from_u64(0));
            for (name, xyz) in &init.positions {
                if let Some(v) = xyz.iter().find(|v| !v.is_finite()) {
                    bail!("{}: positions.{name}: {v} is not a position; expected finite metres [x, y, z]", p.display());
                }
                if !expected.positions.contains_key(name) {
                    let known: Vec<_> = expected.positions.keys().cloned().collect();
                    bail!("{}: positions.{name}: not a position of {task} (expected: {})", p.display(), known.join(", "));
                }
            }
            env.reset_to(&init).with_context(|| format!("{}", p.display()))?;
        }
    }
    let t = shape[0];
    let nq = env.world().model().ffi().nq as usize;
    let (mut qpos, mut proprio, mut ee, mut objects, mut success, mut subgoal, mut d_grip) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // Meta-World's 39-D state observation, for the tasks that have one.
    let mut state_obs: Vec<f64> = Vec::new();
    let mut record = |env: &Env| {
        let phase = env.phase();
        if let Some(s) = env.state_obs() {
            state_obs.extend(s);
        }
        qpos.extend_from_slice(env.world().data().qpos());
        proprio.extend(env.robot().proprio(env.world()));
        ee.extend(env.robot().ee_pose(env.world()).position.iter());
        for p in env.task().object_poses(env.world()) {
            objects.extend(p);
        }
        success.push(phase.success);
        subgoal.push(phase.subgoal);
        d_grip.push(phase.d_grip);
    };
    record(&env);
    for step in values.chunks(dim) {
        env.step(step)?;
        record(&env);
    }
    let nobj = env.task().object_bodies().len();
    let np = env.robot().proprio(env.world()).len();
    let mut npz = Npz::new();
    npz.f64("actions", &[t, dim], values.clone())
        .f64("qpos", &[t + 1, nq], qpos)
        .f64("proprio", &[t + 1, np], proprio)
        .f64("ee_pos", &[t + 1, 3], ee)
        .f64("object_poses", &[t + 1, nobj, 7], objects)
        .bool("success", &[t + 1], success.clone())
        .bool("subgoal", &[t + 1], subgoal)
        .f64("d_grip", &[t + 1], d_grip);
    if !state_obs.is_empty() {
        let width = state_obs.len() / (t + 1);
        npz.f64("state_obs", &[t + 1, width], state_obs);
    }
    npz.save(dump)?;
    #[derive(Serialize)]
    struct Out<'a> {
        task: &'a str,
        robot: &'a str,
        steps: usize,
        success: bool,
        dump: String,
    }
    let out = Out { task, robot: robot.name(), steps: t, success: *success.last().unwrap_or(&false), dump: dump.display().to_string() };
    emit(&out, json, |o| format!("replayed {} actions of {} on {}: success {}; states in {}", o.steps, o.task, o.robot, o.success, o.dump))
}

#[derive(Serialize)]
struct ModelSummary {
    file: String,
    bodies: usize,
    geoms: usize,
    joints: usize,
    actuators: usize,
    qpos: usize,
    cameras: Vec<String>,
    timestep: f64,
}

/// Loads any MJCF file and prints what it holds (a quick validity check).
pub fn inspect(path: &Path, json: bool) -> Result<()> {
    let world = crate::sim::World::from_file(path)?;
    let m = world.model().ffi();
    let cameras = (0..m.ncam as usize).map(|c| world.name_of(crate::sim::MjtObjBase::mjOBJ_CAMERA, c)).collect();
    let s = ModelSummary {
        file: path.display().to_string(),
        bodies: m.nbody as usize,
        geoms: m.ngeom as usize,
        joints: m.njnt as usize,
        actuators: m.nu as usize,
        qpos: m.nq as usize,
        cameras,
        timestep: world.timestep(),
    };
    emit(&s, json, |s| {
        format!(
            "{}: {} bodies, {} geoms, {} joints (nq {}), {} actuators, timestep {} s, cameras: {}",
            s.file, s.bodies, s.geoms, s.joints, s.qpos, s.actuators, s.timestep, s.cameras.join(", ")
        )
    })
}
