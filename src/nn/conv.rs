//! `conv2d`: burn's `Conv2d` module run through genflow's own convolution
//! kernels (`conv_kernels`) on the flex CPU backend, forward and backward,
//! and through burn's convolution anywhere else (another backend, dilation,
//! groups, asymmetric padding, no bias, not f32). The module and its
//! checkpoints are burn's; only the arithmetic differs.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Flex};
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::PaddingConfig2d;
use burn::tensor::Tensor;

use super::conv_kernels::ConvGeometry;
use super::flex_slices::{contiguous, on_flex_f32, tensor, values};

#[backend_extension(Flex, Autodiff)]
pub trait GemmConv: Backend {
    /// [B, C_in, H, W] -> [B, C_out, Ho, Wo], with a bias.
    fn gemm_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: [usize; 2], padding: [usize; 2]) -> FloatTensor<Self>;
    /// The gradients of x, the weight and the bias from the output's; each
    /// one `needed` says is not (a frozen weight, an input that is data) comes back empty.
    fn gemm_conv2d_grads(
        _x: FloatTensor<Self>,
        _weight: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _stride: [usize; 2],
        _padding: [usize; 2],
        _needed: [bool; 3],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
    /// The transposed convolution [B, C_in, H, W] -> [B, C_out, Ho, Wo] of a
    /// weight [C_in, C_out, kh, kw], with a bias; `out` is [Ho, Wo].
    fn gemm_conv_transpose2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: [usize; 2], padding: [usize; 2], out: [usize; 2]) -> FloatTensor<Self>;
    /// Its gradients of x, the weight and the bias from the output's, as `gemm_conv2d_grads`.
    fn gemm_conv_transpose2d_grads(
        _x: FloatTensor<Self>,
        _weight: FloatTensor<Self>,
        _grad: FloatTensor<Self>,
        _stride: [usize; 2],
        _padding: [usize; 2],
        _needed: [bool; 3],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        unreachable!("the backward step of a tracked operation calls the inner backend's")
    }
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let d = t.layout().shape();
    [d[0], d[1], d[2], d[3]]
}

/// Stands for a gradient nobody asked for.
fn empty() -> FlexTensor {
    tensor(vec![], [0])
}

fn geometry(x: &FlexTensor, weight: &FlexTensor, stride: [usize; 2], padding: [usize; 2]) -> ConvGeometry {
    ConvGeometry::new(dims4(x), dims4(weight), stride, padding).expect("shapes checked before the call")
}

/// A transposed convolution as the convolution it is the adjoint of: from
/// its output ([B, C_out, Ho, Wo]) to its input ([B, C_in, H, W]).
fn transposed_geometry(x: [usize; 4], weight: [usize; 4], stride: [usize; 2], padding: [usize; 2], out: [usize; 2]) -> Option<ConvGeometry> {
    let [b, c_in, h, w] = x;
    let [wc_in, c_out, kh, kw] = weight;
    let g = ConvGeometry::new([b, c_out, out[0], out[1]], [wc_in, c_out, kh, kw], stride, padding)?;
    (g.c_out == c_in && g.ho == h && g.wo == w).then_some(g)
}

impl GemmConv for Flex {
    fn gemm_conv2d(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, stride: [usize; 2], padding: [usize; 2]) -> FlexTensor {
        let (x, weight, bias) = (contiguous(x), contiguous(weight), contiguous(bias));
        let g = geometry(&x, &weight, stride, padding);
        tensor(g.forward(values(&x), values(&weight), Some(values(&bias))), [g.batch, g.c_out, g.ho, g.wo])
    }

    fn gemm_conv2d_grads(x: FlexTensor, weight: FlexTensor, grad: FlexTensor, stride: [usize; 2], padding: [usize; 2], needed: [bool; 3]) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, weight, grad) = (contiguous(x), contiguous(weight), contiguous(grad));
        let g = geometry(&x, &weight, stride, padding);
        let dx = needed[0].then(|| tensor(g.backward_x(values(&weight), values(&grad)), dims4(&x)));
        let params = (needed[1] || needed[2]).then(|| g.backward_params(values(&x), values(&grad)));
        let (dw, db) = params.map_or((None, None), |(dw, db)| (Some(tensor(dw, dims4(&weight))), Some(tensor(db, [g.c_out]))));
        (dx.unwrap_or_else(empty), dw.unwrap_or_else(empty), db.unwrap_or_else(empty))
    }

    fn gemm_conv_transpose2d(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, stride: [usize; 2], padding: [usize; 2], out: [usize; 2]) -> FlexTensor {
        let (x, weight, bias) = (contiguous(x), contiguous(weight), contiguous(bias));
        let g = transposed_geometry(dims4(&x), dims4(&weight), stride, padding, out).expect("shapes checked before the call");
        tensor(g.transposed(values(&x), values(&weight), Some(values(&bias))), [g.batch, g.c_in, g.h, g.w])
    }

    fn gemm_conv_transpose2d_grads(x: FlexTensor, weight: FlexTensor, grad: FlexTensor, stride: [usize; 2], padding: [usize; 2], needed: [bool; 3]) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, weight, grad) = (contiguous(x), contiguous(weight), contiguous(grad));
        let out = dims4(&grad);
        let g = transposed_geometry(dims4(&x), dims4(&weight), stride, padding, [out[2], out[3]]).expect("shapes checked before the call");
        // The convolution's forward pass and its weight gradient, with the roles of input and output swapped.
        let dx = needed[0].then(|| tensor(g.forward(values(&grad), values(&weight), None), dims4(&x)));
        let dw = needed[1].then(|| tensor(g.backward_params(values(&grad), values(&x)).0, dims4(&weight)));
        let db = needed[2].then(|| tensor(ConvGeometry::channel_sums(values(&grad), g.batch, g.c_in), [g.c_in]));
        (dx.unwrap_or_else(empty), dw.unwrap_or_else(empty), db.unwrap_or_else(empty))
    }
}

