//! `genflow envs list | check | rollout`.

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;

use super::emit;
use crate::config::parse_yaml;
use crate::env::Env;
use crate::io::{read_npy_f64, Npz};
use crate::env::ActionSpace;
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

pub use crate::env::{ActingPolicy, CheckSummary};

/// `genflow envs check`.
#[allow(clippy::too_many_arguments)]
pub fn check(task: &str, robot: RobotKind, episodes: usize, seed: u64, policy: ActingPolicy, noise: ExpertNoise, action_noise: f64, noise_dims: ActionSpace, json: bool) -> Result<CheckSummary> {
    let summary = crate::env::check(task, robot, episodes, seed, policy, noise, action_noise, noise_dims, super::report_for(json))?;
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
