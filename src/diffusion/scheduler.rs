//! The noise schedule of DDPM (1000 steps, Stable Diffusion's
//! scaled-linear betas 0.00085..0.012), noising for training, what the
//! network predicts (epsilon, the paper's; or the clean sample, or v), and
//! deterministic DDIM sampling with classifier-free guidance.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// What the denoiser's output stands for. Every kind is turned into the
/// noise estimate before guidance and the DDIM step, so sampling is the same
/// code for all three.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The noise (DDPM's and Stable Diffusion 1.x's, the paper's).
    #[default]
    Epsilon,
    /// The clean latent x_0: an undertrained network falls back toward the
    /// conditional mean instead of leaving noise behind.
    Sample,
    /// v = sqrt(abar) eps - sqrt(1 - abar) x_0 (Salimans and Ho 2022; Stable Diffusion 2).
    V,
}

#[derive(Clone, Debug)]
pub struct Scheduler {
    /// Cumulative products of (1 - beta) for t = 0..steps.
    pub alphas_cumprod: Vec<f64>,
}

impl Scheduler {
    /// Scaled-linear betas: linear in sqrt(beta) from sqrt(start) to sqrt(end).
    pub fn scaled_linear(steps: usize, beta_start: f64, beta_end: f64) -> Self {
        let (a, b) = (beta_start.sqrt(), beta_end.sqrt());
        let mut acc = 1.0;
        let alphas_cumprod = (0..steps)
            .map(|i| {
                let s = a + (b - a) * i as f64 / (steps - 1).max(1) as f64;
                acc *= 1.0 - s * s;
                acc
            })
            .collect();
        Self { alphas_cumprod }
    }

    /// The paper's schedule.
    pub fn stable_diffusion() -> Self {
        Self::scaled_linear(1000, 0.00085, 0.012)
    }

    pub fn steps(&self) -> usize {
        self.alphas_cumprod.len()
    }

    /// x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps, per batch item (t per row).
    pub fn add_noise<const D: usize>(&self, x0: Tensor<D>, noise: Tensor<D>, t: &[usize]) -> Tensor<D> {
        let (a, s): (Vec<f32>, Vec<f32>) = t.iter().map(|&t| (self.alphas_cumprod[t].sqrt() as f32, (1.0 - self.alphas_cumprod[t]).sqrt() as f32)).unzip();
        x0 * per_item(&a, &noise) + noise.clone() * per_item(&s, &noise)
    }

    /// The `n` timesteps DDIM visits, from the noisiest down.
    pub fn ddim_timesteps(&self, n: usize) -> Vec<usize> {
        let n = n.clamp(1, self.steps());
        let stride = self.steps() / n;
        (0..n).rev().map(|i| i * stride + 1).map(|t| t.min(self.steps() - 1)).collect()
    }

    /// One deterministic DDIM step (eta = 0) from t to t_prev (None: to x_0).
    pub fn ddim_step<const D: usize>(&self, x_t: Tensor<D>, eps: Tensor<D>, t: usize, t_prev: Option<usize>) -> Tensor<D> {
        let a_t = self.alphas_cumprod[t];
        let a_prev = t_prev.map_or(1.0, |p| self.alphas_cumprod[p]);
        let x0 = (x_t - eps.clone().mul_scalar((1.0 - a_t).sqrt() as f32)).div_scalar(a_t.sqrt() as f32);
        x0.mul_scalar(a_prev.sqrt() as f32) + eps.mul_scalar((1.0 - a_prev).sqrt() as f32)
    }
}

impl Prediction {
    /// The training target for noise `noise` added to `x0` at per-item steps `t`.
    pub fn target<const D: usize>(self, scheduler: &Scheduler, x0: Tensor<D>, noise: Tensor<D>, t: &[usize]) -> Tensor<D> {
        match self {
            Prediction::Epsilon => noise,
            Prediction::Sample => x0,
            Prediction::V => {
                let (a, s): (Vec<f32>, Vec<f32>) = t.iter().map(|&t| (scheduler.alphas_cumprod[t].sqrt() as f32, (1.0 - scheduler.alphas_cumprod[t]).sqrt() as f32)).unzip();
                noise.clone() * per_item(&a, &noise) - x0 * per_item(&s, &noise)
            }
        }
    }

