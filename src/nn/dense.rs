//! Small dense layers with hand-written gradients, on row-major f32
//! buffers, for CPU training of MLPs too small for a tensor framework's
//! per-operation cost (DrQ-v2's networks on vector observations: a whole
//! update is about 40 matrix products of a few hundred rows, and burn's
//! graph, allocations and element-wise kernels took more time than the
//! products). The products go to the `gemm` crate, which burn's flex
//! backend also uses; everything else is one pass over the rows.
//!
//! Gradients accumulate (`+=`) into a value of the layer's own type, so a
//! network's gradient is a network of the same shape, and Adam's moments
//! are two more.

use gemm::Parallelism;
use rayon::prelude::*;

/// Products with at least this many multiply-adds run on rayon's threads
/// (about 128 x 256 x 256: below it the split costs more than it saves).
const PARALLEL_MACS: usize = 8_000_000;

/// out[m, n] (+)= op(a) op(b), with op(a) [m, k] and op(b) [k, n]; `a_t`
/// means `a` is stored [k, m], `b_t` that `b` is stored [n, k]. Each output
/// element is one dot product in a fixed order whatever the thread count
/// (gemm splits the output, not the sum), so results do not depend on it.
#[allow(clippy::too_many_arguments)]
pub fn matmul(out: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize, a_t: bool, b_t: bool, accumulate: bool) {
    assert_eq!(out.len(), m * n, "matmul output");
    assert_eq!(a.len(), m * k, "matmul lhs");
    assert_eq!(b.len(), k * n, "matmul rhs");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    let (a_rs, a_cs) = if a_t { (1, m as isize) } else { (k as isize, 1) };
    let (b_rs, b_cs) = if b_t { (1, k as isize) } else { (n as isize, 1) };
    // Inside a rayon task (the twin critics run side by side) the other thread is busy already.
    let par = if m * n * k >= PARALLEL_MACS && rayon::current_thread_index().is_none() { Parallelism::Rayon(0) } else { Parallelism::None };
    // SAFETY: the asserts above bound every index the strides reach.
    unsafe {
        gemm::gemm(m, n, k, out.as_mut_ptr(), 1, n as isize, accumulate, a.as_ptr(), a_cs, a_rs, b.as_ptr(), b_cs, b_rs, 1.0, 1.0, false, false, false, par);
    }
}

/// y = x W + b, W stored [d_in, d_out] (burn's `Linear` layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    pub d_in: usize,
    pub d_out: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Linear {
    pub fn zeros(d_in: usize, d_out: usize) -> Self {
        Self { d_in, d_out, weight: vec![0.0; d_in * d_out], bias: vec![0.0; d_out] }
    }

    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = Vec::with_capacity(rows * self.d_out);
        for _ in 0..rows {
            y.extend_from_slice(&self.bias);
        }
        matmul(&mut y, x, &self.weight, rows, self.d_in, self.d_out, false, false, true);
        y
    }

    /// Adds dL/dW and dL/db to `grad`; returns dL/dx when `want_dx`.
    pub fn backward(&self, x: &[f32], dy: &[f32], rows: usize, grad: &mut Linear, want_dx: bool) -> Option<Vec<f32>> {
        matmul(&mut grad.weight, x, dy, self.d_in, rows, self.d_out, true, false, true);
        for row in dy.chunks_exact(self.d_out) {
            for (g, d) in grad.bias.iter_mut().zip(row) {
                *g += d;
            }
        }
        want_dx.then(|| {
            let mut dx = vec![0.0; rows * self.d_in];
            matmul(&mut dx, dy, &self.weight, rows, self.d_out, self.d_in, false, true, false);
            dx
        })
    }

    pub fn tensors(&self) -> [&Vec<f32>; 2] {
        [&self.weight, &self.bias]
    }

    pub fn tensors_mut(&mut self) -> [&mut Vec<f32>; 2] {
        [&mut self.weight, &mut self.bias]
    }
}

