//! Multi-head scaled dot-product attention as one operation on flex,
//! forward and backward, with each head read in place from the projections.
//!
//! burn's composite (split the heads by a transpose, two batched matrix
//! products, a scaling, a softmax) copies the queries, keys and values into
//! head-major order, and its backward step adds four more products on
//! copies, each with its own gradient bookkeeping: in a profile of the
//! denoiser's training step the attention's products and copies were a
//! fifth of it. Here one task per (item, head) makes the head's scores, its
//! softmax and its output with matrix products on strided views of the
//! [items, length, width] tensors, and keeps the probabilities for the
//! backward step. Each task's products run on one thread and tasks write
//! disjoint blocks, so the result does not depend on the thread count.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::tensor::Tensor;
use gemm::Parallelism;
use rayon::prelude::*;

use super::activation::softmax_in_place;
use super::flex_slices::{contiguous, on_flex_f32, tensor, values};

/// The sizes of one attention: `batch` items of `queries` query rows and
/// `keys` key rows, `width` = `heads` x the head width.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AttentionShape {
    pub batch: usize,
    pub queries: usize,
    pub keys: usize,
    pub heads: usize,
    pub width: usize,
}

/// A matrix inside a buffer: its first element and its row and column strides.
#[derive(Clone, Copy)]
struct View {
    at: *const f32,
    rows: isize,
    cols: isize,
}

impl View {
    fn t(self) -> Self {
        Self { at: self.at, rows: self.cols, cols: self.rows }
    }
}

/// A buffer that tasks write disjoint blocks of.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every task writes only its own (item, head) block; see `per_head`.
unsafe impl Send for Shared {}
impl Shared {
    /// Through a method, so that closures capture the whole (Sync) wrapper, not its pointer.
    fn ptr(self) -> *mut f32 {
        self.0
    }
}
unsafe impl Sync for Shared {}
unsafe impl Send for View {}
unsafe impl Sync for View {}

/// dst = scale lhs rhs, [m, k] x [k, n], on this thread.
///
/// # Safety
/// Every view must bound the elements its strides reach, and `dst` must not
/// overlap what another thread reads or writes.
unsafe fn product(m: usize, n: usize, k: usize, dst: View, lhs: View, rhs: View, scale: f32) {
    unsafe {
        gemm::gemm(m, n, k, dst.at as *mut f32, dst.cols, dst.rows, false, lhs.at, lhs.cols, lhs.rows, rhs.at, rhs.cols, rhs.rows, 0.0, scale, false, false, false, Parallelism::None);
    }
}

impl AttentionShape {
    fn head_width(&self) -> usize {
        self.width / self.heads
    }

    fn scale(&self) -> f32 {
        1.0 / (self.head_width() as f32).sqrt()
    }

    /// Head `h` of item `b` in a [batch, rows, width] buffer: [rows, head width].
    fn head(&self, buffer: *const f32, rows: usize, b: usize, h: usize) -> View {
        // SAFETY (of the offset): b < batch and h < heads keep it inside the buffer.
        View { at: unsafe { buffer.add(b * rows * self.width + h * self.head_width()) }, rows: self.width as isize, cols: 1 }
    }

    /// The probabilities of (b, h) in a [batch, heads, queries, keys] buffer.
    fn probs(&self, buffer: *const f32, b: usize, h: usize) -> View {
        View { at: unsafe { buffer.add((b * self.heads + h) * self.queries * self.keys) }, rows: self.keys as isize, cols: 1 }
    }

    fn check(&self, q: &[f32], k: &[f32], v: &[f32]) {
        assert!(self.heads > 0 && self.width % self.heads == 0, "attention width {} over {} heads", self.width, self.heads);
        assert_eq!(q.len(), self.batch * self.queries * self.width, "attention queries");
        assert_eq!(k.len(), self.batch * self.keys * self.width, "attention keys");
        assert_eq!(v.len(), self.batch * self.keys * self.width, "attention values");
    }

