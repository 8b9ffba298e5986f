//! The noise schedule of DDPM with epsilon prediction (1000 steps,
//! Stable Diffusion's scaled-linear betas 0.00085..0.012), noising for
//! training, and deterministic DDIM sampling with classifier-free guidance.

use burn::tensor::Tensor;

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
        let err: f32 = (x - x0).abs().max().into_scalar();
        assert!(err < 1e-3, "DDIM with the true noise ends {err} from x_0");
        assert_eq!(
            guide(Tensor::<1>::from_data(TensorData::from([1.0f32]), &device), Tensor::<1>::from_data(TensorData::from([3.0f32]), &device), 2.0)
                .into_scalar::<f32>(),
            5.0
        );
    }
}