/// Layer normalisation over the last dimension (biased variance, as burn's).
#[derive(Clone, Debug, PartialEq)]
pub struct LayerNorm {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub epsilon: f32,
}

/// What `LayerNorm::forward` keeps for the backward pass.
pub struct NormCache {
    /// (x - mean) / sqrt(var + eps), [rows, d].
    pub xhat: Vec<f32>,
    /// 1 / sqrt(var + eps) per row.
    pub rstd: Vec<f32>,
}

impl LayerNorm {
    pub fn zeros(d: usize, epsilon: f32) -> Self {
        Self { gamma: vec![0.0; d], beta: vec![0.0; d], epsilon }
    }

    pub fn forward(&self, x: &[f32]) -> (Vec<f32>, NormCache) {
        let d = self.gamma.len();
        let rows = x.len() / d;
        let (mut y, mut xhat, mut rstd) = (vec![0.0; x.len()], vec![0.0; x.len()], Vec::with_capacity(rows));
        for ((xr, yr), hr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)).zip(xhat.chunks_exact_mut(d)) {
            let mean = xr.iter().sum::<f32>() / d as f32;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
            let r = 1.0 / (var + self.epsilon).sqrt();
            for j in 0..d {
                hr[j] = (xr[j] - mean) * r;
                yr[j] = hr[j] * self.gamma[j] + self.beta[j];
            }
            rstd.push(r);
        }
        (y, NormCache { xhat, rstd })
    }

    /// Adds dL/dgamma and dL/dbeta to `grad`; returns dL/dx.
    pub fn backward(&self, cache: &NormCache, dy: &[f32], grad: &mut LayerNorm) -> Vec<f32> {
        let d = self.gamma.len();
        let mut dx = vec![0.0; dy.len()];
        let mut dxhat = vec![0.0; d];
        for (((dyr, hr), dxr), &r) in dy.chunks_exact(d).zip(cache.xhat.chunks_exact(d)).zip(dx.chunks_exact_mut(d)).zip(&cache.rstd) {
            let (mut mean_g, mut mean_gh) = (0.0, 0.0);
            for j in 0..d {
                grad.gamma[j] += dyr[j] * hr[j];
                grad.beta[j] += dyr[j];
                dxhat[j] = dyr[j] * self.gamma[j];
                mean_g += dxhat[j];
                mean_gh += dxhat[j] * hr[j];
            }
            let (mean_g, mean_gh) = (mean_g / d as f32, mean_gh / d as f32);
            for j in 0..d {
                dxr[j] = r * (dxhat[j] - mean_g - hr[j] * mean_gh);
            }
        }
        dx
    }

    pub fn tensors(&self) -> [&Vec<f32>; 2] {
        [&self.gamma, &self.beta]
    }

    pub fn tensors_mut(&mut self) -> [&mut Vec<f32>; 2] {
        [&mut self.gamma, &mut self.beta]
    }
}

pub fn tanh_in_place(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.tanh());
}

pub fn relu_in_place(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// dy * (1 - y^2), in place on `dy`, for y = tanh(x).
pub fn tanh_backward(y: &[f32], dy: &mut [f32]) {
    dy.iter_mut().zip(y).for_each(|(d, y)| *d *= 1.0 - y * y);
}

/// dy where y > 0, else 0, in place on `dy`, for y = relu(x).
pub fn relu_backward(y: &[f32], dy: &mut [f32]) {
    // A select, not a conditional store, so that it vectorises.
    dy.iter_mut().zip(y).for_each(|(d, &y)| *d = if y <= 0.0 { 0.0 } else { *d });
}

/// Adam with bias correction, the same arithmetic as burn's `Adam` (its
/// epsilon is scaled by sqrt(1 - beta2^t)), over a network's tensors in a
/// fixed order; the moments are networks of the same shape.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    /// Steps taken.
    pub time: u64,
}

