//! The denoiser: a UNet applied to every latent frame (residual blocks with
//! the timestep embedding, transformer blocks of spatial self-attention and
//! cross-attention to the condition tokens, down and up paths with skips),
//! with an AnimateDiff motion module after the blocks at every resolution.
//! LoRA adapters sit on the spatial attention's q/k/v/out projections.

use burn::module::Module;
use burn::nn::conv::{Conv2d, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{GroupNorm, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::{MotionModule, MotionModuleConfig};
use crate::nn::{conv2d, conv3x3, conv_transpose2d, gelu, group_norm, group_norm_forward, silu, sinusoidal_tensor, Attention, AttentionConfig, LoraLinear, ResBlock};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UNetConfig {
    /// Channels at the top resolution.
    pub channels: usize,
    /// Channel multiplier per resolution, top first (its length is the number of resolutions).
    pub multipliers: Vec<usize>,
    pub heads: usize,
    /// Heads of the motion modules' temporal attention (AnimateDiff: 8).
    pub motion_heads: usize,
    /// LoRA rank on the spatial attention projections (the paper: 128; 0 = none).
    pub lora_rank: usize,
    pub lora_alpha: f32,
}

#[derive(Module, Debug)]
pub struct TransformerBlock {
    pub norm1: LayerNorm,
    pub self_attention: Attention,
    pub norm2: LayerNorm,
    pub cross_attention: Attention,
    pub norm3: LayerNorm,
    pub ff_in: Linear,
    pub ff_out: Linear,
}

#[derive(Module, Debug)]
pub struct Level {
    pub res: ResBlock,
    pub transformer: TransformerBlock,
    pub motion: MotionModule,
}

#[derive(Module, Debug)]
pub struct UNet {
    pub time_in: Linear,
    pub time_out: Linear,
    pub conv_in: Conv2d,
    pub down: Vec<Level>,
    pub downsample: Vec<Conv2d>,
    pub mid: Level,
    pub up: Vec<Level>,
    pub upsample: Vec<ConvTranspose2d>,
    pub norm_out: GroupNorm,
    pub conv_out: Conv2d,
    pub channels: usize,
}

impl UNetConfig {
    pub fn init(&self, latent_channels: usize, context_dim: usize, device: &Device) -> UNet {
        let c = |i: usize| self.channels * self.multipliers[i];
        let e = 4 * self.channels;
        let levels = self.multipliers.len();
        let attention = |dim: usize, ctx: usize| AttentionConfig::new(dim, self.heads).with_context(ctx).with_lora(self.lora_rank, self.lora_alpha).init(device);
        let level = |c_in: usize, c_out: usize| Level {
            res: ResBlock::new(c_in, c_out, e, device),
            transformer: TransformerBlock {
                norm1: LayerNormConfig::new(c_out).init(device),
                self_attention: attention(c_out, c_out),
                norm2: LayerNormConfig::new(c_out).init(device),
                cross_attention: attention(c_out, context_dim),
                norm3: LayerNormConfig::new(c_out).init(device),
                ff_in: LinearConfig::new(c_out, 4 * c_out).init(device),
                ff_out: LinearConfig::new(4 * c_out, c_out).init(device),
            },
            motion: MotionModuleConfig::new(c_out, self.motion_heads).init(device),
        };
        UNet {
            time_in: LinearConfig::new(self.channels, e).init(device),
            time_out: LinearConfig::new(e, e).init(device),
            conv_in: conv3x3(latent_channels, c(0), 1, device),
            down: (0..levels).map(|i| level(if i == 0 { c(0) } else { c(i - 1) }, c(i))).collect(),
            downsample: (0..levels - 1).map(|i| conv3x3(c(i), c(i), 2, device)).collect(),
            mid: level(c(levels - 1), c(levels - 1)),
            up: (0..levels).map(|i| level(2 * c(i), c(i))).collect(),
            upsample: (1..levels).map(|i| ConvTranspose2dConfig::new([c(i), c(i - 1)], [4, 4]).with_stride([2, 2]).with_padding([1, 1]).init(device)).collect(),
            norm_out: group_norm(c(0), device),
            conv_out: conv3x3(c(0), latent_channels, 1, device),
            channels: self.channels,
        }
    }
}

impl TransformerBlock {
    /// x: [N, C, H, W] (N = B * frames); context: [B, M, D], one per item.
    fn forward(&self, x: Tensor<4>, context: Tensor<3>, frames: usize) -> Tensor<4> {
        let [n, c, h, w] = x.dims();
        let t = x.clone().reshape([n, c, h * w]).swap_dims(1, 2);
        let t = t.clone() + self.self_attention.forward(self.norm1.forward(t), None);
        let t = t.clone() + self.cross_attention.forward_shared(self.norm2.forward(t), context, frames);
        let t = t.clone() + self.ff_out.forward(gelu(self.ff_in.forward(self.norm3.forward(t))));
        t.swap_dims(1, 2).reshape([n, c, h, w])
    }
}

impl Level {
    fn forward(&self, x: Tensor<4>, emb: Tensor<2>, context: Tensor<3>, batch: usize, motion: bool) -> Tensor<4> {
        let n = x.dims()[0];
        let h = self.transformer.forward(self.res.forward(x, Some(emb)), context, n / batch);
        if !motion {
            return h;
        }
        let [n, c, hh, ww] = h.dims();
        self.motion.forward(h.reshape([batch, n / batch, c, hh, ww])).reshape([n, c, hh, ww])
    }
}

impl UNet {
    /// Predicted noise for latents x [B, T, C, h, w] at timesteps t (one per
    /// item), under context [B, M, D] (one per item, shared by its frames in
    /// the cross-attention). Without `motion`, frames are
    /// denoised independently (the spatial stage).
    pub fn forward(&self, x: Tensor<5>, t: &[usize], context: Tensor<3>, motion: bool) -> Tensor<5> {
        self.forward_with(x, t, context, None, motion)
    }

    /// `forward` with an embedding per item ([B, 4 * channels]) added to
    /// the timestep embedding of each of its frames.
    pub fn forward_with(&self, x: Tensor<5>, t: &[usize], context: Tensor<3>, embedding: Option<Tensor<2>>, motion: bool) -> Tensor<5> {
        let [b, f, c, h, w] = x.dims();
        let device = x.device();
        let ts: Vec<f32> = t.iter().flat_map(|&t| std::iter::repeat_n(t as f32, f)).collect();
        let mut emb = self.time_out.forward(silu(self.time_in.forward(sinusoidal_tensor(&ts, self.channels, &device))));
        if let Some(e) = embedding {
            let width = e.dims()[1];
            emb = emb + e.unsqueeze_dim::<3>(1).expand([b, f, width]).reshape([b * f, width]);
        }
        let mut hid = conv2d(&self.conv_in, x.reshape([b * f, c, h, w]));
        let mut skips = Vec::new();
        for (i, level) in self.down.iter().enumerate() {
            hid = level.forward(hid, emb.clone(), context.clone(), b, motion);
            skips.push(hid.clone());
            if let Some(ds) = self.downsample.get(i) {
                hid = conv2d(ds, hid);
            }
        }
        hid = self.mid.forward(hid, emb.clone(), context.clone(), b, motion);
        for i in (0..self.up.len()).rev() {
            let skip = skips.pop().expect("one skip per level");
            hid = self.up[i].forward(Tensor::cat(vec![hid, skip], 1), emb.clone(), context.clone(), b, motion);
            if i > 0 {
                hid = conv_transpose2d(&self.upsample[i - 1], hid);
            }
        }
        let out = conv2d(&self.conv_out, silu(group_norm_forward(&self.norm_out, hid)));
        out.reshape([b, f, c, h, w])
    }

    /// Freezes everything but the motion modules and the LoRA adapters
    /// (the `motion` stage: the spatial base stays as trained).
    pub fn freeze_spatial(self) -> Self {
        let freeze_level = |l: Level| Level {
            res: l.res.no_grad(),
            transformer: TransformerBlock {
                norm1: l.transformer.norm1.no_grad(),
                self_attention: freeze_attention(l.transformer.self_attention),
                norm2: l.transformer.norm2.no_grad(),
                cross_attention: freeze_attention(l.transformer.cross_attention),
                norm3: l.transformer.norm3.no_grad(),
                ff_in: l.transformer.ff_in.no_grad(),
                ff_out: l.transformer.ff_out.no_grad(),
            },
            motion: l.motion,
        };
        UNet {
            time_in: self.time_in.no_grad(),
            time_out: self.time_out.no_grad(),
            conv_in: self.conv_in.no_grad(),
            down: self.down.into_iter().map(freeze_level).collect(),
            downsample: self.downsample.into_iter().map(|c| c.no_grad()).collect(),
            mid: freeze_level(self.mid),
            up: self.up.into_iter().map(freeze_level).collect(),
            upsample: self.upsample.into_iter().map(|c| c.no_grad()).collect(),
            norm_out: self.norm_out.no_grad(),
            conv_out: self.conv_out.no_grad(),
            channels: self.channels,
        }
    }
}

fn freeze_lora(l: LoraLinear) -> LoraLinear {
    LoraLinear { base: l.base.no_grad(), ..l }
}

fn freeze_attention(a: Attention) -> Attention {
    Attention { q: freeze_lora(a.q), k: freeze_lora(a.k), v: freeze_lora(a.v), out: freeze_lora(a.out), heads: a.heads }
}
