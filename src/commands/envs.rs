//! `genflow envs list | check | rollout`.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::emit;
use crate::env::ActionSpace;
use crate::robots::RobotKind;
use crate::tasks::{self, ExpertNoise};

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

pub use crate::env::Start;

/// `genflow envs rollout`.
pub fn rollout(task: &str, robot: RobotKind, start: Start, actions: &Path, dump: &Path, json: bool) -> Result<()> {
    let out = crate::env::rollout(task, robot, start, actions, dump)?;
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
