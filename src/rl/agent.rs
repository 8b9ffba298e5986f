//! The DrQ-v2 learner: a deterministic actor with scheduled exploration
//! noise (clipped in the targets and the actor loss), twin critics with a
//! soft-updated target, n-step targets y = r_n + gamma^n min(Q1', Q2'),
//! the encoder trained by the critic loss only, and random-shift
//! augmentation of pixel observations.

use anyhow::{bail, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::path::Path;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::networks::{Actor, Critic, Encoder};
use super::dense_learner::{batch_obs, module_params, with_module_params, DenseActor, DenseCritic, DenseLearner, UpdateNoise};
use super::obs_norm::ObsNorm;
use super::replay::{Batch, Obs};
use crate::nn::{load_module as load, load_optimizer, save_module as save, save_optimizer, with_stable_ids};

/// Sizes and rates of the learner.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentConfig {
    /// Length of a vector observation, or bytes of a pixel one.
    pub obs_dim: usize,
    /// (channels, size) of pixel observations; `None` for vectors.
    pub pixels: Option<(usize, usize)>,
    pub action_dim: usize,
    pub feature_dim: usize,
    pub hidden_dim: usize,
    pub lr: f64,
    pub critic_tau: f64,
    pub std_clip: f64,
    pub shift_pad: usize,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Who computes the updates (vector observations only; pixels always use burn).
    pub learner: LearnerKind,
}

/// How the learner's updates are computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LearnerKind {
    /// burn's autodiff graph on the configured device (GPU builds, pixels).
    Burn,
    /// Hand-written gradients on the CPU (`dense_learner.rs`): the same
    /// update in a fraction of the time at DrQ-v2's sizes.
    Dense,
}

impl LearnerKind {
    /// Dense on the CPU, burn on a GPU.
    pub fn for_device(kind: crate::nn::ComputeDevice) -> Self {
        match kind {
            crate::nn::ComputeDevice::Flex => LearnerKind::Dense,
            _ => LearnerKind::Burn,
        }
    }
}

/// The encoder (pixels only) and the critic, trained together by the critic loss.
#[derive(Module, Debug)]
pub struct QNet {
    pub encoder: Option<Encoder>,
    pub critic: Critic,
}