    /// The noise estimate from the network's output at one step `t` for every item.
    pub fn to_epsilon<const D: usize>(self, scheduler: &Scheduler, x_t: Tensor<D>, output: Tensor<D>, t: usize) -> Tensor<D> {
        let abar = scheduler.alphas_cumprod[t];
        let (a, s) = (abar.sqrt() as f32, (1.0 - abar).sqrt() as f32);
        match self {
            Prediction::Epsilon => output,
            Prediction::Sample => (x_t - output.mul_scalar(a)).div_scalar(s),
            Prediction::V => x_t.mul_scalar(s) + output.mul_scalar(a),
        }
    }

    /// The per-item loss weight of min-SNR-gamma (Hang et al. 2023) for this
    /// target: min(SNR, gamma) over the weight the plain MSE on this target
    /// already gives in x_0 terms (SNR for epsilon, 1 for x_0, SNR + 1 for v).
    pub fn min_snr_weight(self, abar: f64, gamma: f64) -> f64 {
        let snr = abar / (1.0 - abar).max(1e-12);
        let implied = match self {
            Prediction::Epsilon => snr,
            Prediction::Sample => 1.0,
            Prediction::V => snr + 1.0,
        };
        snr.min(gamma) / implied.max(1e-12)
    }
}

/// Classifier-free guidance: eps_uncond + scale * (eps_cond - eps_uncond).
pub fn guide<const D: usize>(eps_uncond: Tensor<D>, eps_cond: Tensor<D>, scale: f32) -> Tensor<D> {
    eps_uncond.clone() + (eps_cond - eps_uncond).mul_scalar(scale)
}

/// A [B, 1, 1, ...] tensor of per-item factors, broadcastable against `like`.
fn per_item<const D: usize>(values: &[f32], like: &Tensor<D>) -> Tensor<D> {
    let mut shape = [1usize; D];
    shape[0] = values.len();
    Tensor::<1>::from_data(burn::tensor::TensorData::new(values.to_vec(), [values.len()]), &like.device()).reshape(shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, TensorData};

    #[test]
    fn schedule_matches_stable_diffusion() {
        let s = Scheduler::stable_diffusion();
        assert_eq!(s.steps(), 1000);
        assert!((s.alphas_cumprod[0] - (1.0 - 0.00085)).abs() < 1e-12);
        // Stable Diffusion's final alpha-bar is about 0.0047.
        assert!((s.alphas_cumprod[999] - 0.0047).abs() < 3e-4, "{}", s.alphas_cumprod[999]);
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
        let ts = s.ddim_timesteps(25);
        assert_eq!(ts.len(), 25);
        assert_eq!(ts[0], 961);
        assert_eq!(*ts.last().unwrap(), 1);
    }

    /// With the true noise as the prediction, DDIM lands on x_0 exactly
    /// (up to float error), whatever the number of steps.
    #[test]
    fn ddim_with_an_oracle_recovers_the_data() {
        let (_seeded, device) = crate::nn::seeded_for_test(1);
        let s = Scheduler::stable_diffusion();
        let x0 = Tensor::<4>::random([2, 3, 4, 4], Distribution::Uniform(-1.0, 1.0), &device);
        let eps = Tensor::<4>::random([2, 3, 4, 4], Distribution::Normal(0.0, 1.0), &device);
        let ts = s.ddim_timesteps(10);
        let mut x = s.add_noise(x0.clone(), eps.clone(), &[ts[0], ts[0]]);
        for (i, &t) in ts.iter().enumerate() {
            x = s.ddim_step(x, eps.clone(), t, ts.get(i + 1).copied());
        }
        let err: f32 = (x - x0.clone()).abs().max().into_scalar();
        assert!(err < 1e-3, "DDIM with the true noise ends {err} from x_0");
        for p in [Prediction::Epsilon, Prediction::Sample, Prediction::V] {
            // A network that outputs its own target exactly gives back the true noise.
            let t = 400;
            let x_t = s.add_noise(x0.clone(), eps.clone(), &[t, t]);
            let out = p.target(&s, x0.clone(), eps.clone(), &[t, t]);
            let err: f32 = (p.to_epsilon(&s, x_t, out, t) - eps.clone()).abs().max().into_scalar();
            assert!(err < 1e-4, "{p:?}: {err}");
        }
        assert_eq!(
            guide(Tensor::<1>::from_data(TensorData::from([1.0f32]), &device), Tensor::<1>::from_data(TensorData::from([3.0f32]), &device), 2.0)
                .into_scalar::<f32>(),
            5.0
        );
    }
}