    /// `f(item, head)` for every pair, on threads.
    fn per_head(&self, f: impl Fn(usize, usize) + Sync + Send) {
        (0..self.batch * self.heads).into_par_iter().for_each(|i| f(i / self.heads, i % self.heads));
    }

    /// softmax(Q K^T / sqrt(head width)) V per head: the output [batch,
    /// queries, width] and the probabilities [batch, heads, queries, keys].
    pub fn forward(&self, q: &[f32], k: &[f32], v: &[f32]) -> (Vec<f32>, Vec<f32>) {
        self.check(q, k, v);
        let (n, m, dh) = (self.queries, self.keys, self.head_width());
        let mut y = vec![0.0; q.len()];
        let mut p = vec![0.0; self.batch * self.heads * n * m];
        let (ys, ps) = (Shared(y.as_mut_ptr()), Shared(p.as_mut_ptr()));
        let (q, k, v) = (q.as_ptr() as usize, k.as_ptr() as usize, v.as_ptr() as usize);
        self.per_head(|b, h| {
            let (q, k, v) = (q as *const f32, k as *const f32, v as *const f32);
            let probs = self.probs(ps.ptr(), b, h);
            // SAFETY: the views lie inside buffers of the checked lengths; the
            // probabilities and the output block are this task's alone.
            unsafe {
                product(n, m, dh, probs, self.head(q, n, b, h), self.head(k, m, b, h).t(), self.scale());
                softmax_in_place(std::slice::from_raw_parts_mut(probs.at as *mut f32, n * m), m);
                product(n, dh, m, self.head(ys.ptr(), n, b, h), probs, self.head(v, m, b, h), 1.0);
            }
        });
        (y, p)
    }

    /// The gradients of q, k and v from the output's (`dy`, [batch, queries,
    /// width]) and the forward pass's probabilities; one `needed` says is not comes back empty.
    pub fn backward(&self, q: &[f32], k: &[f32], v: &[f32], p: &[f32], dy: &[f32], needed: [bool; 3]) -> [Vec<f32>; 3] {
        self.check(q, k, v);
        let (n, m, dh) = (self.queries, self.keys, self.head_width());
        assert_eq!(p.len(), self.batch * self.heads * n * m, "attention probabilities");
        assert_eq!(dy.len(), q.len(), "attention output gradient");
        let buffer = |need: bool, len: usize| if need { vec![0.0; len] } else { Vec::new() };
        let (mut dq, mut dk, mut dv) = (buffer(needed[0], q.len()), buffer(needed[1], k.len()), buffer(needed[2], v.len()));
        let outs = [Shared(dq.as_mut_ptr()), Shared(dk.as_mut_ptr()), Shared(dv.as_mut_ptr())];
        let ins = [q, k, v, p, dy].map(|s| s.as_ptr() as usize);
        self.per_head(|b, h| {
            let [q, k, v, p, dy] = ins.map(|a| a as *const f32);
            let (qh, kh, vh, dyh, probs) = (self.head(q, n, b, h), self.head(k, m, b, h), self.head(v, m, b, h), self.head(dy, n, b, h), self.probs(p, b, h));
            // SAFETY: as in `forward`; `ds` is this task's own.
            unsafe {
                if needed[2] {
                    product(m, dh, n, self.head(outs[2].ptr(), m, b, h), probs.t(), dyh, 1.0);
                }
                if needed[0] || needed[1] {
                    // dS = P (dP - rowsum(dP P)), dP = dY V^T.
                    let mut ds = vec![0.0; n * m];
                    let dsv = View { at: ds.as_ptr(), rows: m as isize, cols: 1 };
                    product(n, m, dh, dsv, dyh, vh.t(), 1.0);
                    let pv = std::slice::from_raw_parts(probs.at, n * m);
                    for (ds, p) in ds.chunks_mut(m).zip(pv.chunks(m)) {
                        let dot: f32 = ds.iter().zip(p).map(|(d, p)| d * p).sum();
                        ds.iter_mut().zip(p).for_each(|(d, p)| *d = p * (*d - dot));
                    }
                    if needed[0] {
                        product(n, dh, m, self.head(outs[0].ptr(), n, b, h), dsv, kh, self.scale());
                    }
                    if needed[1] {
                        product(m, dh, n, self.head(outs[1].ptr(), m, b, h), dsv.t(), qh, self.scale());
                    }
                }
            }
        });
        [dq, dk, dv]
    }
}

