//! `genflow envs rollout`: an action sequence replayed from a seed or a
//! written initial condition, every step's state dumped for comparison with
//! a peer (Meta-World's own environment).

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;

use super::Env;
use crate::io::{parse_yaml, read_npy_f64, Npz};
use crate::robots::RobotKind;
use crate::tasks::Init;

/// What a replayed rollout did.
#[derive(Clone, Debug, Serialize)]
pub struct RolloutSummary {
    pub task: String,
    pub robot: &'static str,
    pub steps: usize,
    pub success: bool,
    pub dump: String,
}

/// Where a rollout starts.
pub enum Start<'a> {
    Seed(u64),
    InitFile(&'a Path),
}

/// Replays an action sequence (`.npy`, shape [T, action_dim]) and dumps
/// every step's robot state, object poses and success flag to `.npz`
/// (`genflow envs rollout`).
pub fn rollout(task: &str, robot: RobotKind, start: Start, actions: &Path, dump: &Path) -> Result<RolloutSummary> {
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
    Ok(RolloutSummary { task: task.to_string(), robot: robot.name(), steps: t, success: *success.last().unwrap_or(&false), dump: dump.display().to_string() })
}
