//! The DrQ-v2 learner: a deterministic actor with scheduled exploration
//! noise (clipped in the targets and the actor loss), twin critics with a
//! soft-updated target, n-step targets y = r_n + gamma^n min(Q1', Q2'),
//! the encoder trained by the critic loss only, and random-shift
//! augmentation of pixel observations.

use anyhow::Result;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::path::Path;

use super::networks::{Actor, Critic, Encoder};
use super::replay::{Batch, Obs};
use crate::nn::{load_module as load, save_module as save};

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
}

const ACTION_EPS: f64 = 1e-6;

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
        Self { cfg, device, qnet: QNet { encoder, critic }, actor, target, critic_opt: opt(), actor_opt: opt() }
    }

    fn obs_tensor(&self, obs: &Obs, rows: usize, augment: Option<&mut ChaCha8Rng>) -> Tensor<2> {
        let values: Vec<f32> = match (obs, augment, self.cfg.pixels) {
            (Obs::Pixels(p), Some(rng), Some((c, s))) => random_shift(p, rows, c, s, self.cfg.shift_pad, rng),
            (Obs::Pixels(p), _, _) => p.iter().map(|&v| v as f32).collect(),
            (Obs::Vector(v), _, _) => v.clone(),
        };
        Tensor::from_data(TensorData::new(values, [rows, self.cfg.obs_dim]), &self.device)
    }

    /// The action for one observation: the mean (`std` = 0), or the mean
    /// plus Gaussian noise of `std`, within [-1, 1].
    pub fn act(&self, obs: &Obs, std: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
        let x = self.obs_tensor(obs, 1, None).detach();
        let repr = self.qnet.encode(x, self.cfg.pixels);
        let mu: Vec<f32> = self.actor.forward(repr).into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 actions");
        if std <= 0.0 {
            return mu;
        }
        let n = Normal::new(0.0, std).expect("a positive std");
        mu.into_iter().map(|m| (m as f64 + n.sample(rng)).clamp(-1.0, 1.0) as f32).collect()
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

    /// One update of the critic (and encoder), the actor and the target.
    pub fn update(&mut self, batch: &Batch, std: f64, rng: &mut ChaCha8Rng) -> UpdateMetrics {
        let b = batch.size;
        let pixels = self.cfg.pixels;
        let obs = self.obs_tensor(&batch.obs, b, Some(rng));
        let next = self.obs_tensor(&batch.next_obs, b, Some(rng));
        let action = Tensor::<2>::from_data(TensorData::new(batch.action.clone(), [b, self.cfg.action_dim]), &self.device);
        let reward = Tensor::<2>::from_data(TensorData::new(batch.reward.clone(), [b, 1]), &self.device);
        let discount = Tensor::<2>::from_data(TensorData::new(batch.discount.clone(), [b, 1]), &self.device);

        // Critic: y = r_n + gamma^n * min(Q1', Q2') at a' = mu(s') + clipped noise.
        let next_repr = self.qnet.encode(next, pixels).detach();
        let next_mu = self.actor.forward(next_repr.clone()).detach();
        let next_action = self.sample_clipped(next_mu, std, rng).detach();
        let (t1, t2) = self.target.forward(next_repr, next_action);
        let target_v = t1.min_pair(t2).detach();
        let y = (reward + discount * target_v.clone()).detach();
        let repr = self.qnet.encode(obs, pixels);
        let (q1, q2) = self.qnet.critic.forward(repr.clone(), action);
        let critic_loss = (q1.clone() - y.clone()).square().mean() + (q2.clone() - y).square().mean();
        let m_q = scalar(q1.clone().mean());
        let m_critic = scalar(critic_loss.clone());
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.qnet);
        self.qnet = self.critic_opt.step(self.cfg.lr, self.qnet.clone(), grads);

        // Actor: maximise min(Q1, Q2) of its own (noisy, clipped) action; the encoder is detached.
        let repr = repr.detach();
        let mu = self.actor.forward(repr.clone());
        let a = self.sample_clipped(mu, std, rng);
        let (q1, q2) = self.qnet.critic.forward(repr, a);
        let actor_loss = q1.min_pair(q2).mean().neg();
        let m_actor = scalar(actor_loss.clone());
        let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
        self.actor = self.actor_opt.step(self.cfg.lr, self.actor.clone(), grads);

        self.target = self.target.clone().soft_update(&self.qnet.critic, self.cfg.critic_tau).no_grad();
        let batch_reward = batch.reward.iter().map(|&r| r as f64).sum::<f64>() / b as f64;
        UpdateMetrics { critic_loss: m_critic, actor_loss: m_actor, q: m_q, target_q: scalar(target_v.mean()), batch_reward }
    }

    /// Writes the networks to `dir` (SafeTensors, each atomically).
    pub fn save(&self, dir: &Path) -> Result<()> {
        save(&self.qnet.clone().valid(), &dir.join("critic.safetensors"))?;
        save(&self.actor.clone().valid(), &dir.join("actor.safetensors"))?;
        save(&self.target.clone().valid(), &dir.join("critic_target.safetensors"))
    }

    /// Reads the networks written by `save` (Adam's moments start afresh).
    pub fn load(&mut self, dir: &Path) -> Result<()> {
        load(&mut self.qnet, &dir.join("critic.safetensors"))?;
        load(&mut self.actor, &dir.join("actor.safetensors"))?;
        load(&mut self.target, &dir.join("critic_target.safetensors"))?;
        self.target = self.target.clone().no_grad();
        Ok(())
    }

    /// Whether every weight is finite (a NaN guard for checkpoints).
    pub fn is_finite(&self) -> bool {
        let m = self.actor.clone().valid();
        let q = self.qnet.clone().valid();
        finite(&m) && finite(&q)
    }
}

fn finite<M: ModuleSnapshot>(m: &M) -> bool {
    m.collect(None, None, false).into_iter().all(|t| match t.into_parts() {
        Ok((_, burn::tensor::DType::F32, _, _, bytes)) => bytes.chunks_exact(4).all(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite()),
        Ok(_) => true,
        Err(_) => false,
    })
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
    use rand::SeedableRng;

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
