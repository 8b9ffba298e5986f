//! A convolutional residual block (GroupNorm, SiLU, 3x3 conv, twice) with
//! an optional additive embedding (the diffusion timestep) between the two
//! convolutions, and a 1x1 skip when the width changes.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor};

use super::{conv2d, group_norm_forward, silu};

#[derive(Module, Debug)]
pub struct ResBlock {
    pub norm1: GroupNorm,
    pub conv1: Conv2d,
    pub embed: Option<Linear>,
    pub norm2: GroupNorm,
    pub conv2: Conv2d,
    pub skip: Option<Conv2d>,
}

/// A 3x3 convolution that keeps the size (stride 1) or halves it (stride 2).
pub fn conv3x3(c_in: usize, c_out: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [3, 3]).with_stride([stride, stride]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init(device)
}

/// GroupNorm with up to 8 groups that divide the width.
pub fn group_norm(channels: usize, device: &Device) -> GroupNorm {
    let groups = (1..=8).rev().find(|g| channels % g == 0).unwrap_or(1);
    GroupNormConfig::new(groups, channels).init(device)
}

impl ResBlock {
    /// `embed_dim`: width of the embedding added inside the block (0: none).
    pub fn new(c_in: usize, c_out: usize, embed_dim: usize, device: &Device) -> Self {
        Self {
            norm1: group_norm(c_in, device),
            conv1: conv3x3(c_in, c_out, 1, device),
            embed: (embed_dim > 0).then(|| LinearConfig::new(embed_dim, c_out).init(device)),
            norm2: group_norm(c_out, device),
            conv2: conv3x3(c_out, c_out, 1, device),
            skip: (c_in != c_out).then(|| Conv2dConfig::new([c_in, c_out], [1, 1]).init(device)),
        }
    }

    /// x: [B, C, H, W]; emb: [B, embed_dim] when the block has one.
    pub fn forward(&self, x: Tensor<4>, emb: Option<Tensor<2>>) -> Tensor<4> {
        let mut h = conv2d(&self.conv1, silu(group_norm_forward(&self.norm1, x.clone())));
        if let (Some(lin), Some(e)) = (&self.embed, emb) {
            h = h + lin.forward(silu(e)).unsqueeze_dim::<3>(2).unsqueeze_dim::<4>(3);
        }
        let h = conv2d(&self.conv2, silu(group_norm_forward(&self.norm2, h)));
        let skip = match &self.skip {
            Some(s) => conv2d(s, x),
            None => x,
        };
        skip + h
    }
}
