//! An AnimateDiff motion module: temporal self-attention over the T frames
//! at every spatial position, with sinusoidal frame-position encoding and a
//! zero-initialised output projection, as a residual. At initialisation it
//! is the identity, so inserting it leaves a trained spatial UNet unchanged.

use burn::module::Module;
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::tensor::{Device, Tensor};

use crate::nn::{sinusoidal_tensor, Attention, AttentionConfig};

#[derive(Module, Debug)]
pub struct MotionModule {
    pub norm: LayerNorm,
    pub attention: Attention,
    pub channels: usize,
    pub max_frames: usize,
}

#[derive(Clone, Debug)]
pub struct MotionModuleConfig {
    pub channels: usize,
    pub heads: usize,
    /// Longest sequence the position encoding covers (48 in AnimateDiff).
    pub max_frames: usize,
}

impl MotionModuleConfig {
    pub fn new(channels: usize, heads: usize) -> Self {
        Self { channels, heads, max_frames: 48 }
    }

    pub fn init(&self, device: &Device) -> MotionModule {
        MotionModule {
            norm: LayerNormConfig::new(self.channels).init(device),
            attention: AttentionConfig::new(self.channels, self.heads).with_zero_out().init(device),
            channels: self.channels,
            max_frames: self.max_frames,
        }
    }
}

impl MotionModule {
    /// x: [B, T, C, H, W] -> the same shape.
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let [b, t, c, h, w] = x.dims();
        assert!(t <= self.max_frames, "{t} frames exceed the motion module's {}", self.max_frames);
        // [B, T, C, H, W] -> [B*H*W, T, C]
        let seq = x.clone().permute([0, 3, 4, 1, 2]).reshape([b * h * w, t, c]);
        let positions: Vec<f32> = (0..t).map(|i| i as f32).collect();
        let pe = sinusoidal_tensor(&positions, c, &x.device()).unsqueeze_dim::<3>(0);
        let y = self.attention.forward(self.norm.forward(seq + pe), None);
        let y = y.reshape([b, h, w, t, c]).permute([0, 3, 4, 1, 2]);
        x + y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn a_fresh_motion_module_is_the_identity() {
        let (_seeded, device) = crate::nn::seeded_for_test(2);
        let m = MotionModuleConfig::new(16, 4).init(&device);
        let x = Tensor::<5>::random([2, 5, 16, 3, 3], Distribution::Normal(0.0, 1.0), &device);
        let y = m.forward(x.clone());
        assert_eq!(y.dims(), [2, 5, 16, 3, 3]);
        let diff: f32 = (y - x).abs().max().into_scalar();
        assert_eq!(diff, 0.0);
    }
}
