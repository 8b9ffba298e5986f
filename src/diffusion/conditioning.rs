//! The conditions of the flow model, each its own module so that pretrained
//! weights could be loaded into it later: genflow's tokenizer and small text
//! encoder (CLIP cannot be fetched here), a patch encoder of the first RGB
//! frame, and one token per initial keypoint (2-D sin-cos of its (u, v),
//! then a linear layer). Their tokens, concatenated, are the context of the
//! UNet's cross-attention. An optional end-point head reads from the first
//! frame where the moving object ends; its guess joins the UNet's timestep
//! embedding instead of the context.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Embedding, EmbeddingConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::nn::{conv2d, conv3x3, gelu, silu, softmax_last, sincos_2d, Attention, AttentionConfig};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditioningConfig {
    /// Width of every context token.
    pub dim: usize,
    /// Hash buckets of the word tokenizer.
    pub vocab: usize,
    /// Longest text, in words.
    pub max_words: usize,
    /// Side of the square patches of the first frame, pixels.
    pub patch: usize,
    /// Use every k-th grid row and column as keypoint tokens (1: all of them).
    pub keypoint_stride: usize,
    /// Stride-2 3x3 convolutions (GELU after each) before the patch
    /// embedding, a ViT-style conv stem; 0: the patch embedding alone (a
    /// linear map of each patch). The patch must be divisible by 2^stem.
    #[serde(default)]
    pub image_stem: usize,
    /// A head that reads from the first frame where the moving points end
    /// (a small convolution stack and a spatial soft-argmax), trained on
    /// the flows' true ends. Its guess, the end and its offset from the
    /// keypoints' centroid, is added to the UNet's timestep embedding (as
    /// ADM adds its class embedding). genflow's addition: the patch tokens
    /// alone do not locate the goal at these sizes
    /// (docs/results/flow-model.md); off: the paper's conditioning.
    #[serde(default)]
    pub end_point: bool,
}

impl ConditioningConfig {
    /// Checks the sizes that the encoders need (config keys under `flow.model.conditioning`).
    pub fn validate(&self) -> anyhow::Result<()> {
        for (key, v) in [("dim", self.dim), ("vocab", self.vocab), ("max_words", self.max_words), ("patch", self.patch), ("keypoint_stride", self.keypoint_stride)] {
            if v == 0 {
                anyhow::bail!("flow.model.conditioning.{key}: expected at least 1, got 0");
            }
        }
        let step = 1usize.checked_shl(self.image_stem as u32).filter(|s| *s <= self.patch);
        if step.is_none_or(|s| self.patch % s != 0) {
            anyhow::bail!(
                "flow.model.conditioning.image_stem: {} stride-2 layers need a patch divisible by 2^{}, but patch is {}",
                self.image_stem,
                self.image_stem,
                self.patch
            );
        }
        Ok(())
    }
}

/// genflow's tokenizer: lower-cased words (letters and digits), each hashed
/// (FNV-1a) into `vocab - 1` buckets; id 0 pads.
pub fn tokenize(text: &str, vocab: usize, max_words: usize) -> Vec<i64> {
    let mut ids: Vec<i64> = text
        .to_lowercase()
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .take(max_words)
        .map(|w| {
            let mut h: u64 = 0xcbf2_9ce4_8422_2325;
            for b in w.bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
            1 + (h % (vocab as u64 - 1)) as i64
        })
        .collect();
    ids.resize(max_words, 0);
    ids
}

#[derive(Module, Debug)]
pub struct TextEncoder {
    pub embed: Embedding,
    pub position: Embedding,
    pub norm: LayerNorm,
    pub attention: Attention,
    pub ff: Linear,
}

#[derive(Module, Debug)]
pub struct ImageEncoder {
    pub stem: Vec<Conv2d>,
    pub patchify: Conv2d,
    pub position: Embedding,
    pub norm: LayerNorm,
}

/// Where the moving points end, read from the first frame: strided 3x3
/// convolutions to a quarter of the image, one logit map, and its soft-argmax
/// (the spatial softmax of Levine et al. 2016), so that locating the goal is
/// a detection the convolutions learn at every position of every image.
#[derive(Module, Debug)]
pub struct EndPointHead {
    pub convs: Vec<Conv2d>,
    pub logits: Conv2d,
    pub embed_in: Linear,
    pub embed_out: Linear,
}

/// The head's convolutions: (output channels, stride).
const END_POINT_LAYERS: [(usize, usize); 4] = [(16, 2), (32, 2), (32, 1), (32, 1)];

#[derive(Module, Debug)]
pub struct KeypointEncoder {
    pub proj: Linear,
    pub dim: usize,
}

#[derive(Module, Debug)]
pub struct Conditioning {
    pub text: TextEncoder,
    pub image: ImageEncoder,
    pub keypoints: KeypointEncoder,
    pub end_point: Option<EndPointHead>,
    pub vocab: usize,
    pub max_words: usize,
    pub keypoint_stride: usize,
}

