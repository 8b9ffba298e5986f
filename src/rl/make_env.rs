//! The RL environment of a run's config: its flow model opened on a
//! device, the flow horizon measured from the model's dataset when the
//! config leaves it to it.

use anyhow::{Context, Result};
use burn::tensor::Device;
use std::path::Path;
use std::rc::Rc;

use super::config::RlConfig;
use super::flow_env::FlowEnv;
use crate::diffusion::FlowGenerator;
use crate::nn::{device, ComputeDevice};

/// The environment, flow model included, for a run's config.
pub fn make_env(cfg: &RlConfig, kind: ComputeDevice, seed: u64) -> Result<FlowEnv> {
    make_env_on(cfg, device(kind, seed)?)
}

/// `make_env` with the flow model on `dev` as it is (not reseeded).
pub fn make_env_on(cfg: &RlConfig, dev: Device) -> Result<FlowEnv> {
    let generator = match &cfg.flow_checkpoint {
        Some(dir) => {
            let mut g = FlowGenerator::open(dir, dev).with_context(|| format!("rl.flow_checkpoint {}", dir.display()))?;
            if cfg.ddim_steps > 0 {
                g.sampling.steps = cfg.ddim_steps;
            }
            Some(Rc::new(g))
        }
        None => None,
    };
    let mut cfg = cfg.clone();
    if cfg.flow_horizon == 0 {
        cfg.flow_horizon = expert_length(&cfg, generator.as_deref());
    }
    FlowEnv::new(&cfg, generator)
}

/// The mean length of the flow model's training episodes of this task and
/// robot (what its generated flows span); the task's step limit without them.
fn expert_length(cfg: &RlConfig, generator: Option<&FlowGenerator>) -> usize {
    let lengths: Vec<usize> = generator
        .and_then(|g| crate::data::Manifest::load(Path::new(&g.run.state.dataset)).ok())
        .map(|m| m.episodes.iter().filter(|e| e.task == cfg.task && e.robot == cfg.robot.name()).map(|e| e.length).collect())
        .unwrap_or_default();
    if lengths.is_empty() {
        return crate::tasks::find(&cfg.task).map(|t| t.max_steps).unwrap_or(cfg.episode_steps);
    }
    (lengths.iter().sum::<usize>() as f64 / lengths.len() as f64).round().max(1.0) as usize
}
