//! The flow autoencoder: a KL autoencoder in the style of Stable
//! Diffusion's, on one flow frame (3 x H x W: u, v normalised to [-1, 1],
//! visibility), downsampling by 2^levels to a small latent (4 x 4 x 4 for
//! 32 x 32 and three levels). Loss: reconstruction + kl_weight * KL.

use burn::module::Module;
use burn::nn::conv::{Conv2d, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::GroupNorm;
use burn::tensor::{Device, Distribution, Tensor};
use serde::{Deserialize, Serialize};

use crate::nn::{conv2d, conv3x3, conv_transpose2d, group_norm, group_norm_forward, silu, ResBlock};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutoencoderConfig {
    /// Channels of the first level; each further level doubles up to 4x.
    pub channels: usize,
    /// Halvings of the spatial size (3: 32 -> 4).
    pub levels: usize,
    /// Latent channels.
    pub latent_channels: usize,
    pub kl_weight: f64,
    /// The reconstruction term: `l1` (Stable Diffusion's autoencoder) or
    /// `l2` (mean squared error, the default of older configs).
    #[serde(default)]
    pub reconstruction: Reconstruction,
    /// How the decoder doubles its resolution.
    #[serde(default)]
    pub upsample: Upsample,
    /// A GroupNorm before the last convolution of the encoder and of the
    /// decoder, as Stable Diffusion's autoencoder has (the default of
    /// earlier configs). A flow frame is close to one displacement over
    /// the whole grid; a group norm maps such a field to the same unit
    /// pattern whatever its size, so the magnitude has to be rebuilt from
    /// edges, and late frames (the largest displacements) decode toward
    /// the average one. `false`: no norm there, the residual path carries
    /// the displacement to the output.
    #[serde(default = "yes")]
    pub out_norm: bool,
}

fn yes() -> bool {
    true
}

/// The decoder's upsampling.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Upsample {
    /// A stride-2 4 x 4 transposed convolution (the default of earlier configs).
    #[default]
    Transposed,
    /// Nearest-neighbour doubling, then a 3 x 3 convolution, as Stable
    /// Diffusion's decoder does: a plain convolution instead of a
    /// transposed one, and no checkerboard pattern from uneven overlaps.
    Nearest,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Reconstruction {
    L1,
    #[default]
    L2,
}

#[derive(Module, Debug)]
pub struct Encoder {
    pub conv_in: Conv2d,
    pub blocks: Vec<ResBlock>,
    pub downs: Vec<Conv2d>,
    pub mid: ResBlock,
    pub norm_out: Option<GroupNorm>,
    pub conv_out: Conv2d,
}

#[derive(Module, Debug)]
pub struct Decoder {
    pub conv_in: Conv2d,
    pub mid: ResBlock,
    /// One per level with `Upsample::Transposed`, else empty.
    pub ups: Vec<ConvTranspose2d>,
    /// One per level with `Upsample::Nearest`, else empty.
    pub up_convs: Vec<Conv2d>,
    pub blocks: Vec<ResBlock>,
    pub norm_out: Option<GroupNorm>,
    pub conv_out: Conv2d,
}

#[derive(Module, Debug)]
pub struct Autoencoder {
    pub encoder: Encoder,
    pub decoder: Decoder,
    pub latent_channels: usize,
}

/// The parts of one autoencoder pass that the loss needs.
pub struct AutoencoderOutput {
    pub reconstruction: Tensor<4>,
    pub mean: Tensor<4>,
    pub logvar: Tensor<4>,
}

impl AutoencoderConfig {
    fn width(&self, level: usize) -> usize {
        self.channels * (1 << level.min(2))
    }

    pub fn init(&self, device: &Device) -> Autoencoder {
        let c = |l| self.width(l);
        let top = c(self.levels);
        let encoder = Encoder {
            conv_in: conv3x3(3, c(0), 1, device),
            blocks: (0..self.levels).map(|l| ResBlock::new(c(l), c(l + 1), 0, device)).collect(),
            downs: (0..self.levels).map(|l| conv3x3(c(l + 1), c(l + 1), 2, device)).collect(),
            mid: ResBlock::new(top, top, 0, device),
            norm_out: self.out_norm.then(|| group_norm(top, device)),
            conv_out: conv3x3(top, 2 * self.latent_channels, 1, device),
        };
        let decoder = Decoder {
            conv_in: conv3x3(self.latent_channels, top, 1, device),
            mid: ResBlock::new(top, top, 0, device),
            ups: (0..self.levels)
                .rev()
                .filter(|_| self.upsample == Upsample::Transposed)
                .map(|l| ConvTranspose2dConfig::new([c(l + 1), c(l + 1)], [4, 4]).with_stride([2, 2]).with_padding([1, 1]).init(device))
                .collect(),
            up_convs: (0..self.levels).rev().filter(|_| self.upsample == Upsample::Nearest).map(|l| conv3x3(c(l + 1), c(l + 1), 1, device)).collect(),
            blocks: (0..self.levels).rev().map(|l| ResBlock::new(c(l + 1), c(l), 0, device)).collect(),
            norm_out: self.out_norm.then(|| group_norm(c(0), device)),
            conv_out: conv3x3(c(0), 3, 1, device),
        };
        Autoencoder { encoder, decoder, latent_channels: self.latent_channels }
    }
}

impl Encoder {
    /// [B, 3, H, W] -> (mean, logvar), each [B, z, H / 2^levels, W / 2^levels].
    pub fn forward(&self, x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let mut h = conv2d(&self.conv_in, x);
        for (block, down) in self.blocks.iter().zip(&self.downs) {
            h = conv2d(down, block.forward(h, None));
        }
        let h = conv2d(&self.conv_out, silu(normed(&self.norm_out, self.mid.forward(h, None))));
        let z = h.dims()[1] / 2;
        let mean = h.clone().narrow(1, 0, z);
        let logvar = h.narrow(1, z, z).clamp(-30.0, 20.0);
        (mean, logvar)
    }
}

impl Decoder {
    pub fn forward(&self, z: Tensor<4>) -> Tensor<4> {
        let mut h = self.mid.forward(conv2d(&self.conv_in, z), None);
        for (i, block) in self.blocks.iter().enumerate() {
            let up = match (self.ups.get(i), self.up_convs.get(i)) {
                (Some(t), _) => conv_transpose2d(t, h),
                (None, Some(conv)) => conv2d(conv, nearest_doubled(h)),
                (None, None) => unreachable!("one upsampling per level"),
            };
            h = block.forward(up, None);
        }
        conv2d(&self.conv_out, silu(normed(&self.norm_out, h)))
    }
}

fn normed(norm: &Option<GroupNorm>, x: Tensor<4>) -> Tensor<4> {
    match norm {
        Some(n) => group_norm_forward(n, x),
        None => x,
    }
}

/// [B, C, H, W] -> [B, C, 2H, 2W], each value repeated over a 2 x 2 block.
fn nearest_doubled(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1]).expand([b, c, h, 2, w, 2]).reshape([b, c, 2 * h, 2 * w])
}