impl ConditioningConfig {
    /// The encoders for `image_size` images; `embedding` is the width of the
    /// UNet's timestep embedding, which the end-point head adds to.
    pub fn init(&self, image_size: usize, embedding: usize, device: &Device) -> Conditioning {
        let d = self.dim;
        let patches = (image_size / self.patch).pow(2);
        Conditioning {
            text: TextEncoder {
                embed: EmbeddingConfig::new(self.vocab, d).init(device),
                position: EmbeddingConfig::new(self.max_words, d).init(device),
                norm: LayerNormConfig::new(d).init(device),
                attention: AttentionConfig::new(d, 4).init(device),
                ff: LinearConfig::new(d, d).init(device),
            },
            image: ImageEncoder {
                stem: (0..self.image_stem).map(|i| conv3x3(if i == 0 { 3 } else { d }, d, 2, device)).collect(),
                patchify: {
                    let k = (self.patch >> self.image_stem).max(1);
                    Conv2dConfig::new([if self.image_stem == 0 { 3 } else { d }, d], [k, k]).with_stride([k, k]).init(device)
                },
                position: EmbeddingConfig::new(patches.max(1), d).init(device),
                norm: LayerNormConfig::new(d).init(device),
            },
            keypoints: KeypointEncoder { proj: LinearConfig::new(d, d).init(device), dim: d },
            end_point: self.end_point.then(|| {
                let mut c_in = 3;
                let convs = END_POINT_LAYERS
                    .iter()
                    .map(|&(c, stride)| {
                        let conv = conv3x3(c_in, c, stride, device);
                        c_in = c;
                        conv
                    })
                    .collect();
                EndPointHead {
                    convs,
                    logits: Conv2dConfig::new([c_in, 1], [1, 1]).init(device),
                    embed_in: LinearConfig::new(2 * d, embedding).init(device),
                    embed_out: LinearConfig::new(embedding, embedding).init(device),
                }
            }),
            vocab: self.vocab,
            max_words: self.max_words,
            keypoint_stride: self.keypoint_stride.max(1),
        }
    }
}

fn positions(n: usize, batch: usize, device: &Device) -> Tensor<2, Int> {
    let ids: Vec<i64> = (0..batch).flat_map(|_| 0..n as i64).collect();
    Tensor::from_data(TensorData::new(ids, [batch, n]), device)
}

