//! `group_norm_forward`: burn's `GroupNorm` module as one operation on
//! flex, forward and backward, split over threads by (image, group).
//!
//! burn composes it from a mean, a subtraction, a square, a second mean, a
//! square root, a division, a product and a sum, each with its own backward
//! step that reduces a broadcast, on one thread. Here the forward pass keeps
//! each group's mean and reciprocal deviation, and the backward pass is the
//! closed form. Elsewhere (other backends, no affine) burn's own runs.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, AutodiffBackend, Backend, Flex};
use burn::nn::GroupNorm;
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::flex_slices::{contiguous, on_flex_f32, tensor, values};

#[backend_extension(Flex, Autodiff)]
pub trait FusedGroupNorm: Backend {
    /// x: [B, C, ...] normalised over each of `groups` groups of channels,
    /// then scaled and shifted per channel: (y, per-(image, group) mean and
    /// reciprocal deviation, [B groups, 2]).
    fn fused_group_norm(x: FloatTensor<Self>, gamma: FloatTensor<Self>, beta: FloatTensor<Self>, groups: usize, epsilon: f64) -> (FloatTensor<Self>, FloatTensor<Self>);
    /// The gradients of x, gamma and beta from the output's.
    fn fused_group_norm_backward(
        _x: FloatTensor<Self>,
        _gamma: FloatTensor<Self>,
        _stats: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _groups: usize,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
}

/// (images, channels, positions per channel) of [B, C, ...].
fn sizes(x: &FlexTensor) -> (usize, usize, usize) {
    let shape = x.layout().shape();
    let (b, c) = (shape[0], shape[1]);
    (b, c, shape.num_elements() / (b * c).max(1))
}

impl FusedGroupNorm for Flex {
    fn fused_group_norm(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, groups: usize, epsilon: f64) -> (FlexTensor, FlexTensor) {
        let (x, gamma, beta) = (contiguous(x), contiguous(gamma), contiguous(beta));
        let (b, c, s) = sizes(&x);
        let (xv, gv, bv) = (values(&x), values(&gamma), values(&beta));
        let len = c / groups * s;
        let mut y = vec![0.0f32; xv.len()];
        let mut stats = vec![0.0f32; b * groups * 2];
        y.par_chunks_mut(len).zip(xv.par_chunks(len)).zip(stats.par_chunks_mut(2)).enumerate().for_each(|(row, ((y, x), st))| {
            // The statistics in f64: a group of a 32 x 32 image has tens of thousands of values.
            let mean = x.iter().map(|&v| v as f64).sum::<f64>() / len as f64;
            let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / len as f64;
            let rstd = 1.0 / (var + epsilon).sqrt();
            let first_channel = (row % groups) * (c / groups);
            for (k, (y, x)) in y.chunks_mut(s).zip(x.chunks(s)).enumerate() {
                let (g, sh) = (gv[first_channel + k], bv[first_channel + k]);
                let (scale, shift) = ((rstd as f32) * g, sh - (mean * rstd) as f32 * g);
                y.iter_mut().zip(x).for_each(|(y, &x)| *y = x * scale + shift);
            }
            st.copy_from_slice(&[mean as f32, rstd as f32]);
        });
        (tensor(y, x.layout().shape().clone()), tensor(stats, [b * groups, 2]))
    }

    fn fused_group_norm_backward(x: FlexTensor, gamma: FlexTensor, stats: FlexTensor, grad: FlexTensor, groups: usize) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, gamma, stats, grad) = (contiguous(x), contiguous(gamma), contiguous(stats), contiguous(grad));
        let (_, c, s) = sizes(&x);
        let (xv, gv, sv, dyv) = (values(&x), values(&gamma), values(&stats), values(&grad));
        let (cpg, len) = (c / groups, c / groups * s);
        let mut dx = vec![0.0f32; xv.len()];
        // Per (image, group): the gradient of its values and its channels'
        // sums of dy xhat and of dy, added over images in order afterwards.
        let partials: Vec<(Vec<f32>, Vec<f32>)> = dx
            .par_chunks_mut(len)
            .zip(xv.par_chunks(len).zip(dyv.par_chunks(len)))
            .enumerate()
            .map(|(row, (dx, (x, dy)))| {
                let (mean, rstd) = (sv[2 * row], sv[2 * row + 1]);
                let first_channel = (row % groups) * cpg;
                let (mut dgamma, mut dbeta) = (vec![0.0f32; cpg], vec![0.0f32; cpg]);
                // Means over the group of dxhat = dy gamma and of dxhat xhat.
                let (mut mean_d, mut mean_dx) = (0.0f64, 0.0f64);
                for k in 0..cpg {
                    let g = gv[first_channel + k];
                    let (xs, dys) = (&x[k * s..(k + 1) * s], &dy[k * s..(k + 1) * s]);
                    let (mut sum_dy, mut sum_dy_xhat) = (0.0f32, 0.0f32);
                    for (&x, &d) in xs.iter().zip(dys) {
                        let xhat = (x - mean) * rstd;
                        sum_dy += d;
                        sum_dy_xhat += d * xhat;
                    }
                    dgamma[k] = sum_dy_xhat;
                    dbeta[k] = sum_dy;
                    mean_d += (g * sum_dy) as f64;
                    mean_dx += (g * sum_dy_xhat) as f64;
                }
                let (mean_d, mean_dx) = ((mean_d / len as f64) as f32, (mean_dx / len as f64) as f32);
                for k in 0..cpg {
                    let g = gv[first_channel + k];
                    for ((dx, &x), &d) in dx[k * s..(k + 1) * s].iter_mut().zip(&x[k * s..(k + 1) * s]).zip(&dy[k * s..(k + 1) * s]) {
                        let xhat = (x - mean) * rstd;
                        *dx = rstd * (d * g - mean_d - xhat * mean_dx);
                    }
                }
                (dgamma, dbeta)
            })
            .collect();
        let (mut dgamma, mut dbeta) = (vec![0.0f32; c], vec![0.0f32; c]);
        for (row, (g, bt)) in partials.iter().enumerate() {
            let first_channel = (row % groups) * cpg;
            for k in 0..cpg {
                dgamma[first_channel + k] += g[k];
                dbeta[first_channel + k] += bt[k];
            }
        }
        (tensor(dx, x.layout().shape().clone()), tensor(dgamma, [c]), tensor(dbeta, [c]))
    }
}