impl Autoencoder {
    /// Encodes to the latent mean (deterministic, for the diffusion model).
    pub fn encode(&self, x: Tensor<4>) -> Tensor<4> {
        self.encoder.forward(x).0
    }

    pub fn decode(&self, z: Tensor<4>) -> Tensor<4> {
        self.decoder.forward(z)
    }

    /// A training pass: sample the latent with the reparameterisation trick.
    pub fn forward(&self, x: Tensor<4>) -> AutoencoderOutput {
        let (mean, logvar) = self.encoder.forward(x);
        let noise = Tensor::random(mean.dims(), Distribution::Normal(0.0, 1.0), &mean.device());
        let z = mean.clone() + noise * logvar.clone().mul_scalar(0.5).exp();
        AutoencoderOutput { reconstruction: self.decoder.forward(z), mean, logvar }
    }

    /// Mean squared reconstruction error + kl_weight * KL(q(z|x) || N(0, I)),
    /// the KL averaged per latent element.
    pub fn loss(&self, x: Tensor<4>, cfg: &AutoencoderConfig) -> (Tensor<1>, AutoencoderOutput) {
        let out = self.forward(x.clone());
        let diff = out.reconstruction.clone() - x;
        let recon = match cfg.reconstruction {
            Reconstruction::L1 => diff.abs().mean(),
            Reconstruction::L2 => diff.powi_scalar(2).mean(),
        };
        let kl = (out.mean.clone().powi_scalar(2) + out.logvar.clone().exp() - out.logvar.clone() - 1.0).mean().mul_scalar(0.5);
        (recon + kl.mul_scalar(cfg.kl_weight as f32), out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamWConfig, GradientsParams};

    fn config() -> AutoencoderConfig {
        AutoencoderConfig { channels: 8, levels: 3, latent_channels: 4, kl_weight: 1e-6, reconstruction: Reconstruction::L1, upsample: Upsample::Transposed, out_norm: true }
    }

    #[test]
    fn nearest_doubling_repeats_each_value_over_a_block() {
        let (_seeded, device) = crate::nn::seeded_for_test(2);
        let x = Tensor::<4>::from_data(burn::tensor::TensorData::new(vec![1f32, 2.0, 3.0, 4.0], [1, 1, 2, 2]), &device);
        let got: Vec<f32> = nearest_doubled(x).into_data().convert::<f32>().try_into_vec().unwrap();
        assert_eq!(got, vec![1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0, 3.0, 3.0, 4.0, 4.0]);
    }

    #[test]
    fn shapes_follow_the_levels() {
        let (_seeded, device) = crate::nn::seeded_for_test(0);
        for (upsample, out_norm) in [(Upsample::Transposed, true), (Upsample::Nearest, true), (Upsample::Transposed, false)] {
            let ae = AutoencoderConfig { upsample, out_norm, ..config() }.init(&device);
            assert_eq!((ae.encoder.norm_out.is_some(), ae.decoder.norm_out.is_some()), (out_norm, out_norm));
            let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Uniform(-1.0, 1.0), &device);
            let z = ae.encode(x.clone());
            assert_eq!(z.dims(), [2, 4, 4, 4]);
            assert_eq!(ae.decode(z).dims(), [2, 3, 32, 32], "{upsample:?}");
        }
    }

