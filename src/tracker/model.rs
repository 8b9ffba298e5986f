//! The CoTracker-style network: a CNN feature encoder at stride 4 with a
//! pooled pyramid, and a transformer over (track, frame) tokens that reads
//! local correlations around the current estimates and refines positions
//! and visibility in a few iterations. One call handles one window of
//! frames; `window.rs` slides it along a video.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{GroupNorm, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use super::correlation::{local_correlation, pool2, sample_at_points};
use super::TrackerModelConfig;
use crate::nn::{conv2d, conv3x3, gelu, group_norm, group_norm_forward, silu, sinusoidal, Attention, AttentionConfig, ResBlock};

/// Stride of the finest feature level, image pixels per cell.
pub const STRIDE: f32 = 4.0;
/// Frequencies of the displacement encoding (per axis, sin and cos each).
const DISPLACEMENT_FREQS: usize = 8;
/// Width of the displacement encoding: raw dx, dy plus the sines and cosines.
const DISPLACEMENT_DIM: usize = 2 + 4 * DISPLACEMENT_FREQS;

/// Stride-4 features of RGB frames.
#[derive(Module, Debug)]
pub struct FeatureEncoder {
    conv1: Conv2d,
    norm1: GroupNorm,
    conv2: Conv2d,
    norm2: GroupNorm,
    res: ResBlock,
    out: Conv2d,
}

impl FeatureEncoder {
    fn new(channels: usize, device: &Device) -> Self {
        let half = channels / 2;
        Self {
            conv1: conv3x3(3, half, 2, device),
            norm1: group_norm(half, device),
            conv2: conv3x3(half, channels, 2, device),
            norm2: group_norm(channels, device),
            res: ResBlock::new(channels, channels, 0, device),
            out: Conv2dConfig::new([channels, channels], [1, 1]).init(device),
        }
    }

    /// x: [B, 3, H, W] in [0, 1] -> [B, C, H/4, W/4].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = x.sub_scalar(0.5).mul_scalar(4.0);
        let x = silu(group_norm_forward(&self.norm1, conv2d(&self.conv1, x)));
        let x = silu(group_norm_forward(&self.norm2, conv2d(&self.conv2, x)));
        conv2d(&self.out, self.res.forward(x, None))
    }
}

#[derive(Module, Debug)]
struct Mlp {
    norm: LayerNorm,
    up: Linear,
    down: Linear,
}

impl Mlp {
    fn new(dim: usize, device: &Device) -> Self {
        Self { norm: LayerNormConfig::new(dim).init(device), up: LinearConfig::new(dim, 2 * dim).init(device), down: LinearConfig::new(2 * dim, dim).init(device) }
    }
    fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        x.clone() + self.down.forward(gelu(self.up.forward(self.norm.forward(x))))
    }
}

/// Attention along time within each track, then across tracks through
/// learned virtual tracks (virtual <- real, then real <- virtual).
#[derive(Module, Debug)]
struct Block {
    time_norm: LayerNorm,
    time_attn: Attention,
    time_mlp: Mlp,
    gather_norm: LayerNorm,
    gather_ctx_norm: LayerNorm,
    gather_attn: Attention,
    virtual_mlp: Mlp,
    spread_norm: LayerNorm,
    spread_ctx_norm: LayerNorm,
    spread_attn: Attention,
    track_mlp: Mlp,
}

impl Block {
    fn new(dim: usize, heads: usize, device: &Device) -> Self {
        let ln = || LayerNormConfig::new(dim).init(device);
        let attn = || AttentionConfig::new(dim, heads).init(device);
        Self {
            time_norm: ln(),
            time_attn: attn(),
            time_mlp: Mlp::new(dim, device),
            gather_norm: ln(),
            gather_ctx_norm: ln(),
            gather_attn: attn(),
            virtual_mlp: Mlp::new(dim, device),
            spread_norm: ln(),
            spread_ctx_norm: ln(),
            spread_attn: attn(),
            track_mlp: Mlp::new(dim, device),
        }
    }

