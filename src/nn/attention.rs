//! Multi-head attention whose q/k/v/out projections are LoRA-capable.
//! Self-attention when no context is given, cross-attention otherwise.

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use super::attention_kernel::multi_head_attention;
use super::{LoraLinear, LoraLinearConfig};

#[derive(Module, Debug)]
pub struct Attention {
    pub q: LoraLinear,
    pub k: LoraLinear,
    pub v: LoraLinear,
    pub out: LoraLinear,
    pub heads: usize,
}

#[derive(Clone, Debug)]
pub struct AttentionConfig {
    pub dim: usize,
    /// Width of the context (= dim for self-attention).
    pub context_dim: usize,
    pub heads: usize,
    pub lora_rank: usize,
    pub lora_alpha: f32,
    /// Zero-initialise the output projection (the block starts as a no-op).
    pub zero_out: bool,
}

impl AttentionConfig {
    pub fn new(dim: usize, heads: usize) -> Self {
        Self { dim, context_dim: dim, heads, lora_rank: 0, lora_alpha: 1.0, zero_out: false }
    }
    pub fn with_context(mut self, context_dim: usize) -> Self {
        self.context_dim = context_dim;
        self
    }
    pub fn with_lora(mut self, rank: usize, alpha: f32) -> Self {
        self.lora_rank = rank;
        self.lora_alpha = alpha;
        self
    }
    pub fn with_zero_out(mut self) -> Self {
        self.zero_out = true;
        self
    }

    pub fn init(&self, device: &Device) -> Attention {
        assert!(self.dim % self.heads == 0, "attention width {} is not a multiple of {} heads", self.dim, self.heads);
        let proj = |d_in: usize, bias: bool| LoraLinearConfig::new(d_in, self.dim).with_bias(bias).with_rank(self.lora_rank, self.lora_alpha);
        let mut out = proj(self.dim, true);
        if self.zero_out {
            out = out.zero_init();
        }
        Attention {
            q: proj(self.dim, false).init(device),
            k: proj(self.context_dim, false).init(device),
            v: proj(self.context_dim, false).init(device),
            out: out.init(device),
            heads: self.heads,
        }
    }
}

impl Attention {
    /// x: [B, L, dim]; context: [B, M, context_dim] (None: attend to x).
    pub fn forward(&self, x: Tensor<3>, context: Option<Tensor<3>>) -> Tensor<3> {
        match context {
            Some(ctx) => self.forward_shared(x, ctx, 1),
            None => self.forward_shared(x.clone(), x, 1),
        }
    }

    /// Cross-attention of groups of `per_context` query rows to one context
    /// each: x: [B * per_context, L, dim]; context: [B, M, context_dim]. The
    /// same as repeating each context `per_context` times, but the keys and
    /// values are projected once per context (a video's frames share their
    /// conditioning, and projecting it for every frame was most of the
    /// denoiser's work), and a context's frames attend as one sequence of
    /// per_context * L queries (each query's softmax is its own, so this is
    /// the same), which needs no copies of the keys and values.
    pub fn forward_shared(&self, x: Tensor<3>, context: Tensor<3>, per_context: usize) -> Tensor<3> {
        let [n, l, d] = x.dims();
        let b = context.dims()[0];
        assert_eq!(n, b * per_context, "{n} query rows for {b} contexts of {per_context}");
        let q = self.q.forward(x).reshape([b, per_context * l, d]);
        let y = multi_head_attention(q, self.k.forward(context.clone()), self.v.forward(context), self.heads);
        self.out.forward(y.reshape([n, l, d]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn self_and_cross_attention_keep_the_query_shape() {
        let (_seeded, device) = crate::nn::seeded_for_test(5);
        let x = Tensor::<3>::random([2, 7, 16], Distribution::Normal(0.0, 1.0), &device);
        let ctx = Tensor::<3>::random([2, 3, 12], Distribution::Normal(0.0, 1.0), &device);
        let selfa = AttentionConfig::new(16, 4).init(&device);
        assert_eq!(selfa.forward(x.clone(), None).dims(), [2, 7, 16]);
        let cross = AttentionConfig::new(16, 4).with_context(12).with_lora(2, 2.0).init(&device);
        assert_eq!(cross.forward(x.clone(), Some(ctx.clone())).dims(), [2, 7, 16]);
        // Attention over a context of one token returns that token's value for every query.
        let one = ctx.slice([0..2, 0..1, 0..12]);
        let y = cross.forward(x, Some(one.clone()));
        let expected = cross.out.forward(cross.v.forward(one)).repeat_dim(1, 7);
        let diff: f32 = (y - expected).abs().max().into_scalar();
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn a_shared_context_attends_as_its_repeated_copies() {
        let (_seeded, device) = crate::nn::seeded_for_test(6);
        let (b, f) = (2, 3);
        let x = Tensor::<3>::random([b * f, 5, 16], Distribution::Normal(0.0, 1.0), &device);
        let ctx = Tensor::<3>::random([b, 4, 12], Distribution::Normal(0.0, 1.0), &device);
        let cross = AttentionConfig::new(16, 4).with_context(12).with_lora(2, 2.0).init(&device);
        let repeated = ctx.clone().unsqueeze_dim::<4>(1).repeat_dim(1, f).reshape([b * f, 4, 12]);
        let diff: f32 = (cross.forward_shared(x.clone(), ctx, f) - cross.forward(x, Some(repeated))).abs().max().into_scalar();
        assert!(diff < 1e-5, "{diff}");
    }
}