    #[test]
    fn a_few_steps_on_a_fixed_batch_lower_the_loss() {
        // Both reconstruction terms; L1 falls more slowly on random targets.
        for (reconstruction, steps, factor) in [(Reconstruction::L2, 15, 0.8), (Reconstruction::L1, 40, 0.9)] {
            let (_seeded, device) = crate::nn::seeded_for_test(1);
            let device = device.autodiff();
            let cfg = AutoencoderConfig { reconstruction, ..config() };
            let mut ae = cfg.init(&device);
            let x = Tensor::<4>::random([4, 3, 32, 32], Distribution::Uniform(-1.0, 1.0), &device);
            let mut opt = AdamWConfig::new().init();
            let first: f32 = ae.loss(x.clone(), &cfg).0.into_scalar();
            let mut last = first;
            for _ in 0..steps {
                let (loss, _) = ae.loss(x.clone(), &cfg);
                last = loss.clone().into_scalar();
                let grads = GradientsParams::from_grads(loss.backward(), &ae);
                ae = opt.step(2e-3, ae, grads);
            }
            assert!(last < first * factor, "{reconstruction:?} loss {first} -> {last}");
        }
    }

    #[test]
    fn without_the_output_norm_uniform_fields_keep_their_size() {
        // Flow frames are close to one displacement over the grid; fields
        // of eight sizes, the same training for both variants.
        let sizes: Vec<f32> = (0..8).map(|i| -1.4 + 0.4 * i as f32).collect();
        let field: Vec<f32> = sizes.iter().flat_map(|&d| [vec![d; 1024], vec![-0.5 * d; 1024], vec![1.0; 1024]].concat()).collect();
        let mut errors = Vec::new();
        for out_norm in [true, false] {
            let (_seeded, device) = crate::nn::seeded_for_test(3);
            let device = device.autodiff();
            let cfg = AutoencoderConfig { out_norm, ..config() };
            let mut ae = cfg.init(&device);
            let x = Tensor::<4>::from_data(burn::tensor::TensorData::new(field.clone(), [8, 3, 32, 32]), &device);
            let mut opt = AdamWConfig::new().init();
            for _ in 0..STEPS {
                let (loss, _) = ae.loss(x.clone(), &cfg);
                let grads = GradientsParams::from_grads(loss.backward(), &ae);
                ae = opt.step(2e-3, ae, grads);
            }
            let out: Vec<f32> = ae.decode(ae.encode(x.clone())).into_data().convert::<f32>().try_into_vec().unwrap();
            // The u channel's mean error over each field.
            let err = sizes.iter().enumerate().map(|(i, &d)| (out[i * 3072..i * 3072 + 1024].iter().sum::<f32>() / 1024.0 - d).abs()).sum::<f32>() / 8.0;
            errors.push(err);
        }
        assert!(errors[1] < 0.5 * errors[0], "mean u error with the output norm {}, without {}", errors[0], errors[1]);
    }
}

#[cfg(test)]
const STEPS: usize = 60;
