//! A trained policy read back from its run folder: its config, networks
//! and environment, for `eval` and for `collect --policy checkpoint`.

use anyhow::{bail, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

use super::agent::Agent;
use super::config::{NoiseConfig, ObsNormKind, PolicySelect, RlConfig};
use super::flow_env::FlowEnv;
use super::make_env::make_env;
use super::train::{agent_config, BestPolicy, RlState, RunConfig};
use crate::nn::ComputeDevice;

/// A trained policy, its config and its environment.
pub struct Policy {
    pub cfg: RunConfig,
    pub agent: Agent,
    pub env: FlowEnv,
    pub chosen: ChosenPolicy,
}

/// The config a train-rl run was trained with.
pub fn read_run_config(dir: &Path) -> Result<RunConfig> {
    crate::io::read_run_config(dir, "train-rl")
}

pub fn load_policy(dir: &Path, kind: ComputeDevice, noise: Option<NoiseConfig>) -> Result<Policy> {
    let mut cfg = read_run_config(dir)?;
    if let Some(n) = noise {
        cfg.rl.noise = n;
    }
    let env = make_env(&cfg.rl, kind, cfg.seed)?;
    let dev = crate::nn::device(kind, cfg.seed)?;
    let mut agent = Agent::new(agent_config(&cfg.rl, &env, cfg.seed, kind), &dev);
    let chosen = chosen_policy(dir, &cfg.rl)?;
    agent.load(&chosen.dir)?;
    // Networks trained past the seed frames learned on normalised observations.
    // (Networks kept before the normaliser froze were never updated: they need none.)
    if cfg.rl.obs_norm == ObsNormKind::SeedFrames && env.obs_spec().1.is_none() && agent.obs_norm().is_none() && chosen.best.as_ref().is_none_or(|b| b.normalised) {
        let frame = match &chosen.best {
            Some(b) => b.frame,
            None => std::fs::read_to_string(dir.join("state.json")).ok().and_then(|t| serde_json::from_str::<RlState>(&t).ok()).map(|s| s.frames).unwrap_or(0),
        };
        if frame > cfg.rl.seed_frames {
            bail!("{}: obs_norm.json is missing: the run normalises its observations (rl.obs_norm: seed-frames) and these networks were trained on normalised ones", chosen.dir.display());
        }
    }
    Ok(Policy { cfg, agent, env, chosen })
}

/// Which networks of a run `eval` uses, and why.
#[derive(Clone, Debug, Serialize)]
pub struct ChosenPolicy {
    pub dir: PathBuf,
    /// `last`, or `best` with the training evaluation that chose it.
    pub select: PolicySelect,
    pub best: Option<BestPolicy>,
}

/// The run's `best` networks when its config selects them (and they exist), else the last ones.
pub fn chosen_policy(dir: &Path, cfg: &RlConfig) -> Result<ChosenPolicy> {
    if cfg.select == PolicySelect::Best {
        if let Some(b) = BestPolicy::read(dir)? {
            return Ok(ChosenPolicy { dir: dir.join("best"), select: PolicySelect::Best, best: Some(b) });
        }
    }
    Ok(ChosenPolicy { dir: dir.to_path_buf(), select: PolicySelect::Last, best: None })
}

