//! DrQ-v2's networks (Yarats et al. 2021): the conv encoder of pixel
//! observations, the deterministic actor and the twin critic, each with a
//! Linear -> LayerNorm -> Tanh trunk; orthogonal weights, zero biases.
//! Vector observations (flow, keypoints, state) skip the encoder. The
//! same seed gives the same initial weights.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::DMatrix;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A (semi-)orthogonal matrix of `rows` x `cols` times `gain`, from the QR
/// decomposition of a Gaussian matrix (nalgebra's; burn's QR is slow for the
/// encoder-sized trunk), with the signs fixed by R's diagonal.
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let (r, c) = if rows >= cols { (rows, cols) } else { (cols, rows) };
    let normal = Normal::new(0.0, 1.0).expect("unit normal");
    let a = DMatrix::<f64>::from_fn(r, c, |_, _| normal.sample(rng));
    let qr = a.qr();
    let (mut q, rr) = (qr.q(), qr.r());
    for j in 0..c {
        if rr[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let q = if rows >= cols { q } else { q.transpose() };
    (0..rows).flat_map(|i| (0..cols).map(move |j| (i, j))).map(|(i, j)| (q[(i, j)] * gain) as f32).collect()
}

fn param<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(values, shape), device))
}

/// A linear layer with orthogonal weight (gain `gain`) and zero bias.
pub fn ortho_linear(d_in: usize, d_out: usize, gain: f64, rng: &mut ChaCha8Rng, device: &Device) -> Linear {
    let mut l = LinearConfig::new(d_in, d_out).init(device);
    l.weight = param(orthogonal(d_in, d_out, gain, rng), [d_in, d_out], device);
    l.bias = Some(param(vec![0.0; d_out], [d_out], device));
    l
}

fn ortho_conv(c_in: usize, c_out: usize, stride: usize, rng: &mut ChaCha8Rng, device: &Device) -> Conv2d {
    let mut c = Conv2dConfig::new([c_in, c_out], [3, 3]).with_stride([stride, stride]).init(device);
    c.weight = param(orthogonal(c_out, c_in * 9, 2f64.sqrt(), rng), [c_out, c_in, 3, 3], device);
    c.bias = Some(param(vec![0.0; c_out], [c_out], device));
    c
}

/// conv(3x3, 32, stride 2), then three conv(3x3, 32), ReLU after each;
/// input bytes scaled to obs / 255 - 0.5.
#[derive(Module, Debug)]
pub struct Encoder {
    convs: Vec<Conv2d>,
}

impl Encoder {
    pub fn new(channels: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        let convs = vec![ortho_conv(channels, 32, 2, rng, device), ortho_conv(32, 32, 1, rng, device), ortho_conv(32, 32, 1, rng, device), ortho_conv(32, 32, 1, rng, device)];
        Self { convs }
    }

    /// Size of the flattened output for `size` x `size` inputs.
    pub fn repr_dim(size: usize) -> usize {
        let s = (size - 3) / 2 + 1 - 6;
        32 * s * s
    }

    /// [B, C, S, S] floats in 0..255 -> [B, repr_dim].
    pub fn forward(&self, obs: Tensor<4>) -> Tensor<2> {
        let mut h = obs.div_scalar(255.0).sub_scalar(0.5);
        for c in &self.convs {
            h = relu(c.forward(h));
        }
        h.flatten(1, 3)
    }
}

/// Linear -> LayerNorm -> Tanh.
#[derive(Module, Debug)]
pub struct Trunk {
    linear: Linear,
    norm: LayerNorm,
}

impl Trunk {
    fn new(d_in: usize, feature: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self { linear: ortho_linear(d_in, feature, 1.0, rng, device), norm: LayerNormConfig::new(feature).init(device) }
    }
    fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.norm.forward(self.linear.forward(x)).tanh()
    }
    fn lerp(self, online: &Trunk, tau: f64) -> Self {
        Self { linear: lerp_linear(self.linear, &online.linear, tau), norm: lerp_norm(self.norm, &online.norm, tau) }
    }
}