/// The backward step of either convolution: which one, and its stride and padding.
#[derive(Debug)]
struct GemmConvBackward {
    transposed: bool,
}

impl<B: Backend + GemmConv> Backward<B, 3> for GemmConvBackward {
    type State = (NodeId, NodeId, [usize; 2], [usize; 2]);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let [node_x, node_weight, node_bias] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x_state, weight_state, stride, padding) = ops.state;
        let x = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(x_state);
        let weight = checkpointer.retrieve_node_output::<B::FloatTensorPrimitive>(weight_state);
        let needed = [node_x.is_some(), node_weight.is_some(), node_bias.is_some()];
        let grads_of = if self.transposed { B::gemm_conv_transpose2d_grads } else { B::gemm_conv2d_grads };
        let (dx, dw, db) = grads_of(x, weight, grad, stride, padding, needed);
        for (node, g) in [(node_x, dx), (node_weight, dw), (node_bias, db)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

/// Runs `forward` on the inner backend and records the backward step
/// (the input and the weight kept for it) when any input is tracked.
fn tracked<B: Backend + GemmConv, C: CheckpointStrategy>(
    transposed: bool,
    [x, weight, bias]: [FloatTensor<Autodiff<B, C>>; 3],
    stride: [usize; 2],
    padding: [usize; 2],
    forward: impl FnOnce(B::FloatTensorPrimitive, B::FloatTensorPrimitive, B::FloatTensorPrimitive) -> B::FloatTensorPrimitive,
) -> FloatTensor<Autodiff<B, C>> {
    match (GemmConvBackward { transposed }).prepare::<C>([x.node(), weight.node(), bias.node()]).compute_bound().stateful() {
        OpsKind::Tracked(mut prep) => {
            let state = (prep.checkpoint(&x), prep.checkpoint(&weight), stride, padding);
            prep.finish(state, forward(x.into_primitive(), weight.into_primitive(), bias.into_primitive()))
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(x.into_primitive(), weight.into_primitive(), bias.into_primitive())),
    }
}

impl<B: Backend + GemmConv, C: CheckpointStrategy> GemmConv for Autodiff<B, C> {
    fn gemm_conv2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: [usize; 2], padding: [usize; 2]) -> FloatTensor<Self> {
        tracked::<B, C>(false, [x, weight, bias], stride, padding, |x, w, b| B::gemm_conv2d(x, w, b, stride, padding))
    }

    fn gemm_conv_transpose2d(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, stride: [usize; 2], padding: [usize; 2], out: [usize; 2]) -> FloatTensor<Self> {
        tracked::<B, C>(true, [x, weight, bias], stride, padding, |x, w, b| B::gemm_conv_transpose2d(x, w, b, stride, padding, out))
    }
}

/// `conv.forward(x)`, through genflow's kernels where they apply.
pub fn conv_transpose2d(conv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    let [_, _, h, w] = x.dims();
    let [kh, kw] = conv.kernel_size;
    let out = |size: usize, axis: usize| ((size - 1) * conv.stride[axis] + [kh, kw][axis] + conv.padding_out[axis]).checked_sub(2 * conv.padding[axis]);
    let fits = match (out(h, 0), out(w, 1)) {
        (Some(ho), Some(wo)) if conv.padding_out == [0, 0] => transposed_geometry(x.dims(), weight.dims(), conv.stride, conv.padding, [ho, wo]).map(|_| [ho, wo]),
        _ => None,
    };
    match (&conv.bias, fits) {
        (Some(bias), Some(out)) if on_flex_f32(&x) && conv.dilation == [1, 1] && conv.groups == 1 => {
            let y = <burn::backend::Dispatch as GemmConv>::gemm_conv_transpose2d(x.into_dispatch(), weight.into_dispatch(), bias.val().into_dispatch(), conv.stride, conv.padding, out);
            Tensor::from_dispatch(y)
        }
        _ => conv.forward(x),
    }
}