impl QNet {
    fn encode(&self, obs: Tensor<2>, pixels: Option<(usize, usize)>) -> Tensor<2> {
        match (&self.encoder, pixels) {
            (Some(e), Some((c, s))) => {
                let b = obs.dims()[0];
                e.forward(obs.reshape([b, c, s, s]))
            }
            _ => obs,
        }
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct UpdateMetrics {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q: f64,
    pub target_q: f64,
    pub batch_reward: f64,
}

pub struct Agent {
    pub cfg: AgentConfig,
    device: Device,
    pub qnet: QNet,
    pub actor: Actor,
    pub target: Critic,
    critic_opt: ModuleOptimizer,
    actor_opt: ModuleOptimizer,
    /// Frozen statistics that vector observations are normalised with
    /// before every network sees them (`rl.obs_norm`).
    obs_norm: Option<ObsNorm>,
    /// The weights and optimisers when the dense learner computes the
    /// updates; the burn modules above then only carry them to and from disk.
    dense: Option<DenseLearner>,
    /// The actor from before the update in flight, which acts while the
    /// dense learner is away on the update's thread (`begin_update`).
    acting: Option<DenseActor>,
}

/// An update that `Agent::begin_update` started and `finish_update` applies:
/// its batch, observations and noise are fixed when it starts, so where and
/// when it runs does not change what it computes.
pub struct PendingUpdate {
    work: PendingWork,
}

enum PendingWork {
    /// To run at `finish_update`, on the caller's thread.
    InTurn { batch: Batch, obs: Vec<f32>, next: Vec<f32>, noise: UpdateNoise },
    /// burn's learner, which draws its numbers as it runs: at
    /// `finish_update`, from a stream forked from the caller's at the start.
    Burn { batch: Batch, std: f64, rng: ChaCha8Rng },
    /// Running on its own thread with the dense learner.
    Running(JoinHandle<(DenseLearner, UpdateMetrics, Duration)>),
}

const ACTION_EPS: f64 = 1e-6;
/// Adam's state of the dense learner (both networks).
const DENSE_OPTIM_FILE: &str = "optim.safetensors";

/// The dense learner with the burn networks' weights.
fn dense_from(cfg: &AgentConfig, qnet: &QNet, actor: &Actor, target: &Critic) -> Result<DenseLearner> {
    let critic = DenseCritic::from_params(&module_params(qnet), "critic.", cfg)?;
    let target = DenseCritic::from_params(&module_params(target), "", cfg)?;
    let actor = DenseActor::from_params(&module_params(actor), cfg)?;
    Ok(DenseLearner::new(actor, critic, target, cfg))
}

/// The burn networks with the dense learner's weights (for the checkpoint files).
fn dense_to_modules(d: &DenseLearner, qnet: &QNet, actor: &Actor, target: &Critic) -> Result<(QNet, Actor, Critic)> {
    let critic = d.critic.named().into_iter().map(|(n, t)| (format!("critic.{n}"), t)).collect();
    let qnet = with_module_params(qnet.clone(), &critic)?;
    let actor = with_module_params(actor.clone(), &d.actor.named().into_iter().collect())?;
    let target = with_module_params(target.clone(), &d.target.named().into_iter().collect())?;
    Ok((qnet, actor, target))
}

/// The mean action of a dense learner's actor, with the observation
/// statistics it was trained with: what acting in an evaluation needs,
/// detached from the learner so that another thread can act with it.
#[derive(Clone, Debug)]
pub struct MeanPolicy {
    actor: DenseActor,
    obs_norm: Option<ObsNorm>,
}

impl MeanPolicy {
    /// `Agent::act(obs, 0.0, _)` of the agent it was taken from.
    pub fn act(&self, obs: &Obs) -> Vec<f32> {
        self.actor.act(&batch_obs(obs, self.obs_norm.as_ref()), 1)
    }
}

impl Agent {
    /// A fresh learner on `device` (an autodiff device is made from it).
    pub fn new(cfg: AgentConfig, device: &Device) -> Self {
        let device = device.clone().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let (encoder, repr) = match cfg.pixels {
            Some((c, s)) => (Some(Encoder::new(c, &mut rng, &device)), Encoder::repr_dim(s)),
            None => (None, cfg.obs_dim),
        };
        let critic = Critic::new(repr, cfg.action_dim, cfg.feature_dim, cfg.hidden_dim, &mut rng, &device);
        // A separate network set equal to the critic (a clone would share the
        // critic's lazily initialised parameters, and `no_grad` with them).
        let target = Critic::new(repr, cfg.action_dim, cfg.feature_dim, cfg.hidden_dim, &mut rng, &device).soft_update(&critic, 1.0).no_grad();
        let actor = Actor::new(repr, cfg.action_dim, cfg.feature_dim, cfg.hidden_dim, &mut rng, &device);
        let opt = || AdamConfig::new().init();
        // Ids from paths, so that a saved optimiser state finds its parameters in a new process.
        let qnet = with_stable_ids(QNet { encoder, critic }, "qnet");
        let (actor, target) = (with_stable_ids(actor, "actor"), with_stable_ids(target, "critic_target"));
        let dense = (cfg.pixels.is_none() && cfg.learner == LearnerKind::Dense).then(|| dense_from(&cfg, &qnet, &actor, &target).expect("the dense learner mirrors the burn networks"));
        Self { cfg, device, qnet, actor, target, critic_opt: opt(), actor_opt: opt(), obs_norm: None, dense, acting: None }
    }

    /// The vector observations of `obs`, normalised when the statistics are set.
    fn obs_values(&self, obs: &Obs) -> Vec<f32> {
        batch_obs(obs, self.obs_norm.as_ref())
    }

    fn obs_tensor(&self, obs: &Obs, rows: usize, augment: Option<&mut ChaCha8Rng>) -> Tensor<2> {
        let values: Vec<f32> = match (obs, augment, self.cfg.pixels) {
            (Obs::Pixels(p), Some(rng), Some((c, s))) => random_shift(p, rows, c, s, self.cfg.shift_pad, rng),
            (Obs::Pixels(p), _, _) => p.iter().map(|&v| v as f32).collect(),
            (Obs::Vector(v), _, _) => {
                let mut v = v.clone();
                if let Some(n) = &self.obs_norm {
                    n.apply(&mut v);
                }
                v
            }
        };
        Tensor::from_data(TensorData::new(values, [rows, self.cfg.obs_dim]), &self.device)
    }

    /// The action for one observation: the mean (`std` = 0), or the mean
    /// plus Gaussian noise of `std`, within [-1, 1].
    pub fn act(&self, obs: &Obs, std: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let mu: Vec<f32> = match (&self.acting, &self.dense) {
            (Some(a), _) => a.act(&self.obs_values(obs), 1),
            (None, Some(d)) => d.act(&self.obs_values(obs), 1),
            (None, None) => {
                let x = self.obs_tensor(obs, 1, None).detach();
                let repr = self.qnet.encode(x, self.cfg.pixels);
                self.actor.forward(repr).into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 actions")
            }
        };
        if std <= 0.0 {
            return mu;
        }
        let n = Normal::new(0.0, std).expect("a positive std");
        mu.into_iter().map(|m| (m as f64 + n.sample(rng)).clamp(-1.0, 1.0) as f32).collect()
    }

    /// The policy `act` follows with `std` = 0, detached from the learner;
    /// `None` for burn's learner (pixels, a GPU), whose networks stay on its device.
    pub fn mean_policy(&self) -> Option<MeanPolicy> {
        let actor = self.acting.as_ref().or(self.dense.as_ref().map(|d| &d.actor))?;
        Some(MeanPolicy { actor: actor.clone(), obs_norm: self.obs_norm.clone() })
    }

    /// Uniform random actions (seed frames and the exploration steps).
    pub fn random_action(&self, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..self.cfg.action_dim).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// mu + clip(N(0, std), -c, c), kept inside (-1, 1) with a straight-through clamp.
    fn sample_clipped(&self, mu: Tensor<2>, std: f64, rng: &mut ChaCha8Rng) -> Tensor<2> {
        let [b, a] = mu.dims();
        let n = Normal::new(0.0, std.max(1e-8)).expect("a positive std");
        let c = self.cfg.std_clip;
        let eps: Vec<f32> = (0..b * a).map(|_| n.sample(rng).clamp(-c, c) as f32).collect();
        let x = mu + Tensor::from_data(TensorData::new(eps, [b, a]), &self.device);
        let clamped = x.clone().clamp(-1.0 + ACTION_EPS, 1.0 - ACTION_EPS);
        x.clone() + (clamped - x).detach()
    }

    /// Starts the update `update(batch, std, rng)` would make. The dense
    /// learner draws its random numbers from `rng` now, as `update` does, and
    /// runs on a thread of its own with `background` (the actor from before
    /// it acts meanwhile), else at `finish_update`; either way
    /// `finish_update` gives the networks and metrics `update` called here
    /// would. burn's learner (pixels, a GPU) runs at `finish_update` on a
    /// stream forked from `rng` here, so its numbers are its own.
    pub fn begin_update(&mut self, batch: Batch, std: f64, rng: &mut ChaCha8Rng, background: bool) -> PendingUpdate {
        assert!(self.acting.is_none(), "one update in flight at a time");
        let Some(d) = self.dense.as_ref() else {
            let rng = ChaCha8Rng::seed_from_u64(rng.random());
            return PendingUpdate { work: PendingWork::Burn { batch, std, rng } };
        };
        let noise = d.draw_noise(batch.size, std, rng);
        let (obs, next) = (self.obs_values(&batch.obs), self.obs_values(&batch.next_obs));
        if !background {
            return PendingUpdate { work: PendingWork::InTurn { batch, obs, next, noise } };
        }
        let mut learner = self.dense.take().expect("dense");
        self.acting = Some(learner.actor.clone());
        let handle = std::thread::spawn(move || {
            let t = Instant::now();
            let m = learner.update_with(&batch, &obs, &next, &noise);
            (learner, m, t.elapsed())
        });
        PendingUpdate { work: PendingWork::Running(handle) }
    }

    /// Applies an update from `begin_update`; the metrics and how long the
    /// update itself took, on the thread it ran on.
    pub fn finish_update(&mut self, pending: PendingUpdate) -> (UpdateMetrics, Duration) {
        match pending.work {
            PendingWork::InTurn { batch, obs, next, noise } => {
                let t = Instant::now();
                let m = self.dense.as_mut().expect("the dense learner stays home for an update in turn").update_with(&batch, &obs, &next, &noise);
                (m, t.elapsed())
            }
            PendingWork::Burn { batch, std, mut rng } => {
                let t = Instant::now();
                let m = self.update(&batch, std, &mut rng);
                (m, t.elapsed())
            }
            PendingWork::Running(handle) => {
                let (learner, m, d) = handle.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
                self.dense = Some(learner);
                self.acting = None;
                (m, d)
            }
        }
    }

    /// One update of the critic (and encoder), the actor and the target.
    pub fn update(&mut self, batch: &Batch, std: f64, rng: &mut ChaCha8Rng) -> UpdateMetrics {
        assert!(self.acting.is_none(), "an update is in flight");
        if self.dense.is_some() {
            let (obs, next) = (self.obs_values(&batch.obs), self.obs_values(&batch.next_obs));
            return self.dense.as_mut().expect("dense").update(batch, &obs, &next, std, rng);
        }
        let (critic, repr) = self.update_critic(batch, std, rng);
        let actor_loss = self.update_actor(repr, std, rng);
        self.update_target();
        let batch_reward = batch.reward.iter().map(|&r| r as f64).sum::<f64>() / batch.size as f64;
        UpdateMetrics { actor_loss, batch_reward, ..critic }
    }

    /// The n-step TD target y = r_n + gamma^n min(Q1', Q2') of the target
    /// critic at a' = mu(s') + clipped noise, and min(Q1', Q2'), each [B, 1].
    fn td_target(&self, next_repr: Tensor<2>, reward: Tensor<2>, discount: Tensor<2>, std: f64, rng: &mut ChaCha8Rng) -> (Tensor<2>, Tensor<2>) {
        let next_mu = self.actor.forward(next_repr.clone()).detach();
        let next_action = self.sample_clipped(next_mu, std, rng).detach();
        let (t1, t2) = self.target.forward(next_repr, next_action);
        let target_v = t1.min_pair(t2).detach();
        ((reward + discount * target_v.clone()).detach(), target_v)
    }

    /// One Adam step of the critic (and encoder) on the TD error; the actor
    /// and the target stay as they are. Returns the losses and the batch's
    /// encoded observations (detached) for the actor step.
    fn update_critic(&mut self, batch: &Batch, std: f64, rng: &mut ChaCha8Rng) -> (UpdateMetrics, Tensor<2>) {
        let b = batch.size;
        let pixels = self.cfg.pixels;
        let obs = self.obs_tensor(&batch.obs, b, Some(rng));
        let next = self.obs_tensor(&batch.next_obs, b, Some(rng));
        let action = Tensor::<2>::from_data(TensorData::new(batch.action.clone(), [b, self.cfg.action_dim]), &self.device);
        let reward = Tensor::<2>::from_data(TensorData::new(batch.reward.clone(), [b, 1]), &self.device);
        let discount = Tensor::<2>::from_data(TensorData::new(batch.discount.clone(), [b, 1]), &self.device);
        let next_repr = self.qnet.encode(next, pixels).detach();
        let (y, target_v) = self.td_target(next_repr, reward, discount, std, rng);
        let repr = self.qnet.encode(obs, pixels);
        let (q1, q2) = self.qnet.critic.forward(repr.clone(), action);
        let critic_loss = (q1.clone() - y.clone()).square().mean() + (q2.clone() - y).square().mean();
        let metrics = UpdateMetrics { critic_loss: scalar(critic_loss.clone()), q: scalar(q1.mean()), target_q: scalar(target_v.mean()), ..Default::default() };
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.qnet);
        self.qnet = self.critic_opt.step(self.cfg.lr, self.qnet.clone(), grads);
        (metrics, repr.detach())
    }

    /// One Adam step of the actor: maximise min(Q1, Q2) of its own (noisy,
    /// clipped) action at `repr`; the critic and the encoder stay as they
    /// are. Returns the actor loss.
    fn update_actor(&mut self, repr: Tensor<2>, std: f64, rng: &mut ChaCha8Rng) -> f64 {
        let mu = self.actor.forward(repr.clone());
        let a = self.sample_clipped(mu, std, rng);
        let (q1, q2) = self.qnet.critic.forward(repr, a);
        let actor_loss = q1.min_pair(q2).mean().neg();
        let loss = scalar(actor_loss.clone());
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        self.actor = self.actor_opt.step(self.cfg.lr, self.actor.clone(), grads);
        loss
    }

    /// The target critic moved `critic_tau` of the way to the critic.
    fn update_target(&mut self) {
        self.target = self.target.clone().soft_update(&self.qnet.critic, self.cfg.critic_tau).no_grad();
    }

    /// The observation statistics, once set.
    pub fn obs_norm(&self) -> Option<&ObsNorm> {
        self.obs_norm.as_ref()
    }

    /// Normalises every later observation with `norm` (vector observations only).
    pub fn set_obs_norm(&mut self, norm: ObsNorm) -> Result<()> {
        if self.cfg.pixels.is_some() || norm.dim() != self.cfg.obs_dim {
            bail!("observation statistics of {} numbers for a policy that sees {} ({})", norm.dim(), self.cfg.obs_dim, if self.cfg.pixels.is_some() { "pixels" } else { "a vector" });
        }
        self.obs_norm = Some(norm);
        Ok(())
    }

    /// Writes the networks (SafeTensors, each atomically) and the
    /// observation statistics, where set, to `dir`.
    pub fn save(&self, dir: &Path) -> Result<()> {
        assert!(self.acting.is_none(), "an update is in flight");
        if let Some(n) = &self.obs_norm {
            n.save(dir)?;
        }
        if let Some(d) = &self.dense {
            let (qnet, actor, target) = dense_to_modules(d, &self.qnet, &self.actor, &self.target)?;
            save(&qnet.valid(), &dir.join("critic.safetensors"))?;
            save(&actor.valid(), &dir.join("actor.safetensors"))?;
            return save(&target.valid(), &dir.join("critic_target.safetensors"));
        }
        save(&self.qnet.clone().valid(), &dir.join("critic.safetensors"))?;
        save(&self.actor.clone().valid(), &dir.join("actor.safetensors"))?;
        save(&self.target.clone().valid(), &dir.join("critic_target.safetensors"))
    }

    /// Writes Adam's moments of the critic (with the encoder) and the actor
    /// to `dir`, for `load_optimizers` to continue from.
    pub fn save_optimizers(&self, dir: &Path) -> Result<()> {
        assert!(self.acting.is_none(), "an update is in flight");
        if let Some(d) = &self.dense {
            return d.save_optimizers(&dir.join(DENSE_OPTIM_FILE));
        }
        save_optimizer(&self.critic_opt, &dir.join("critic_optim.bpk"))?;
        save_optimizer(&self.actor_opt, &dir.join("actor_optim.bpk"))
    }

    /// Reads the moments `save_optimizers` wrote (a resumed run's next
    /// update is then the one an uninterrupted run makes).
    pub fn load_optimizers(&mut self, dir: &Path) -> Result<()> {
        if let Some(d) = &mut self.dense {
            let path = dir.join(DENSE_OPTIM_FILE);
            if !path.is_file() && dir.join("critic_optim.bpk").is_file() {
                bail!("{}: the run was trained with burn's learner (a GPU build); resume it with the same --device", dir.display());
            }
            return d.load_optimizers(&path);
        }
        self.critic_opt = load_optimizer(self.critic_opt.clone(), &dir.join("critic_optim.bpk"))?;
        self.actor_opt = load_optimizer(self.actor_opt.clone(), &dir.join("actor_optim.bpk"))?;
        Ok(())
    }

    /// Reads the networks written by `save` (the optimisers stay as they are).
    pub fn load(&mut self, dir: &Path) -> Result<()> {
        load(&mut self.qnet, &dir.join("critic.safetensors"))?;
        load(&mut self.actor, &dir.join("actor.safetensors"))?;
        load(&mut self.target, &dir.join("critic_target.safetensors"))?;
        self.target = self.target.clone().no_grad();
        if self.cfg.pixels.is_none() {
            self.obs_norm = ObsNorm::load(dir, self.cfg.obs_dim)?;
        }
        if let Some(d) = &mut self.dense {
            let fresh = dense_from(&self.cfg, &self.qnet, &self.actor, &self.target)?;
            (d.actor, d.critic, d.target) = (fresh.actor, fresh.critic, fresh.target);
        }
        Ok(())
    }

    /// Whether every weight is finite (a NaN guard for checkpoints).
    pub fn is_finite(&self) -> bool {
        assert!(self.acting.is_none(), "an update is in flight");
        if let Some(d) = &self.dense {
            return d.is_finite();
        }
        let m = self.actor.clone().valid();
        let q = self.qnet.clone().valid();
        finite(&m) && finite(&q)
    }
}

fn finite<M: ModuleSnapshot>(m: &M) -> bool {
    m.collect(None, None, false).into_iter().all(|t| match t.into_parts() {
        Ok((_, burn::tensor::DType::F32, _, _, bytes)) => f32_values(&bytes).all(f32::is_finite),
        Ok(_) => true,
        Err(_) => false,
    })
}

/// The little-endian f32 values of a tensor snapshot's bytes.
fn f32_values(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}



/// DrQ-v2's augmentation: pad each image by `pad` pixels (edge
/// replicated), then crop it back at a random integer offset.
pub fn random_shift(pixels: &[u8], batch: usize, channels: usize, size: usize, pad: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let plane = size * size;
    let mut out = vec![0f32; batch * channels * plane];
    for i in 0..batch {
        let dx = rng.random_range(0..=2 * pad) as isize - pad as isize;
        let dy = rng.random_range(0..=2 * pad) as isize - pad as isize;
        for c in 0..channels {
            let src = &pixels[(i * channels + c) * plane..(i * channels + c + 1) * plane];
            let dst = &mut out[(i * channels + c) * plane..(i * channels + c + 1) * plane];
            for y in 0..size {
                let sy = (y as isize + dy).clamp(0, size as isize - 1) as usize;
                for x in 0..size {
                    let sx = (x as isize + dx).clamp(0, size as isize - 1) as usize;
                    dst[y * size + x] = src[sy * size + sx] as f32;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{device, ComputeDevice};
    use rand::SeedableRng;

    /// Every weight of a module, in the snapshot's order.
    fn weights<M: ModuleSnapshot>(m: &M) -> Vec<f32> {
        let mut out = Vec::new();
        for t in m.collect(None, None, false) {
            let (_, _, _, _, bytes) = t.into_parts().expect("a tensor snapshot");
            out.extend(f32_values(&bytes));
        }
        out
    }

    fn agent(seed: u64) -> Agent {
        let cfg = AgentConfig { obs_dim: 3, pixels: None, action_dim: 2, feature_dim: 4, hidden_dim: 8, lr: 1e-2, critic_tau: 0.01, std_clip: 0.3, shift_pad: 0, seed, learner: LearnerKind::Burn };
        Agent::new(cfg, &device(ComputeDevice::Flex, seed).unwrap())
    }

    /// Two transitions: the first bootstraps after 3 steps, the second ends its episode.
    fn batch() -> Batch {
        Batch {
            obs: Obs::Vector(vec![0.1, -0.2, 0.3, 0.5, 0.0, -0.4]),
            action: vec![0.2, -0.7, -0.1, 0.9],
            reward: vec![1.5, -0.5],
            discount: vec![0.99f32.powi(3), 0.0],
            next_obs: Obs::Vector(vec![0.2, 0.1, -0.3, -0.6, 0.4, 0.2]),
            size: 2,
        }
    }

    fn values(t: Tensor<2>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
    }

    #[test]
    fn the_td_target_bootstraps_the_smaller_target_q_at_the_next_action() {
        let a = agent(0);
        let b = batch();
        let t = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [2, 1]), &a.device);
        let next = a.obs_tensor(&b.next_obs, 2, None);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // With a vanishing std the next action is the actor's mean.
        let (y, v) = a.td_target(next.clone(), t(b.reward.clone()), t(b.discount.clone()), 1e-9, &mut rng);
        let (y, v) = (values(y), values(v));
        let mu = a.actor.forward(next.clone()).clamp(-1.0 + ACTION_EPS, 1.0 - ACTION_EPS);
        let (q1, q2) = a.target.forward(next, mu);
        let (q1, q2) = (values(q1), values(q2));
        for i in 0..2 {
            assert!((v[i] - q1[i].min(q2[i])).abs() < 1e-6, "item {i}: min(Q1', Q2') {} against {} and {}", v[i], q1[i], q2[i]);
            let expected = b.reward[i] + b.discount[i] * q1[i].min(q2[i]);
            assert!((y[i] - expected).abs() < 1e-5, "item {i}: y {} against {expected}", y[i]);
        }
        assert_eq!(y[1], -0.5, "an episode's end does not bootstrap");
        assert!(q1[0] != q2[0], "the twin critics differ, so the min matters");
    }

    #[test]
    fn the_soft_update_moves_the_target_tau_of_the_way() {
        let (a, b) = (agent(1), agent(2));
        let (wt, wo) = (weights(&a.target), weights(&b.qnet.critic));
        assert_eq!(wt.len(), wo.len());
        for tau in [0.0, 0.01, 0.25, 1.0] {
            let moved = weights(&a.target.clone().soft_update(&b.qnet.critic, tau));
            for ((m, t), o) in moved.iter().zip(&wt).zip(&wo) {
                let expected = (1.0 - tau as f32) * t + tau as f32 * o;
                assert!((m - expected).abs() < 1e-6, "tau {tau}: {m} against {expected}");
            }
        }
        // A fresh agent's target starts equal to its critic.
        assert_eq!(weights(&a.target), weights(&a.qnet.critic));
    }

    #[test]
    fn the_critic_step_leaves_the_actor_and_the_actor_step_the_critic() {
        let mut a = agent(4);
        let b = batch();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (actor0, critic0, target0) = (weights(&a.actor), weights(&a.qnet), weights(&a.target));
        let (m, repr) = a.update_critic(&b, 0.2, &mut rng);
        assert!(m.critic_loss.is_finite());
        assert_eq!(weights(&a.actor), actor0, "the critic step changed the actor");
        assert_eq!(weights(&a.target), target0, "the critic step changed the target");
        let critic1 = weights(&a.qnet);
        assert_ne!(critic1, critic0, "the critic step changed nothing");
        a.update_actor(repr, 0.2, &mut rng);
        assert_eq!(weights(&a.qnet), critic1, "the actor step changed the critic");
        assert_ne!(weights(&a.actor), actor0, "the actor step changed nothing");
        a.update_target();
        let t = weights(&a.target);
        let expected: Vec<f32> = target0.iter().zip(&critic1).map(|(t, c)| 0.99 * t + 0.01 * c).collect();
        assert!(t.iter().zip(&expected).all(|(x, y)| (x - y).abs() < 1e-6), "the target moves 1% toward the critic");
    }

    #[test]
    fn target_and_actor_noise_is_clipped_and_actions_stay_inside() {
        let a = agent(6);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mu = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 0.95, -0.5, 0.2].repeat(64), [128, 2]), &a.device);
        let x = values(a.sample_clipped(mu.clone(), 10.0, &mut rng));
        let m = values(mu);
        assert!(x.iter().zip(&m).all(|(x, m)| (x - m).abs() <= 0.3 + 1e-6), "noise beyond the clip of 0.3");
        assert!(x.iter().all(|v| v.abs() < 1.0), "actions leave (-1, 1)");
        assert!(x.iter().zip(&m).any(|(x, m)| (x - m).abs() > 0.29), "a std of 10 reaches the clip");
        // Acting: the mean without noise, inside [-1, 1] with it.
        let obs = Obs::Vector(vec![0.3, -0.1, 0.2]);
        assert_eq!(a.act(&obs, 0.0, &mut rng), a.act(&obs, 0.0, &mut rng));
        assert!(a.act(&obs, 5.0, &mut rng).iter().all(|v| v.abs() <= 1.0));
    }