/// Linear -> ReLU -> Linear -> ReLU -> Linear.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    fn new(d_in: usize, hidden: usize, d_out: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self { layers: vec![ortho_linear(d_in, hidden, 1.0, rng, device), ortho_linear(hidden, hidden, 1.0, rng, device), ortho_linear(hidden, d_out, 1.0, rng, device)] }
    }
    fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }
    fn lerp(self, online: &Mlp, tau: f64) -> Self {
        Self { layers: self.layers.into_iter().zip(&online.layers).map(|(t, o)| lerp_linear(t, o, tau)).collect() }
    }
}

/// The deterministic actor: the mean action, tanh-squashed.
#[derive(Module, Debug)]
pub struct Actor {
    trunk: Trunk,
    policy: Mlp,
}

impl Actor {
    pub fn new(repr_dim: usize, action_dim: usize, feature: usize, hidden: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self { trunk: Trunk::new(repr_dim, feature, rng, device), policy: Mlp::new(feature, hidden, action_dim, rng, device) }
    }
    pub fn forward(&self, repr: Tensor<2>) -> Tensor<2> {
        self.policy.forward(self.trunk.forward(repr)).tanh()
    }
}

/// Twin Q-functions on a shared trunk.
#[derive(Module, Debug)]
pub struct Critic {
    trunk: Trunk,
    q1: Mlp,
    q2: Mlp,
}

impl Critic {
    pub fn new(repr_dim: usize, action_dim: usize, feature: usize, hidden: usize, rng: &mut ChaCha8Rng, device: &Device) -> Self {
        Self { trunk: Trunk::new(repr_dim, feature, rng, device), q1: Mlp::new(feature + action_dim, hidden, 1, rng, device), q2: Mlp::new(feature + action_dim, hidden, 1, rng, device) }
    }
    /// (Q1, Q2), each [B, 1].
    pub fn forward(&self, repr: Tensor<2>, action: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let h = Tensor::cat(vec![self.trunk.forward(repr), action], 1);
        (self.q1.forward(h.clone()), self.q2.forward(h))
    }
    /// This network moved a fraction `tau` of the way to `online` (the soft target update).
    pub fn soft_update(self, online: &Critic, tau: f64) -> Self {
        Self { trunk: self.trunk.lerp(&online.trunk, tau), q1: self.q1.lerp(&online.q1, tau), q2: self.q2.lerp(&online.q2, tau) }
    }
}

fn lerp_param<const D: usize>(t: Param<Tensor<D>>, o: &Param<Tensor<D>>, tau: f64) -> Param<Tensor<D>> {
    let online = o.val().detach();
    t.map(|x| x.mul_scalar(1.0 - tau).add(online.mul_scalar(tau)).detach())
}

fn lerp_linear(t: Linear, o: &Linear, tau: f64) -> Linear {
    Linear {
        weight: lerp_param(t.weight, &o.weight, tau),
        bias: match (t.bias, &o.bias) {
            (Some(b), Some(ob)) => Some(lerp_param(b, ob, tau)),
            (b, _) => b,
        },
    }
}

fn lerp_norm(mut t: LayerNorm, o: &LayerNorm, tau: f64) -> LayerNorm {
    t.gamma = lerp_param(t.gamma, &o.gamma, tau);
    t.beta = match (t.beta, &o.beta) {
        (Some(b), Some(ob)) => Some(lerp_param(b, ob, tau)),
        (b, _) => b,
    };
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_matrices_have_orthonormal_columns_or_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (r, c) in [(8, 3), (3, 8), (5, 5)] {
            let q = orthogonal(r, c, 1.0, &mut rng);
            let m = DMatrix::from_row_slice(r, c, &q.iter().map(|&v| v as f64).collect::<Vec<_>>());
            let g = if r >= c { m.transpose() * &m } else { &m * m.transpose() };
            let k = r.min(c);
            assert!((g - DMatrix::<f64>::identity(k, k)).abs().max() < 1e-5, "{r}x{c}");
        }
    }
}