impl Conditioning {
    /// Text tokens [B, max_words, dim].
    pub fn encode_text(&self, texts: &[&str], device: &Device) -> Tensor<3> {
        let ids: Vec<i64> = texts.iter().flat_map(|t| tokenize(t, self.vocab, self.max_words)).collect();
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [texts.len(), self.max_words]), device);
        let x = self.text.embed.forward(ids) + self.text.position.forward(positions(self.max_words, texts.len(), device));
        let x = x.clone() + self.text.attention.forward(self.text.norm.forward(x), None);
        x.clone() + gelu(self.text.ff.forward(x))
    }

    /// Image tokens [B, patches, dim] of first frames [B, 3, S, S] in [-1, 1].
    pub fn encode_image(&self, images: Tensor<4>) -> Tensor<3> {
        let x = self.image.stem.iter().fold(images, |x, conv| gelu(conv2d(conv, x)));
        let p = conv2d(&self.image.patchify, x);
        let [b, d, h, w] = p.dims();
        let device = p.device();
        let tokens = p.reshape([b, d, h * w]).swap_dims(1, 2);
        self.image.norm.forward(tokens + self.image.position.forward(positions(h * w, b, &device)))
    }

    /// Keypoint tokens [B, K, dim] of first-frame keypoints (u, v in [-1, 1]),
    /// each batch item's points given row-major on an H x W grid.
    pub fn encode_keypoints(&self, points: &[Vec<[f32; 2]>], grid_w: usize, device: &Device) -> Tensor<3> {
        let s = self.keypoint_stride;
        let picked: Vec<Vec<[f32; 2]>> = points
            .iter()
            .map(|p| p.iter().enumerate().filter(|(i, _)| (i / grid_w) % s == 0 && (i % grid_w) % s == 0).map(|(_, q)| *q).collect())
            .collect();
        let k = picked[0].len();
        let d = self.keypoints.dim;
        let emb: Vec<f32> = picked.iter().flat_map(|p| sincos_2d(p, d, 8.0)).collect();
        let x = Tensor::<3>::from_data(TensorData::new(emb, [points.len(), k, d]), device);
        self.keypoints.proj.forward(x)
    }

    /// The end-point head's guess of where the moving points end, [B, 2]
    /// (u, v in [-1, 1]), from first frames [B, 3, S, S]; None without the head.
    pub fn predict_end(&self, images: Tensor<4>) -> Option<Tensor<2>> {
        let head = self.end_point.as_ref()?;
        let size = images.dims()[3];
        let x = head.convs.iter().fold(images, |x, conv| gelu(conv2d(conv, x)));
        let logits = conv2d(&head.logits, x);
        let [b, _, h, w] = logits.dims();
        let device = logits.device();
        let weights = softmax_last(logits.reshape([b, h * w]));
        // A cell's centre in image coordinates: stride-2 3x3 convolutions
        // with padding 1 centre output cell j on input pixel 2j.
        let stride = (size / w) as f32;
        let coord = |i: usize| ((stride * i as f32 + 0.5) / size as f32) * 2.0 - 1.0;
        let grid: Vec<f32> = (0..h * w).flat_map(|i| [coord(i % w), coord(i / w)]).collect();
        let grid = Tensor::<2>::from_data(TensorData::new(grid, [h * w, 2]), &device);
        Some(weights.matmul(grid))
    }

    /// The end-point embedding [B, embedding] of ends (u, v in [-1, 1]): an
    /// MLP of the sin-cos of the end and of its offset from the centroid of
    /// each item's keypoints (in [-1, 1] too).
    pub fn end_embedding(&self, ends: &[[f32; 2]], points: &[Vec<[f32; 2]>], device: &Device) -> Option<Tensor<2>> {
        let head = self.end_point.as_ref()?;
        let d = self.keypoints.dim;
        let features: Vec<f32> = ends
            .iter()
            .zip(points)
            .flat_map(|(e, p)| {
                let n = p.len().max(1) as f32;
                let (u, v) = p.iter().fold((0.0, 0.0), |(u, v), q| (u + q[0], v + q[1]));
                let offset = [e[0] - u / n, e[1] - v / n];
                let mut f = sincos_2d(&[*e], d, 8.0);
                f.extend(sincos_2d(&[offset], d, 8.0));
                f
            })
            .collect();
        let x = Tensor::<2>::from_data(TensorData::new(features, [ends.len(), 2 * d]), device);
        Some(head.embed_out.forward(silu(head.embed_in.forward(x))))
    }

    /// The whole context: text, image and keypoint tokens in one sequence.
    pub fn context(&self, texts: &[&str], images: Tensor<4>, points: &[Vec<[f32; 2]>], grid_w: usize) -> Tensor<3> {
        let device = images.device();
        Tensor::cat(vec![self.encode_text(texts, &device), self.encode_image(images), self.encode_keypoints(points, grid_w, &device)], 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_stem_needs_a_patch_divisible_by_its_strides() {
        let cfg = |patch, image_stem| ConditioningConfig { dim: 32, vocab: 256, max_words: 8, patch, keypoint_stride: 4, image_stem, end_point: false };
        for (patch, stem) in [(16, 0), (16, 2), (16, 4), (12, 2), (1, 0)] {
            assert!(cfg(patch, stem).validate().is_ok(), "patch {patch}, stem {stem}");
        }
        for (patch, stem) in [(16, 5), (12, 3), (6, 2), (16, 70)] {
            let e = cfg(patch, stem).validate().unwrap_err().to_string();
            assert!(e.contains("flow.model.conditioning.image_stem") && e.contains(&format!("patch is {patch}")), "{e}");
        }
        assert!(cfg(0, 0).validate().unwrap_err().to_string().contains("conditioning.patch"));
    }

    #[test]
    fn tokenizer_is_word_level_and_padded() {
        let a = tokenize("Put the red mug onto the green plate.", 512, 12);
        assert_eq!(a.len(), 12);
        assert_eq!(a[1], a[5], "'the' twice");
        assert!(a[..8].iter().all(|&t| t > 0) && a[8..].iter().all(|&t| t == 0));
        assert_eq!(a, tokenize("put THE red mug onto the green plate", 512, 12));
    }

    #[test]
    fn context_concatenates_the_three_encoders() {
        let (_seeded, device) = crate::nn::seeded_for_test(0);
        // The linear patch embedding and a two-layer conv stem give one token per patch alike.
        for image_stem in [0, 2] {
            let cfg = ConditioningConfig { dim: 32, vocab: 256, max_words: 8, patch: 16, keypoint_stride: 4, image_stem, end_point: false };
            let c = cfg.init(64, 32, &device);
            let images = Tensor::<4>::zeros([2, 3, 64, 64], &device);
            let pts: Vec<Vec<[f32; 2]>> = (0..2).map(|_| (0..64).map(|i| [(i % 8) as f32 / 8.0, (i / 8) as f32 / 8.0]).collect()).collect();
            let ctx = c.context(&["open the drawer", "fold the cloth"], images, &pts, 8);
            // 8 words + 16 patches + 2 x 2 keypoints.
            assert_eq!(ctx.dims(), [2, 8 + 16 + 4, 32]);
        }
    }
}