    fn agent_with(seed: u64, learner: LearnerKind, hidden: usize) -> Agent {
        let cfg = AgentConfig { obs_dim: 6, pixels: None, action_dim: 3, feature_dim: 5, hidden_dim: hidden, lr: 1e-3, critic_tau: 0.05, std_clip: 0.3, shift_pad: 0, seed, learner };
        Agent::new(cfg, &device(ComputeDevice::Flex, seed).unwrap())
    }

    /// An update begun on its own thread gives the networks `update` gives,
    /// the caller's stream goes on as after `update`, and until it is
    /// finished the actor from before it acts; in turn, the same. burn's
    /// learner runs it at the finish.
    #[test]
    fn a_pending_update_is_the_update_and_acts_with_the_actor_before_it() {
        let b = wide_batch(32, 5);
        let obs = Obs::Vector(vec![0.3, -0.1, 0.2, 0.0, 1.0, -0.5]);
        let mut plain = agent_with(2, LearnerKind::Dense, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let before = plain.act(&obs, 0.0, &mut rng);
        let m = plain.update(&b, 0.4, &mut rng);
        let after_plain: u64 = rng.random();
        for background in [true, false] {
            let mut a = agent_with(2, LearnerKind::Dense, 16);
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            a.act(&obs, 0.0, &mut rng);
            let pending = a.begin_update(b.clone(), 0.4, &mut rng, background);
            assert_eq!(rng.random::<u64>(), after_plain, "the update's numbers were drawn at its start");
            assert_eq!(a.act(&obs, 0.0, &mut rng), before, "the actor from before the update acts (background {background})");
            let (m2, _) = a.finish_update(pending);
            assert_eq!((m2.critic_loss, m2.actor_loss), (m.critic_loss, m.actor_loss));
            assert_eq!(a.dense.as_ref().unwrap(), plain.dense.as_ref().unwrap(), "the same networks and moments (background {background})");
            assert_ne!(a.act(&obs, 0.0, &mut rng), before, "the updated actor acts after the finish");
        }
        let mut burn = agent_with(2, LearnerKind::Burn, 16);
        let w0 = weights(&burn.actor.clone().valid());
        let pending = burn.begin_update(b.clone(), 0.4, &mut rng, true);
        assert_eq!(weights(&burn.actor.clone().valid()), w0, "burn's update waits for the finish");
        let (m3, _) = burn.finish_update(pending);
        assert!(m3.critic_loss.is_finite() && weights(&burn.actor.clone().valid()) != w0);
    }

    /// A batch of `n` transitions with varied observations, actions and ends.
    fn wide_batch(n: usize, salt: u64) -> Batch {
        let mut rng = ChaCha8Rng::seed_from_u64(salt);
        let mut draw = |k: usize, lo: f32, hi: f32| -> Vec<f32> { (0..k).map(|_| rng.random_range(lo..hi)).collect() };
        Batch {
            obs: Obs::Vector(draw(n * 6, -2.0, 2.0)),
            action: draw(n * 3, -1.0, 1.0),
            reward: draw(n, -1.0, 2.0),
            discount: (0..n).map(|i| if i % 5 == 0 { 0.0 } else { 0.99f32.powi(3) }).collect(),
            next_obs: Obs::Vector(draw(n * 6, -2.0, 2.0)),
            size: n,
        }
    }

    /// The networks as the checkpoint files hold them, by file.
    fn saved(a: &Agent, dir: &Path) -> Vec<Vec<f32>> {
        std::fs::create_dir_all(dir).unwrap();
        a.save(dir).unwrap();
        ["critic.safetensors", "actor.safetensors", "critic_target.safetensors"].iter().map(|f| {
            let bytes = std::fs::read(dir.join(f)).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
            names.sort();
            names.iter().flat_map(|n| f32_values(st.tensor(n).unwrap().data()).collect::<Vec<_>>()).collect()
        }).collect()
    }

    /// The dense learner is burn's learner computed by hand: from the same
    /// seed, twenty updates on the same batches and draws give the same
    /// networks (to float rounding), the same losses, and checkpoint files
    /// that either learner reads.
    #[test]
    fn the_dense_learner_makes_burns_updates() {
        let dir = tempfile_dir("dense-vs-burn");
        let (mut burn, mut dense) = (agent_with(11, LearnerKind::Burn, 32), agent_with(11, LearnerKind::Dense, 32));
        assert!(dense.dense.is_some() && burn.dense.is_none());
        assert_eq!(saved(&burn, &dir.join("b0")), saved(&dense, &dir.join("d0")), "the initial weights differ");
        let (mut rb, mut rd) = (ChaCha8Rng::seed_from_u64(12), ChaCha8Rng::seed_from_u64(12));
        for k in 0..20 {
            let batch = wide_batch(64, 100 + k);
            let (mb, md) = (burn.update(&batch, 0.3, &mut rb), dense.update(&batch, 0.3, &mut rd));
            for (what, x, y) in [("critic loss", mb.critic_loss, md.critic_loss), ("actor loss", mb.actor_loss, md.actor_loss), ("Q", mb.q, md.q), ("target Q", mb.target_q, md.target_q)] {
                assert!((x - y).abs() <= 1e-5 * (1.0 + x.abs()), "update {k}: {what} {x} (burn) against {y} (dense)");
            }
        }
        let (b, d) = (saved(&burn, &dir.join("b")), saved(&dense, &dir.join("d")));
        for (file, (wb, wd)) in ["critic", "actor", "critic_target"].iter().zip(b.iter().zip(&d)) {
            let worst = wb.iter().zip(wd).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
            // Measured: 3e-8 (float rounding); a gradient 5% too large gives 1.2e-4.
            assert!(worst < 1e-6, "{file}: weights differ by up to {worst} after 20 updates");
        }
        // The dense learner moved: the comparison is not of two untouched networks.
        assert_ne!(saved(&dense, &dir.join("d1"))[1], saved(&agent_with(11, LearnerKind::Dense, 32), &dir.join("d2"))[1]);
        // burn's learner reads the dense learner's files and acts the same.
        let mut back = agent_with(99, LearnerKind::Burn, 32);
        back.load(&dir.join("d")).unwrap();
        let obs = Obs::Vector(vec![0.3, -0.1, 0.2, 1.0, -1.5, 0.0]);
        let (x, y) = (back.act(&obs, 0.0, &mut rb), dense.act(&obs, 0.0, &mut rd));
        assert!(x.iter().zip(&y).all(|(x, y)| (x - y).abs() < 1e-5), "{x:?} against {y:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A dense learner saved and read back (networks and Adam's moments)
    /// makes the next updates of one that never stopped, bit for bit.
    #[test]
    fn a_dense_learner_resumes_exactly() {
        let dir = tempfile_dir("dense-resume");
        let mut a = agent_with(21, LearnerKind::Dense, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        for k in 0..5 {
            a.update(&wide_batch(32, k), 0.2, &mut rng);
        }
        a.save(&dir).unwrap();
        a.save_optimizers(&dir).unwrap();
        let mut b = agent_with(21, LearnerKind::Dense, 16);
        b.load(&dir).unwrap();
        b.load_optimizers(&dir).unwrap();
        let mut rng_b = rng.clone();
        for k in 5..8 {
            let batch = wide_batch(32, k);
            assert_eq!(a.update(&batch, 0.2, &mut rng), b.update(&batch, 0.2, &mut rng_b), "update {k}");
        }
        assert_eq!(a.dense, b.dense, "the resumed learner drifted");
        // Saving twice gives the same bytes.
        b.save_optimizers(&dir).unwrap();
        let first = std::fs::read(dir.join(DENSE_OPTIM_FILE)).unwrap();
        b.save_optimizers(&dir).unwrap();
        assert!(first == std::fs::read(dir.join(DENSE_OPTIM_FILE)).unwrap(), "two saves of one state differ");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn tempfile_dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("genflow-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn random_shift_moves_whole_images_by_at_most_pad() {
        let size = 8;
        let img: Vec<u8> = (0..size * size).map(|i| i as u8).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let out = random_shift(&img, 1, 1, size, 2, &mut rng);
            // Find the shift from the centre pixel, then check every pixel follows it.
            let c = out[4 * size + 4] as usize;
            let (sy, sx) = (c / size, c % size);
            let (dy, dx) = (sy as isize - 4, sx as isize - 4);
            assert!(dy.abs() <= 2 && dx.abs() <= 2);
            for y in 0..size {
                for x in 0..size {
                    let ey = (y as isize + dy).clamp(0, 7) as usize;
                    let ex = (x as isize + dx).clamp(0, 7) as usize;
                    assert_eq!(out[y * size + x] as usize, ey * size + ex);
                }
            }
        }
    }
}

#[cfg(test)]
mod send_check {
    #[test]
    fn the_agent_can_update_on_another_thread() {
        fn send<T: Send>() {}
        send::<super::Agent>();
        send::<super::Batch>();
    }
}