#[backend_extension(Flex, Autodiff)]
pub trait FusedAttention: Backend {
    /// q: [B, N, width]; k, v: [B, M, width] -> [B, N, width].
    fn fused_attention(q: FloatTensor<Self>, k: FloatTensor<Self>, v: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;
    /// The output and the probabilities [B, heads, N, M] (kept for the backward step).
    fn fused_attention_with_probs(_q: FloatTensor<Self>, _k: FloatTensor<Self>, _v: FloatTensor<Self>, _heads: usize) -> (FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the tracked operation calls the inner backend's")
    }
    /// The gradients of q, k and v; each one `needed` says is not comes back empty.
    fn fused_attention_grads(
        _q: FloatTensor<Self>,
        _k: FloatTensor<Self>,
        _v: FloatTensor<Self>,
        _probs: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _heads: usize,
        _needed: [bool; 3],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
}

fn shape_of(q: &FlexTensor, k: &FlexTensor, heads: usize) -> AttentionShape {
    let (qd, kd) = (q.layout().shape(), k.layout().shape());
    AttentionShape { batch: qd[0], queries: qd[1], keys: kd[1], heads, width: qd[2] }
}

impl FusedAttention for Flex {
    fn fused_attention(q: FlexTensor, k: FlexTensor, v: FlexTensor, heads: usize) -> FlexTensor {
        Self::fused_attention_with_probs(q, k, v, heads).0
    }

    fn fused_attention_with_probs(q: FlexTensor, k: FlexTensor, v: FlexTensor, heads: usize) -> (FlexTensor, FlexTensor) {
        let (q, k, v) = (contiguous(q), contiguous(k), contiguous(v));
        let s = shape_of(&q, &k, heads);
        let (y, p) = s.forward(values(&q), values(&k), values(&v));
        (tensor(y, [s.batch, s.queries, s.width]), tensor(p, [s.batch, s.heads, s.queries, s.keys]))
    }

    fn fused_attention_grads(q: FlexTensor, k: FlexTensor, v: FlexTensor, probs: FlexTensor, grad: FlexTensor, heads: usize, needed: [bool; 3]) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (q, k, v, grad) = (contiguous(q), contiguous(k), contiguous(v), contiguous(grad));
        let s = shape_of(&q, &k, heads);
        let [dq, dk, dv] = s.backward(values(&q), values(&k), values(&v), values(&probs), values(&grad), needed);
        let shaped = |g: Vec<f32>, rows: usize| if g.is_empty() { tensor(g, [0]) } else { tensor(g, [s.batch, rows, s.width]) };
        (shaped(dq, s.queries), shaped(dk, s.keys), shaped(dv, s.keys))
    }
}

#[derive(Debug)]
struct AttentionBackward {
    heads: usize,
}

impl<B: Backend + FusedAttention> Backward<B, 3> for AttentionBackward {
    /// q, k, v and the probabilities.
    type State = [B::FloatTensorPrimitive; 4];

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let parents = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let [q, k, v, probs] = ops.state;
        let needed = [parents[0].is_some(), parents[1].is_some(), parents[2].is_some()];
        let (dq, dk, dv) = B::fused_attention_grads(q, k, v, probs, grad, self.heads, needed);
        for (node, g) in parents.into_iter().zip([dq, dk, dv]) {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: Backend + FusedAttention, C: CheckpointStrategy> FusedAttention for Autodiff<B, C> {
    fn fused_attention(q: FloatTensor<Self>, k: FloatTensor<Self>, v: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        match (AttentionBackward { heads }).prepare::<C>([q.node(), k.node(), v.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (q, k, v) = (q.into_primitive(), k.into_primitive(), v.into_primitive());
                let (y, probs) = B::fused_attention_with_probs(q.clone(), k.clone(), v.clone(), heads);
                prep.finish([q, k, v, probs], y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_attention(q.into_primitive(), k.into_primitive(), v.into_primitive(), heads)),
        }
    }
}

/// softmax(Q K^T / sqrt(head width)) V over `heads` heads: q [B, N, width],
/// k and v [B, M, width] -> [B, N, width]. One fused operation on flex;
/// burn's composite elsewhere.
pub fn multi_head_attention(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, heads: usize) -> Tensor<3> {
    if on_flex_f32(&q) {
        return Tensor::from_dispatch(<burn::backend::Dispatch as FusedAttention>::fused_attention(q.into_dispatch(), k.into_dispatch(), v.into_dispatch(), heads));
    }
    composite(q, k, v, heads)
}

/// burn's own operations: the heads split by a transpose, then two batched products.
fn composite(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, heads: usize) -> Tensor<3> {
    let ([b, n, d], m) = (q.dims(), k.dims()[1]);
    let dh = d / heads;
    let split = |t: Tensor<3>, len: usize| t.reshape([b, len, heads, dh]).swap_dims(1, 2);
    let scores = split(q, n).matmul(split(k, m).swap_dims(2, 3)).mul_scalar(1.0 / (dh as f32).sqrt());
    let y = burn::tensor::activation::softmax(scores, 3).matmul(split(v, m));
    y.swap_dims(1, 2).reshape([b, n, d])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    /// Values and all three gradients equal burn's composite's, for
    /// self-attention and for cross-attention to a shorter context.
    #[test]
    fn fused_attention_matches_burns_composite() {
        let (_seeded, device) = crate::nn::seeded_for_test(11);
        let device = device.autodiff();
        for (b, n, m, heads, d) in [(3, 17, 17, 4, 32), (2, 40, 9, 2, 16), (1, 5, 1, 1, 8)] {
            let make = |rows: usize| Tensor::<3>::random([b, rows, d], Distribution::Normal(0.0, 1.5), &device).require_grad();
            let (q, k, v) = (make(n), make(m), make(m));
            let weights = Tensor::<3>::random([b, n, d], Distribution::Uniform(-1.0, 1.0), &device);
            let ours = multi_head_attention(q.clone(), k.clone(), v.clone(), heads);
            let theirs = composite(q.clone(), k.clone(), v.clone(), heads);
            let what = format!("attention {b}x{n}x{m}, {heads} heads");
            crate::nn::flex_slices::assert_close(ours.clone(), theirs.clone(), 1e-5, &what);
            let g = (ours * weights.clone()).sum().backward();
            let g_ref = (theirs * weights).sum().backward();
            for (t, name) in [(&q, "q"), (&k, "k"), (&v, "v")] {
                crate::nn::flex_slices::assert_close(t.grad(&g).unwrap(), t.grad(&g_ref).unwrap(), 1e-4, &format!("{what}: gradient of {name}"));
            }
        }
    }

    /// A gradient not asked for is not computed; the others do not change.
    #[test]
    fn only_the_needed_gradients_are_made() {
        let s = AttentionShape { batch: 2, queries: 6, keys: 3, heads: 2, width: 8 };
        let fill = |len: usize, salt: usize| (0..len).map(|i| ((i * 7919 + salt * 104_729) % 997) as f32 / 498.5 - 1.0).collect::<Vec<f32>>();
        let (q, k, v, dy) = (fill(96, 1), fill(48, 2), fill(48, 3), fill(96, 4));
        let (_, p) = s.forward(&q, &k, &v);
        let all = s.backward(&q, &k, &v, &p, &dy, [true; 3]);
        let only_k = s.backward(&q, &k, &v, &p, &dy, [false, true, false]);
        assert!(only_k[0].is_empty() && only_k[2].is_empty());
        assert_eq!(only_k[1], all[1]);
    }
}