/// `conv.forward(x)`, through genflow's kernels where they apply.
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    let padding = match &conv.padding {
        PaddingConfig2d::Explicit(top, left, bottom, right) if top == bottom && left == right => Some([*top, *left]),
        PaddingConfig2d::Valid => Some([0, 0]),
        _ => None,
    };
    let fits = ConvGeometry::new(x.dims(), weight.dims(), conv.stride, padding.unwrap_or([0, 0])).is_some();
    match (&conv.bias, padding) {
        (Some(bias), Some(padding)) if on_flex_f32(&x) && fits && conv.dilation == [1, 1] && conv.groups == 1 => {
            let y = <burn::backend::Dispatch as GemmConv>::gemm_conv2d(x.into_dispatch(), weight.into_dispatch(), bias.val().into_dispatch(), conv.stride, padding);
            Tensor::from_dispatch(y)
        }
        _ => conv.forward(x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
    use burn::tensor::Distribution;

    fn close(a: Tensor<4>, b: Tensor<4>, what: &str) {
        crate::nn::flex_slices::assert_close(a, b, 1e-4, what);
    }

    fn flat<const D: usize>(t: Tensor<D>) -> Tensor<4> {
        let n = t.shape().num_elements();
        t.reshape([1, 1, 1, n])
    }

    /// The same output and the same gradients of the input, the weight and
    /// the bias as burn's own convolution, through a loss that weights
    /// every output differently.
    fn agrees(x: Tensor<4>, ours: impl Fn(Tensor<4>) -> Tensor<4>, burns: impl Fn(Tensor<4>) -> Tensor<4>, params: impl Fn(&burn::tensor::Gradients) -> Vec<Tensor<4>>, what: &str) {
        let x = x.require_grad();
        let (y, y_ref) = (ours(x.clone()), burns(x.clone()));
        close(y.clone(), y_ref.clone(), &format!("{what} output"));
        let weights = Tensor::random(y.dims(), Distribution::Uniform(-1.0, 1.0), &y.device());
        let grads = (y * weights.clone()).sum().backward();
        let grads_ref = (y_ref * weights).sum().backward();
        close(x.grad(&grads).unwrap().into(), x.grad(&grads_ref).unwrap().into(), &format!("{what} input gradient"));
        for (i, (g, r)) in params(&grads).into_iter().zip(params(&grads_ref)).enumerate() {
            close(g, r, &format!("{what} parameter {i} gradient"));
        }
    }

    #[test]
    fn conv2d_matches_burns_forward_and_backward() {
        let (_seeded, device) = super::super::seeded_for_test(5);
        let device = device.autodiff();
        for (c_in, c_out, k, stride, pad, size) in [(3, 8, 3, 1, 1, 9), (4, 6, 3, 2, 1, 8), (5, 7, 1, 1, 0, 6)] {
            let conv = Conv2dConfig::new([c_in, c_out], [k, k]).with_stride([stride, stride]).with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad)).init(&device);
            let x = Tensor::random([3, c_in, size, size], Distribution::Uniform(-1.0, 1.0), &device);
            let params = |g: &burn::tensor::Gradients| vec![flat(conv.weight.grad(g).unwrap().into()), flat(conv.bias.as_ref().unwrap().grad(g).unwrap().into())];
            agrees(x, |x| conv2d(&conv, x), |x| conv.forward(x), params, &format!("conv {c_in}->{c_out} k{k} s{stride}"));
        }
    }

    /// A frozen convolution (the motion stage's spatial layers) passes the
    /// input's gradient on and gives its weight none.
    #[test]
    fn a_frozen_convolution_gives_only_the_input_its_gradient() {
        use burn::module::Module;
        let (_seeded, device) = super::super::seeded_for_test(7);
        let device = device.autodiff();
        let conv = Conv2dConfig::new([3, 4], [3, 3]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init(&device).no_grad();
        let x = Tensor::random([20, 3, 4, 4], Distribution::Uniform(-1.0, 1.0), &device).require_grad();
        let grads = conv2d(&conv, x.clone()).sum().backward();
        let grads_ref = conv.forward(x.clone()).sum().backward();
        assert!(conv.weight.grad(&grads).is_none() && conv.bias.as_ref().unwrap().grad(&grads).is_none());
        close(x.grad(&grads).unwrap().into(), x.grad(&grads_ref).unwrap().into(), "input gradient through a frozen convolution");
    }

    #[test]
    fn conv_transpose2d_matches_burns_forward_and_backward() {
        let (_seeded, device) = super::super::seeded_for_test(6);
        let device = device.autodiff();
        for (c_in, c_out, k, stride, pad, size) in [(4, 3, 4, 2, 1, 5), (2, 5, 3, 1, 1, 6)] {
            let conv = ConvTranspose2dConfig::new([c_in, c_out], [k, k]).with_stride([stride, stride]).with_padding([pad, pad]).init(&device);
            let x = Tensor::random([2, c_in, size, size], Distribution::Uniform(-1.0, 1.0), &device);
            let params = |g: &burn::tensor::Gradients| vec![flat(conv.weight.grad(g).unwrap().into()), flat(conv.bias.as_ref().unwrap().grad(g).unwrap().into())];
            agrees(x, |x| conv_transpose2d(&conv, x), |x| conv.forward(x), params, &format!("transposed conv {c_in}->{c_out} k{k} s{stride}"));
        }
    }
}