    /// x: [B, N, S, D] real tokens; v: [B*S, M, D] virtual tokens.
    fn forward(&self, x: Tensor<4>, v: Tensor<3>) -> (Tensor<4>, Tensor<3>) {
        let [b, n, s, d] = x.dims();
        let t = x.reshape([b * n, s, d]);
        let t = t.clone() + self.time_attn.forward(self.time_norm.forward(t), None);
        let t = self.time_mlp.forward(t);
        // Across tracks, frame by frame: [B*S, N, D].
        let r = t.reshape([b, n, s, d]).swap_dims(1, 2).reshape([b * s, n, d]);
        let v = v.clone() + self.gather_attn.forward(self.gather_norm.forward(v), Some(self.gather_ctx_norm.forward(r.clone())));
        let v = self.virtual_mlp.forward(v);
        let spread = self.spread_attn.forward(self.spread_norm.forward(r.clone()), Some(self.spread_ctx_norm.forward(v.clone())));
        let r = r + spread;
        let r = self.track_mlp.forward(r);
        (r.reshape([b, s, n, d]).swap_dims(1, 2), v)
    }
}

#[derive(Module, Debug)]
pub struct TrackerNet {
    pub encoder: FeatureEncoder,
    input: Linear,
    blocks: Vec<Block>,
    virtual_tokens: Param<Tensor<2>>,
    out_norm: LayerNorm,
    delta: Linear,
    visibility: Linear,
    levels: usize,
    radius: usize,
    iterations: usize,
    dim: usize,
}

/// One window's inputs besides the frames' features.
pub struct WindowInput {
    /// [B, N, C] query features.
    pub queries: Tensor<3>,
    /// Per (b, n): the query's position (image px).
    pub query_xy: Vec<[f32; 2]>,
    /// Per (b, n, t): the starting estimate (image px) and visibility (0..1).
    pub init_xy: Vec<[f32; 2]>,
    pub init_vis: Vec<f32>,
    /// Per (b, n, t): 1 where the track is estimated (after its query
    /// frame), 0 where it is held at the query (at and before it).
    pub active: Vec<f32>,
    pub b: usize,
    pub n: usize,
    pub s: usize,
}

/// What a window gives back.
pub struct WindowOutput {
    /// Per iteration: [B, N, S, 2] positions in image px (for the losses).
    pub positions: Vec<Tensor<4>>,
    /// [B, N, S] visibility logits of the last iteration.
    pub visibility: Tensor<3>,
}

impl WindowOutput {
    /// The last iteration's positions and visibility probabilities on the host.
    pub fn host(&self) -> (Vec<[f32; 2]>, Vec<f32>) {
        let p = self.positions.last().expect("at least one iteration").clone().into_data().try_to_vec::<f32>().expect("f32 positions");
        let v = self.visibility.clone().into_data().try_to_vec::<f32>().expect("f32 visibility");
        (p.chunks(2).map(|c| [c[0], c[1]]).collect(), probabilities(v))
    }
}

impl TrackerNet {
    pub fn new(cfg: &TrackerModelConfig, device: &Device) -> Self {
        let k = (2 * cfg.radius + 1).pow(2);
        let d_in = cfg.levels * k + DISPLACEMENT_DIM + 1;
        Self {
            encoder: FeatureEncoder::new(cfg.channels, device),
            input: LinearConfig::new(d_in, cfg.dim).init(device),
            blocks: (0..cfg.blocks).map(|_| Block::new(cfg.dim, cfg.heads, device)).collect(),
            virtual_tokens: Param::from_tensor(Tensor::random([cfg.virtual_tracks, cfg.dim], Distribution::Normal(0.0, 0.02), device)),
            out_norm: LayerNormConfig::new(cfg.dim).init(device),
            delta: LinearConfig::new(cfg.dim, 2).init(device),
            visibility: LinearConfig::new(cfg.dim, 1).init(device),
            levels: cfg.levels,
            radius: cfg.radius,
            iterations: cfg.iterations,
            dim: cfg.dim,
        }
    }

    /// The pyramid of one batch of frames' stride-4 features: level l has
    /// stride 4 * 2^l.
    pub fn pyramid(&self, features: Tensor<4>) -> Vec<Tensor<4>> {
        let mut levels = vec![features];
        for _ in 1..self.levels {
            let next = pool2(levels.last().unwrap().clone());
            levels.push(next);
        }
        levels
    }

