//! The `rl` section of a config: DrQ-v2's hyperparameters (the paper's
//! Table 1 in `configs/paper.yaml`), the reward's constants, the policy's
//! observation and the flow the reward is shaped by.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

use crate::tracker::TrackerKind;

/// What the reward is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// The phase reward with the delta-flow term (GenFlowRL).
    Genflow,
    /// Success only (the paper's PSR baseline).
    Sparse,
    /// The phase reward without the flow term (an ablation).
    TaskDense,
}

impl RewardKind {
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Genflow => "genflow",
            RewardKind::Sparse => "sparse",
            RewardKind::TaskDense => "task-dense",
        }
    }
}

/// What the policy sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ObsKind {
    /// Robot state, keypoint centroid and delta-flow now, the generated
    /// centroid and delta-flow k steps ahead, the first frame's 3-D centroid.
    Flow,
    /// The tracked keypoints (N x 3: u, v, visible) and the robot state.
    Keypoints,
    /// Rendered frames through DrQ-v2's conv encoder.
    Pixels,
    /// The task's own state vector where it has one (Meta-World's 39-D), else the robot state and object poses; with the episode's progress.
    State,
}

impl ObsKind {
    pub fn name(self) -> &'static str {
        match self {
            ObsKind::Flow => "flow",
            ObsKind::Keypoints => "keypoints",
            ObsKind::Pixels => "pixels",
            ObsKind::State => "state",
        }
    }
}

/// Which action dimensions the policy drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// Every dimension of the robot's action (UR5: 6-D end-effector displacement + gripper).
    Full,
    /// Translation and gripper only; rotations held at zero (4-D, like Meta-World's).
    Position,
}

/// The constants of the phase reward (TASKS.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    pub alpha: f64,
    pub beta: f64,
    /// Sharpness of the reaching term 1 - tanh(tau * d_grip), 1/m.
    pub tau: f64,
    /// C of R_delta = 1 - clip(|T_R - T_G|^2 / C, 0, 1), with translations
    /// in image widths and rotations as dimensionless angles (see reward.rs).
    pub c: f64,
    /// Reward of a step in which the task is complete.
    pub success: f64,
}

/// The noise model on the generated flow (supplementary 5.1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Multiplier of the Gaussian random walk.
    pub gauss: f64,
    /// Multiplier of the Brownian bridge to a perturbed endpoint.
    pub drift: f64,
    /// Base deviation, pixels at 480 x 480 (scaled with the image size).
    pub base_px_480: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlConfig {
    pub task: String,
    pub robot: crate::robots::RobotKind,
    pub reward: RewardKind,
    pub obs: ObsKind,
    pub action_space: ActionSpace,
    /// Agent frames (environment steps) of training.
    pub frames: usize,
    pub action_repeat: usize,
    /// Longest episode in environment steps (the paper: at most 100).
    pub episode_steps: usize,
    /// Environment steps the generated flow spans: episode step s maps to
    /// flow frame s * (T - 1) / flow_horizon (clamped to the last frame).
    /// 0: the mean length of the flow model's training episodes of this
    /// task and robot (the expert's pace).
    pub flow_horizon: usize,
    /// The policy sees the generated flow this many agent steps ahead.
    pub lookahead: usize,
    /// Keypoints tracked and fed to the policy (32, 64 or 128).
    pub keypoints: usize,
    /// The flow model (a train-flow run); in `pipeline` it is the run just trained.
    pub flow_checkpoint: Option<PathBuf>,
    /// DDIM steps of the reward's flows (0: the flow model's own).
    pub ddim_steps: usize,
    /// Distinct initial conditions of training, each with its generated
    /// flow made once (0: a fresh seeded reset and flow every episode).
    pub train_starts: usize,
    pub tracker: TrackerKind,
    pub tracker_checkpoint: Option<PathBuf>,
    /// Image size of rendered frames for the flow model and the tracker.
    pub image_size: usize,
    /// Image size of the `pixels` observation (DrQ-v2: 84).
    pub pixels_size: usize,
    pub reward_params: RewardConfig,
    pub noise: NoiseConfig,
    // DrQ-v2
    pub discount: f64,
    pub nstep: usize,
    pub batch: usize,
    pub lr: f64,
    /// Soft update rate of the target critic.
    pub critic_tau: f64,
    /// Frames (environment steps) with uniform random actions and no updates.
    pub seed_frames: usize,
    /// Agent steps with uniform random actions (DrQ-v2's num_expl_steps).
    pub exploration_steps: usize,
    /// Linear exploration std schedule: from, to, over this many agent steps.
    pub std_from: f64,
    pub std_to: f64,
    pub std_steps: usize,
    pub std_clip: f64,
    /// One update every this many agent steps.
    pub update_every: usize,
    pub replay_capacity: usize,
    pub feature_dim: usize,
    pub hidden_dim: usize,
    /// Random shift of the pixel augmentation, pixels.
    pub shift_pad: usize,
    // Book-keeping
    pub eval_every: usize,
    pub eval_episodes: usize,
    pub checkpoint_every: usize,
}

impl RlConfig {
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("rl.frames", self.frames),
            ("rl.action_repeat", self.action_repeat),
            ("rl.episode_steps", self.episode_steps),
            ("rl.keypoints", self.keypoints),
            ("rl.nstep", self.nstep),
            ("rl.batch", self.batch),
            ("rl.update_every", self.update_every),
            ("rl.replay_capacity", self.replay_capacity),
            ("rl.feature_dim", self.feature_dim),
            ("rl.hidden_dim", self.hidden_dim),
            ("rl.eval_every", self.eval_every),
            ("rl.checkpoint_every", self.checkpoint_every),
            ("rl.image_size", self.image_size),
            ("rl.pixels_size", self.pixels_size),
        ];
        for (key, v) in positive {
            if v == 0 {
                bail!("{key}: expected at least 1, got 0");
            }
        }
        if crate::tasks::find(&self.task).is_none() {
            bail!("rl.task: unknown task '{}'", self.task);
        }
        if !(0.0..=1.0).contains(&self.discount) {
            bail!("rl.discount: expected a number in [0, 1], got {}", self.discount);
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            bail!("rl.lr: expected a positive learning rate, got {}", self.lr);
        }
        if !(0.0..=1.0).contains(&self.critic_tau) {
            bail!("rl.critic_tau: expected a number in [0, 1], got {}", self.critic_tau);
        }
        let r = &self.reward_params;
        if !(r.c > 0.0) {
            bail!("rl.reward_params.c: expected a positive number, got {}", r.c);
        }
        if !(self.noise.gauss >= 0.0 && self.noise.drift >= 0.0 && self.noise.base_px_480 >= 0.0) {
            bail!("rl.noise: gauss, drift and base_px_480 must be non-negative");
        }
        if self.batch > self.replay_capacity {
            bail!("rl.batch ({}) is larger than rl.replay_capacity ({})", self.batch, self.replay_capacity);
        }
        Ok(())
    }

    /// Agent steps per episode.
    pub fn agent_steps(&self) -> usize {
        self.episode_steps.div_ceil(self.action_repeat)
    }

    /// The exploration std at agent step `step`.
    pub fn stddev(&self, step: usize) -> f64 {
        let mix = (step as f64 / self.std_steps.max(1) as f64).clamp(0.0, 1.0);
        self.std_from + (self.std_to - self.std_from) * mix
    }
}
