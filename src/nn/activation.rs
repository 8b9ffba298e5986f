//! SiLU, GELU and the softmax as single operations on flex, each with its
//! own backward pass, on both cores.
//!
//! burn builds SiLU and the softmax from primitives: SiLU as a sigmoid times
//! its input (two operations, two backward steps), the softmax from a
//! maximum, a subtraction, an exponential, a sum and a division (five, whose
//! backward steps each reduce a broadcast); and flex runs element-wise work,
//! its own GELU included, on one thread. Here each is one pass forward and
//! one backward, split over threads. Elsewhere (other backends, other
//! element types) burn's own run.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::fast_math::{erf, erf_with_gauss, exp, sigmoid, wide_fn};
use super::flex_slices::{contiguous, on_flex_f32, tensor, values};

/// Values per thread's share of an element-wise pass.
const CHUNK: usize = 1 << 14;

#[backend_extension(Flex, Autodiff)]
pub trait FusedActivation: Backend {
    /// x sigmoid(x), element-wise.
    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The input's gradient from the output's.
    fn fused_silu_backward(_x: FloatTensor<Self>, _grad: FloatTensor<Self>) -> FloatTensor<Self> {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
    /// x Phi(x) (the exact GELU, burn's), element-wise.
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The input's gradient from the output's.
    fn fused_gelu_backward(_x: FloatTensor<Self>, _grad: FloatTensor<Self>) -> FloatTensor<Self> {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
    /// The softmax along the last dimension.
    fn fused_softmax(x: FloatTensor<Self>) -> FloatTensor<Self>;
    /// The input's gradient from the softmax's output and the output's gradient.
    fn fused_softmax_backward(_y: FloatTensor<Self>, _grad: FloatTensor<Self>) -> FloatTensor<Self> {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
}

/// `f` over `a` (and `b`, the same length) in chunks of whole rows, on threads.
fn map_rows(a: FlexTensor, b: Option<FlexTensor>, row: usize, f: impl Fn(&[f32], &[f32], &mut [f32]) + Sync) -> FlexTensor {
    let a = contiguous(a);
    let b = b.map(contiguous);
    let shape = a.layout().shape().clone();
    let av = values(&a);
    let bv = b.as_ref().map_or(av, values);
    assert_eq!(av.len(), bv.len(), "element-wise operands");
    let mut out = vec![0.0f32; av.len()];
    let rows = (CHUNK / row.max(1)).max(1) * row.max(1);
    out.par_chunks_mut(rows).zip(av.par_chunks(rows)).zip(bv.par_chunks(rows)).for_each(|((o, a), b)| f(a, b, o));
    tensor(out, shape)
}

/// Sums in eight interleaved partial sums, added in a fixed order: a
/// sequential f32 sum cannot use vector lanes (its order is its result).
#[inline(always)]
fn lane_sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let mut chunks = x.chunks_exact(8);
    for c in &mut chunks {
        acc.iter_mut().zip(c).for_each(|(a, &v)| *a += v);
    }
    chunks.remainder().iter().fold(acc.iter().sum::<f32>(), |s, &v| s + v)
}

/// The dot product, summed as `lane_sum` sums.
#[inline(always)]
fn lane_dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (mut xs, mut ys) = (x.chunks_exact(8), y.chunks_exact(8));
    for (a, b) in (&mut xs).zip(&mut ys) {
        for i in 0..8 {
            acc[i] += a[i] * b[i];
        }
    }
    xs.remainder().iter().zip(ys.remainder()).fold(acc.iter().sum::<f32>(), |s, (a, b)| s + a * b)
}

const INV_SQRT_2PI: f32 = 0.398_942_3;

/// Phi(x).
#[inline(always)]
fn normal_cdf(x: f32) -> f32 {
    0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

fn last_dim(t: &FlexTensor) -> usize {
    let d = t.layout().shape();
    if d.num_dims() == 0 { 1 } else { d[d.num_dims() - 1] }
}

wide_fn! {
    fn silu_values(x: &[f32], y: &mut [f32]) {
        for (y, &x) in y.iter_mut().zip(x) {
            *y = x * sigmoid(x);
        }
    }
}

wide_fn! {
    fn silu_grads(x: &[f32], g: &[f32], dx: &mut [f32]) {
        for ((d, &x), &g) in dx.iter_mut().zip(x).zip(g) {
            let s = sigmoid(x);
            *d = g * s * (1.0 + x * (1.0 - s));
        }
    }
}

wide_fn! {
    fn gelu_values(x: &[f32], y: &mut [f32]) {
        for (y, &x) in y.iter_mut().zip(x) {
            *y = x * normal_cdf(x);
        }
    }
}

wide_fn! {
    fn gelu_grads(x: &[f32], g: &[f32], dx: &mut [f32]) {
        for ((d, &x), &g) in dx.iter_mut().zip(x).zip(g) {
            // Phi(x) and the density share e^(-x^2 / 2).
            let z = x * std::f32::consts::FRAC_1_SQRT_2;
            let gauss = exp(-z * z);
            let cdf = 0.5 * (1.0 + erf_with_gauss(z, gauss));
            *d = g * (cdf + x * INV_SQRT_2PI * gauss);
        }
    }
}

wide_fn! {
    /// The softmax of each `n`-long row, in place.
    pub(crate) fn softmax_in_place(y: &mut [f32], n: usize) {
        for y in y.chunks_mut(n) {
            let max = y.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            for y in y.iter_mut() {
                *y = exp(*y - max);
            }
            let inv = 1.0 / lane_sum(y);
            for y in y.iter_mut() {
                *y *= inv;
            }
        }
    }
}

wide_fn! {
    fn softmax_grads(y: &[f32], g: &[f32], dx: &mut [f32], n: usize) {
        for ((y, g), dx) in y.chunks(n).zip(g.chunks(n)).zip(dx.chunks_mut(n)) {
            let dot = lane_dot(y, g);
            for ((d, &y), &g) in dx.iter_mut().zip(y).zip(g) {
                *d = y * (g - dot);
            }
        }
    }
}

impl FusedActivation for Flex {
    fn fused_silu(x: FlexTensor) -> FlexTensor {
        map_rows(x, None, 1, |x, _, y| silu_values(x, y))
    }

    fn fused_silu_backward(x: FlexTensor, grad: FlexTensor) -> FlexTensor {
        map_rows(x, Some(grad), 1, silu_grads)
    }

    fn fused_gelu(x: FlexTensor) -> FlexTensor {
        map_rows(x, None, 1, |x, _, y| gelu_values(x, y))
    }

    fn fused_gelu_backward(x: FlexTensor, grad: FlexTensor) -> FlexTensor {
        map_rows(x, Some(grad), 1, gelu_grads)
    }

    fn fused_softmax(x: FlexTensor) -> FlexTensor {
        let n = last_dim(&x);
        map_rows(x, None, n, move |x, _, y| {
            y.copy_from_slice(x);
            softmax_in_place(y, n)
        })
    }

    fn fused_softmax_backward(y: FlexTensor, grad: FlexTensor) -> FlexTensor {
        let n = last_dim(&y);
        map_rows(y, Some(grad), n, move |y, g, dx| softmax_grads(y, g, dx, n))
    }
}

/// The backward step of an element-wise activation (SiLU or GELU): its
/// gradient needs the input alone.
#[derive(Debug)]
struct ElementwiseBackward {
    gelu: bool,
}

impl<B: Backend + FusedActivation> Backward<B, 1> for ElementwiseBackward {
    type State = NodeId;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(ops.state);
        let backward = if self.gelu { B::fused_gelu_backward } else { B::fused_silu_backward };
        if let Some(node) = node_x {
            grads.register::<B>(node.id, backward(x, grad));
        }
    }
}

/// Runs an element-wise activation on the inner backend and records its
/// backward step when the input is tracked.
fn elementwise<B: Backend + FusedActivation, C: CheckpointStrategy>(gelu: bool, x: FloatTensor<Autodiff<B, C>>) -> FloatTensor<Autodiff<B, C>> {
    let forward = if gelu { B::fused_gelu } else { B::fused_silu };
    match (ElementwiseBackward { gelu }).prepare::<C>([x.node()]).compute_bound().stateful() {
        OpsKind::Tracked(mut prep) => {
            let state = prep.checkpoint(&x);
            prep.finish(state, forward(x.into_primitive()))
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(x.into_primitive())),
    }
}

#[derive(Debug)]
struct SoftmaxBackward<B: Backend>(std::marker::PhantomData<B>);

impl<B: Backend + FusedActivation> Backward<B, 1> for SoftmaxBackward<B> {
    /// The output: its gradient needs nothing else.
    type State = B::FloatTensorPrimitive;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::fused_softmax_backward(ops.state, grad));
        }
    }
}