impl Default for Adam {
    /// burn's `AdamConfig::new()`.
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, epsilon: 1e-5, time: 0 }
    }
}

impl Adam {
    /// One step: every `params[i]` moves by lr times the corrected moment ratio of `grads[i]`.
    pub fn step(&mut self, lr: f32, params: Vec<&mut Vec<f32>>, grads: Vec<&Vec<f32>>, m1: Vec<&mut Vec<f32>>, m2: Vec<&mut Vec<f32>>) {
        assert!(params.len() == grads.len() && grads.len() == m1.len() && m1.len() == m2.len(), "Adam: tensors and moments differ in number");
        self.time += 1;
        let first = self.time == 1;
        let t = self.time.min(i32::MAX as u64) as i32;
        let bc2 = (1.0 - self.beta2.powi(t)).sqrt();
        let factor = bc2 / (1.0 - self.beta1.powi(t));
        let eps = self.epsilon * bc2;
        let (b1, b2) = (self.beta1, self.beta2);
        let tensors: Vec<_> = params.into_iter().zip(grads).zip(m1).zip(m2).collect();
        // Element-wise and independent: the tensors are split over the threads.
        tensors.into_par_iter().for_each(|(((p, g), m), v)| {
            assert!(p.len() == g.len() && g.len() == m.len() && m.len() == v.len(), "Adam: a tensor and its moments differ in size");
            if first {
                // burn starts the moments from the first gradient, not from a decayed zero.
                m.iter_mut().zip(v.iter_mut()).zip(g).for_each(|((m, v), &g)| {
                    *m = (1.0 - b1) * g;
                    *v = (1.0 - b2) * (g * g);
                });
            } else {
                m.iter_mut().zip(v.iter_mut()).zip(g).for_each(|((m, v), &g)| {
                    *m = *m * b1 + g * (1.0 - b1);
                    *v = *v * b2 + (g * g) * (1.0 - b2);
                });
            }
            p.iter_mut().zip(m.iter()).zip(v.iter()).for_each(|((p, &m), &v)| *p -= (m * factor) / (v.sqrt() + eps) * lr);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|l| a[i * k + l] * b[l * n + j]).sum();
            }
        }
        out
    }

    fn transpose(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
        (0..cols).flat_map(|j| (0..rows).map(move |i| x[i * cols + j])).collect()
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|i| ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 1000) as f32 / 500.0 - 1.0).collect()
    }

    #[test]
    fn matmul_matches_the_definition_in_every_layout() {
        let (m, k, n) = (7, 5, 3);
        let (a, b) = (values(m * k, 1), values(k * n, 2));
        let want = naive(&a, &b, m, k, n);
        for (a_t, b_t) in [(false, false), (true, false), (false, true), (true, true)] {
            let aa = if a_t { transpose(&a, m, k) } else { a.clone() };
            let bb = if b_t { transpose(&b, k, n) } else { b.clone() };
            let mut out = vec![1.0; m * n];
            matmul(&mut out, &aa, &bb, m, k, n, a_t, b_t, false);
            for (o, w) in out.iter().zip(&want) {
                assert!((o - w).abs() < 1e-5, "a_t {a_t} b_t {b_t}: {o} against {w}");
            }
            matmul(&mut out, &aa, &bb, m, k, n, a_t, b_t, true);
            for (o, w) in out.iter().zip(&want) {
                assert!((o - 2.0 * w).abs() < 1e-5, "accumulated, a_t {a_t} b_t {b_t}: {o} against {}", 2.0 * w);
            }
        }
    }

    #[test]
    fn a_parallel_product_gives_the_same_bits_as_a_serial_one() {
        let (m, k, n) = (256, 256, 256);
        assert!(m * k * n >= PARALLEL_MACS);
        let (a, b) = (values(m * k, 3), values(k * n, 4));
        let mut par = vec![0.0; m * n];
        matmul(&mut par, &a, &b, m, k, n, false, false, false);
        let mut serial = vec![0.0; m * n];
        unsafe {
            gemm::gemm(m, n, k, serial.as_mut_ptr(), 1, n as isize, false, a.as_ptr(), 1, k as isize, b.as_ptr(), 1, n as isize, 1.0, 1.0, false, false, false, Parallelism::None);
        }
        assert!(par.iter().zip(&serial).all(|(p, s)| p.to_bits() == s.to_bits()), "the thread split changed the sums");
    }

    /// Central differences of a scalar loss L = sum(w_out * layer(x)).
    #[test]
    fn layer_gradients_match_finite_differences() {
        let (rows, d_in, d_out) = (3, 4, 5);
        let x = values(rows * d_in, 5);
        let w_out = values(rows * d_out, 6);
        let mut lin = Linear { d_in, d_out, weight: values(d_in * d_out, 7), bias: values(d_out, 8) };
        let loss = |l: &Linear, x: &[f32]| -> f64 { l.forward(x, rows).iter().zip(&w_out).map(|(y, w)| (y * w) as f64).sum() };
        let mut g = Linear::zeros(d_in, d_out);
        let dx = lin.backward(&x, &w_out, rows, &mut g, true).unwrap();
        let h = 1e-2f32;
        for i in 0..lin.weight.len() {
            let w0 = lin.weight[i];
            lin.weight[i] = w0 + h;
            let up = loss(&lin, &x);
            lin.weight[i] = w0 - h;
            let down = loss(&lin, &x);
            lin.weight[i] = w0;
            assert!(((up - down) / (2.0 * h as f64) - g.weight[i] as f64).abs() < 1e-3, "dW[{i}]");
        }
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += h;
            let up = loss(&lin, &xp);
            xp[i] -= 2.0 * h;
            let down = loss(&lin, &xp);
            assert!(((up - down) / (2.0 * h as f64) - dx[i] as f64).abs() < 1e-3, "dx[{i}]");
        }
        let norm = LayerNorm { gamma: values(d_out, 9), beta: values(d_out, 10), epsilon: 1e-5 };
        let nloss = |n: &LayerNorm, x: &[f32]| -> f64 { n.forward(x).0.iter().zip(&w_out).map(|(y, w)| (y * w) as f64).sum() };
        let xn = values(rows * d_out, 11);
        let (_, cache) = norm.forward(&xn);
        let mut gn = LayerNorm::zeros(d_out, 1e-5);
        let dxn = norm.backward(&cache, &w_out, &mut gn);
        for i in 0..xn.len() {
            let mut xp = xn.clone();
            xp[i] += h;
            let up = nloss(&norm, &xp);
            xp[i] -= 2.0 * h;
            let down = nloss(&norm, &xp);
            assert!(((up - down) / (2.0 * h as f64) - dxn[i] as f64).abs() < 2e-3, "layer norm dx[{i}]: {} against {}", (up - down) / (2.0 * h as f64), dxn[i]);
        }
        let beta_sum: f32 = w_out.iter().sum();
        assert!((gn.beta.iter().sum::<f32>() - beta_sum).abs() < 1e-5);
    }

    #[test]
    fn adam_moves_against_the_gradient_by_about_lr_at_first() {
        let mut adam = Adam::default();
        let (mut p, g) = (vec![1.0f32, -1.0], vec![0.5f32, -2.0]);
        let (mut m, mut v) = (vec![0.0; 2], vec![0.0; 2]);
        adam.step(0.1, vec![&mut p], vec![&g], vec![&mut m], vec![&mut v]);
        // The first corrected step is g / |g| (epsilon aside).
        assert!((p[0] - 0.9).abs() < 1e-4 && (p[1] + 0.9).abs() < 1e-4, "{p:?}");
        assert_eq!(adam.time, 1);
    }
}