#[derive(Debug)]
struct GroupNormBackward<B: Backend>(std::marker::PhantomData<B>);

impl<B: Backend + FusedGroupNorm> Backward<B, 3> for GroupNormBackward<B> {
    type State = (NodeId, NodeId, B::FloatTensorPrimitive, usize);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x_state, gamma_state, stats, groups) = ops.state;
        let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
        let gamma = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(gamma_state);
        let (dx, dgamma, dbeta) = B::fused_group_norm_backward(x, gamma, stats, grad, groups);
        for (node, g) in [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + FusedGroupNorm, C: CheckpointStrategy> FusedGroupNorm for Autodiff<B, C> {
    fn fused_group_norm(x: FloatTensor<Self>, gamma: FloatTensor<Self>, beta: FloatTensor<Self>, groups: usize, epsilon: f64) -> (FloatTensor<Self>, FloatTensor<Self>) {
        let prep = GroupNormBackward::<B>(std::marker::PhantomData).prepare::<C>([x.node(), gamma.node(), beta.node()]).compute_bound().stateful();
        match prep {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let gamma_state = prep.checkpoint(&gamma);
                let (y, stats) = B::fused_group_norm(x.into_primitive(), gamma.into_primitive(), beta.into_primitive(), groups, epsilon);
                (prep.finish((x_state, gamma_state, stats.clone(), groups), y), Autodiff::<B, C>::from_inner(stats))
            }
            OpsKind::UnTracked(prep) => {
                let (y, stats) = B::fused_group_norm(x.into_primitive(), gamma.into_primitive(), beta.into_primitive(), groups, epsilon);
                (prep.finish(y), Autodiff::<B, C>::from_inner(stats))
            }
        }
    }
}

/// `norm.forward(x)`, fused on flex.
pub fn group_norm_forward<const D: usize>(norm: &GroupNorm, x: Tensor<D>) -> Tensor<D> {
    let on_flex = on_flex_f32(&x);
    match (&norm.gamma, &norm.beta) {
        (Some(gamma), Some(beta)) if on_flex && norm.affine && D >= 3 && x.dims()[1] == norm.num_channels && norm.num_channels % norm.num_groups == 0 => {
            let (y, _) = <burn::backend::Dispatch as FusedGroupNorm>::fused_group_norm(x.into_dispatch(), gamma.val().into_dispatch(), beta.val().into_dispatch(), norm.num_groups, norm.epsilon);
            Tensor::from_dispatch(y)
        }
        _ => norm.forward(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::GroupNormConfig;
    use burn::tensor::Distribution;

    fn close<const D: usize>(a: Tensor<D>, b: Tensor<D>, what: &str) {
        crate::nn::flex_slices::assert_close(a, b, 2e-4, what);
    }

    /// Values and the gradients of the input, gamma and beta equal burn's
    /// composite GroupNorm's (trained gamma and beta, not the initial ones).
    #[test]
    fn group_norm_matches_burns() {
        let (_seeded, device) = crate::nn::seeded_for_test(9);
        let device = device.autodiff();
        for (b, c, groups, h, w) in [(3, 8, 4, 5, 6), (2, 6, 1, 4, 4), (5, 4, 4, 1, 3)] {
            let mut norm = GroupNormConfig::new(groups, c).init(&device);
            norm.gamma = norm.gamma.map(|p| p.map(|g| (g.clone() + Tensor::random(g.dims(), Distribution::Uniform(-0.5, 0.5), &g.device())).detach().require_grad()));
            norm.beta = norm.beta.map(|p| p.map(|g| (g.clone() + Tensor::random(g.dims(), Distribution::Uniform(-0.5, 0.5), &g.device())).detach().require_grad()));
            let x = Tensor::<4>::random([b, c, h, w], Distribution::Normal(1.0, 2.0), &device).require_grad();
            let weights = Tensor::<4>::random([b, c, h, w], Distribution::Uniform(-1.0, 1.0), &device);
            let (y, y_ref) = (group_norm_forward(&norm, x.clone()), norm.forward(x.clone()));
            close(y.clone(), y_ref.clone(), "output");
            let g = (y * weights.clone()).sum().backward();
            let g_ref = (y_ref * weights).sum().backward();
            close(x.grad(&g).unwrap(), x.grad(&g_ref).unwrap(), "input gradient");
            let (gamma, beta) = (norm.gamma.as_ref().unwrap(), norm.beta.as_ref().unwrap());
            close(gamma.grad(&g).unwrap(), gamma.grad(&g_ref).unwrap(), "gamma gradient");
            close(beta.grad(&g).unwrap(), beta.grad(&g_ref).unwrap(), "beta gradient");
        }
    }
}