impl<B: Backend + FusedActivation, C: CheckpointStrategy> FusedActivation for Autodiff<B, C> {
    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        elementwise::<B, C>(false, x)
    }

    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        elementwise::<B, C>(true, x)
    }

    fn fused_softmax(x: FloatTensor<Self>) -> FloatTensor<Self> {
        match SoftmaxBackward::<B>(std::marker::PhantomData).prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = B::fused_softmax(x.into_primitive());
                prep.finish(y.clone(), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_softmax(x.into_primitive())),
        }
    }
}

/// burn's `silu`, fused on flex.
pub fn silu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if on_flex_f32(&x) {
        Tensor::from_dispatch(<burn::backend::Dispatch as FusedActivation>::fused_silu(x.into_dispatch()))
    } else {
        burn::tensor::activation::silu(x)
    }
}

/// burn's `gelu`, on both cores on flex.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if on_flex_f32(&x) {
        Tensor::from_dispatch(<burn::backend::Dispatch as FusedActivation>::fused_gelu(x.into_dispatch()))
    } else {
        burn::tensor::activation::gelu(x)
    }
}

/// burn's `softmax` along the last dimension, fused on flex.
pub fn softmax_last<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if on_flex_f32(&x) {
        Tensor::from_dispatch(<burn::backend::Dispatch as FusedActivation>::fused_softmax(x.into_dispatch()))
    } else {
        burn::tensor::activation::softmax(x, D - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn close<const D: usize>(a: Tensor<D>, b: Tensor<D>, what: &str) {
        crate::nn::flex_slices::assert_close(a, b, 1e-5, what);
    }

    /// Values and input gradients equal burn's composite ones, on a
    /// non-contiguous input large enough to be split over threads.
    #[test]
    fn silu_gelu_and_softmax_match_burns() {
        let (_seeded, device) = crate::nn::seeded_for_test(8);
        let device = device.autodiff();
        let x = Tensor::<3>::random([40, 33, 29], Distribution::Normal(0.0, 3.0), &device).swap_dims(1, 2).require_grad();
        let weights = Tensor::<3>::random([40, 29, 33], Distribution::Uniform(-1.0, 1.0), &device);
        type Pair = (fn(Tensor<3>) -> Tensor<3>, fn(Tensor<3>) -> Tensor<3>, &'static str);
        let pairs: [Pair; 3] = [
            (silu, burn::tensor::activation::silu, "silu"),
            (gelu, burn::tensor::activation::gelu, "gelu"),
            (softmax_last, |x| burn::tensor::activation::softmax(x, 2), "softmax"),
        ];
        for (ours, burns, name) in pairs {
            let (y, y_ref) = (ours(x.clone()), burns(x.clone()));
            close(y.clone(), y_ref.clone(), name);
            let g = (y * weights.clone()).sum().backward();
            let g_ref = (y_ref * weights.clone()).sum().backward();
            close(x.grad(&g).unwrap(), x.grad(&g_ref).unwrap(), &format!("{name} gradient"));
        }
    }
}