    /// Query features [B, N, C] from each clip's query-frame features [B, C, h, w].
    pub fn query_features(&self, features: Tensor<4>, points: &[Vec<[f32; 2]>]) -> Tensor<3> {
        sample_at_points(features, points, STRIDE)
    }

    /// Refines the tracks of one window. `pyramid[l]`: [B, S, C, h_l, w_l].
    pub fn forward_window(&self, pyramid: &[Tensor<5>], input: &WindowInput) -> WindowOutput {
        let (b, n, s) = (input.b, input.n, input.s);
        let device = input.queries.device();
        let active = Tensor::<4>::from_data(TensorData::new(input.active.clone(), [b, n, s, 1]), &device);
        let time = Tensor::<2>::from_data(TensorData::new(sinusoidal(&(0..s).map(|t| t as f32).collect::<Vec<_>>(), self.dim), [s, self.dim]), &device).reshape([1, 1, s, self.dim]);
        let mut xy = Tensor::<4>::from_data(TensorData::new(input.init_xy.iter().flat_map(|p| [p[0], p[1]]).collect::<Vec<_>>(), [b, n, s, 2]), &device);
        let mut coords = input.init_xy.clone();
        let mut vis = input.init_vis.clone();
        let mut positions = Vec::with_capacity(self.iterations);
        let mut logits = None;
        for _ in 0..self.iterations {
            let mut parts: Vec<Tensor<4>> = pyramid
                .iter()
                .enumerate()
                .map(|(l, maps)| local_correlation(input.queries.clone(), maps.clone(), &coords, STRIDE * (1 << l) as f32, self.radius))
                .collect();
            parts.push(Tensor::from_data(TensorData::new(displacement_encoding(&coords, &input.query_xy, s), [b, n, s, DISPLACEMENT_DIM]), &device));
            parts.push(Tensor::from_data(TensorData::new(vis.clone(), [b, n, s, 1]), &device));
            let tokens = self.input.forward(Tensor::cat(parts, 3)) + time.clone();
            let m = self.virtual_tokens.dims()[0];
            let mut v = self.virtual_tokens.val().reshape([1, m, self.dim]).repeat_dim(0, b * s);
            let mut x = tokens;
            for block in &self.blocks {
                (x, v) = block.forward(x, v);
            }
            let x = self.out_norm.forward(x);
            let delta = self.delta.forward(x.clone()).mul_scalar(STRIDE) * active.clone();
            xy = xy.detach() + delta;
            let l = self.visibility.forward(x).reshape([b, n, s]);
            coords = xy.clone().into_data().try_to_vec::<f32>().expect("f32 positions").chunks(2).map(|c| [c[0], c[1]]).collect();
            vis = probabilities(l.clone().into_data().try_to_vec::<f32>().expect("f32 logits"));
            positions.push(xy.clone());
            logits = Some(l);
        }
        WindowOutput { positions, visibility: logits.expect("at least one iteration") }
    }
}

/// Visibility logits -> probabilities (the logistic function).
fn probabilities(logits: Vec<f32>) -> Vec<f32> {
    logits.into_iter().map(|z| 1.0 / (1.0 + (-z).exp())).collect()
}

/// Per (b, n, t): the displacement from the query, in stride-4 cells, raw
/// (divided by 8) and as sines and cosines at octave frequencies.
fn displacement_encoding(coords: &[[f32; 2]], query_xy: &[[f32; 2]], s: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(coords.len() * DISPLACEMENT_DIM);
    for (i, c) in coords.iter().enumerate() {
        let q = query_xy[i / s];
        let d = [(c[0] - q[0]) / STRIDE, (c[1] - q[1]) / STRIDE];
        out.push(d[0] / 8.0);
        out.push(d[1] / 8.0);
        for axis in d {
            for f in 0..DISPLACEMENT_FREQS {
                let a = axis * std::f32::consts::PI / (1 << f) as f32;
                out.push(a.sin());
                out.push(a.cos());
            }
        }
    }
    out
}
