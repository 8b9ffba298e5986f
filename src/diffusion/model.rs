//! The flow model as a whole: the autoencoder that maps flow frames to
//! latents, and the denoiser (conditioning encoders + UNet) that generates
//! a sequence of latent frames with DDIM and classifier-free guidance.

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::{guide, Autoencoder, AutoencoderConfig, Conditioning, ConditioningConfig, Prediction, Scheduler, UNet, UNetConfig};
use crate::flow::Flow;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowModelConfig {
    pub autoencoder: AutoencoderConfig,
    pub unet: UNetConfig,
    pub conditioning: ConditioningConfig,
    /// DDIM steps and classifier-free guidance scale at generation time.
    pub ddim_steps: usize,
    pub guidance: f32,
    /// Train on flows whose static points (the table and the rest of the
    /// box around the object) take the motion of the nearest moving point,
    /// so that the autoencoder sees a smooth field instead of a sharp edge
    /// at the object's outline. Only the moving points are ever used (the
    /// filters drop the rest); with a 4 x 4 latent the edge cost most of
    /// the reconstruction error. Off: the flow as tracked.
    #[serde(default)]
    pub fill_static: bool,
    /// What the UNet predicts: `epsilon` (the paper's), `sample` (x_0) or `v`.
    #[serde(default)]
    pub prediction: Prediction,
    /// Diffuse each latent minus the training set's mean latent (per frame,
    /// channel and position), so that a prediction of zero is the average
    /// flow rather than no motion. Off (the paper's): the latent itself.
    #[serde(default)]
    pub centre_latents: bool,
    /// Flows drawn per generated flow and averaged point by point (their
    /// displacements; visibility by majority). 1 (the paper's): one draw.
    #[serde(default = "one")]
    pub samples: usize,
    /// Shift each generated flow's moving points, in step with their own
    /// progress, so that their centroid ends where the end-point head puts
    /// it: the generator gives the path, the head the goal (as target-driven
    /// trajectory prediction does). Needs `conditioning.end_point`.
    /// genflow's addition; off: the flow as sampled.
    #[serde(default)]
    pub end_anchor: bool,
}

fn one() -> usize {
    1
}

/// How the denoiser's latents map onto the autoencoder's:
/// z = x / scale + mean (mean per frame, channel and position, or none).
#[derive(Clone, Debug, PartialEq)]
pub struct LatentSpace {
    pub scale: f32,
    /// [T, c, h, w] values, when the run centres its latents.
    pub mean: Option<Vec<f32>>,
}

/// One part of a flow's condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConditionPart {
    Text,
    Image,
    Keypoints,
}

/// How a flow is sampled: DDIM steps, guidance, the flows averaged, the
/// network's target, and a condition left out (its tokens zeroed, as the
/// unconditional branch of guidance has all of them; for ablations).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    pub steps: usize,
    pub guidance: f32,
    pub samples: usize,
    pub prediction: Prediction,
    pub drop: Option<ConditionPart>,
    /// Whether the flow's end is moved to the end-point head's guess (when the model has the head).
    pub end_anchor: bool,
}

impl Sampling {
    /// The model config's own settings.
    pub fn of(m: &FlowModelConfig) -> Self {
        Self { steps: m.ddim_steps, guidance: m.guidance, samples: m.samples.max(1), prediction: m.prediction, drop: None, end_anchor: m.end_anchor }
    }
}

/// What the UNet is conditioned on, per item.
#[derive(Clone, Debug)]
pub struct Conditions {
    /// The cross-attention's context [B, M, D].
    pub tokens: Tensor<3>,
    /// Added to the timestep embedding [B, E]: the end-point head's guess, embedded.
    pub embedding: Option<Tensor<2>>,
    /// The end-point head's guess [B, 2], with its graph (for the head's own
    /// loss); None without the head or with the image left out.
    pub end: Option<Tensor<2>>,
}

impl Conditions {
    /// The same conditions with each item's kept (1) or dropped (0, the
    /// unconditional model's input): classifier-free guidance's dropout.
    pub fn masked(self, keep: Vec<f32>, device: &Device) -> Self {
        let b = keep.len();
        let mask = Tensor::<1>::from_data(TensorData::new(keep, [b]), device);
        Self {
            tokens: self.tokens * mask.clone().reshape([b, 1, 1]),
            embedding: self.embedding.map(|e| e * mask.reshape([b, 1])),
            end: self.end,
        }
    }
}

/// The conditioning encoders and the UNet, trained together.
#[derive(Module, Debug)]
pub struct Denoiser {
    pub conditioning: Conditioning,
    pub unet: UNet,
}

impl FlowModelConfig {
    /// Checks what serde cannot (keys under `flow.model`).
    pub fn validate(&self) -> anyhow::Result<()> {
        self.conditioning.validate()?;
        if self.samples == 0 {
            anyhow::bail!("flow.model.samples: expected at least 1 flow per generated flow, got 0");
        }
        if self.ddim_steps == 0 {
            anyhow::bail!("flow.model.ddim_steps: expected at least 1, got 0");
        }
        if self.end_anchor && !self.conditioning.end_point {
            anyhow::bail!("flow.model.end_anchor: true needs flow.model.conditioning.end_point: true (the head that gives the end)");
        }
        Ok(())
    }

    /// The options this config sets away from the paper's flow model
    /// (Im2Flow2Act's AnimateDiff), each as a line for a report.
    pub fn departures(&self) -> Vec<String> {
        let mut d = Vec::new();
        if self.prediction != Prediction::Epsilon {
            let (key, what) = match self.prediction {
                Prediction::Sample => ("sample", "the clean latent"),
                _ => ("v", "v"),
            };
            d.push(format!("`flow.model.prediction: {key}`: the UNet predicts {what} (the paper's predicts the noise)"));
        }
        if self.centre_latents {
            d.push("`flow.model.centre_latents`: latents diffused less the training mean (the paper's: the latent itself)".into());
        }
        if self.fill_static {
            d.push("`flow.model.fill_static`: static points take the nearest moving point's motion in training".into());
        }
        if self.guidance != 8.0 {
            d.push(format!("`flow.model.guidance: {}`: the classifier-free guidance scale (the paper's: 8)", self.guidance));
        }
        if self.samples > 1 {
            d.push(format!("`flow.model.samples: {}`: draws averaged per flow (the paper: one)", self.samples));
        }
        if self.conditioning.end_point {
            d.push("`flow.model.conditioning.end_point`: a head reads where the object ends from the first frame and conditions the UNet on it".into());
        }
        if self.end_anchor {
            d.push("`flow.model.end_anchor`: each flow's end moved to the head's guess".into());
        }
        d
    }

    pub fn init_autoencoder(&self, device: &Device) -> Autoencoder {
        self.autoencoder.init(device)
    }
    pub fn init_denoiser(&self, image_size: usize, device: &Device) -> Denoiser {
        Denoiser {
            conditioning: self.conditioning.init(image_size, 4 * self.unet.channels, device),
            unet: self.unet.init(self.autoencoder.latent_channels, self.conditioning.dim, device),
        }
    }
}

/// One flow's condition: the first frame, the text, the initial keypoints.
#[derive(Clone, Debug)]
pub struct Condition {
    pub text: String,
    /// [S, S, 3] RGB.
    pub image: Vec<u8>,
    pub size: usize,
    /// Grid keypoints (u, v) in pixels, row-major H x W.
    pub keypoints: Vec<[f32; 2]>,
}

impl Condition {
    /// A dataset episode's condition: its text, first frame and keypoints.
    pub fn of(sample: &crate::data::FlowSample) -> Self {
        Self { text: sample.entry.text.clone(), image: sample.first_frame.clone(), size: sample.size, keypoints: sample.keypoint_pairs() }
    }
}

/// Displacements up to this fraction of the image size map to [-1, 1].
const DISPLACEMENT_RANGE: f32 = 0.25;

/// Normalised displacements are clamped to this: a whole image width, the
/// most a point on the image can move (pick-n-place carries the mug up to
/// 70 px at 128, 2.2 units; an earlier clamp at 1.5 cut the last frames of
/// most episodes).
const DISPLACEMENT_CLAMP: f32 = 1.0 / DISPLACEMENT_RANGE;

/// Flow frames in the network's range, [T, 3, H, W]: each point's
/// displacement from its frame-0 position divided by a quarter of the image
/// size (so the model learns motion, not where the grid is), and
/// visibility 0/1 as -1/1.
pub fn normalise_flow(flow: &Flow, size: usize) -> Vec<f32> {
    let n = flow.h * flow.w;
    let scale = DISPLACEMENT_RANGE * size as f32;
    let mut out = vec![0f32; 3 * flow.t * n];
    for k in 0..flow.t {
        for p in 0..n {
            let (u0, v0, _) = flow.at(0, p);
            let (u, v, vis) = flow.at(k, p);
            let fix = |x: f32| if x.is_finite() { x.clamp(-DISPLACEMENT_CLAMP, DISPLACEMENT_CLAMP) } else { 0.0 };
            out[(k * 3) * n + p] = fix((u - u0) / scale);
            out[(k * 3 + 1) * n + p] = fix((v - v0) / scale);
            out[(k * 3 + 2) * n + p] = if vis { 1.0 } else { -1.0 };
        }
    }
    out
}

/// A point is static when its normalised displacement never reaches this
/// (half a pixel at 128 px).
const STATIC_BELOW: f32 = 0.015;

/// Normalised flow frames ([T, 3, H, W], from `normalise_flow`) whose static
/// points take the displacement (u, v; not the visibility) of the nearest
/// moving point on the grid, at every frame. Unchanged when nothing moves.
pub fn fill_static(values: &mut [f32], t: usize, h: usize, w: usize) {
    let n = h * w;
    let moving = moving_points(values, t, n);
    let movers: Vec<usize> = (0..n).filter(|&p| moving[p]).collect();
    if movers.is_empty() {
        return;
    }
    let d2 = |a: usize, b: usize| {
        let (dy, dx) = ((a / w) as i64 - (b / w) as i64, (a % w) as i64 - (b % w) as i64);
        dy * dy + dx * dx
    };
    for p in (0..n).filter(|&p| !moving[p]) {
        let src = *movers.iter().min_by_key(|&&q| d2(p, q)).expect("a moving point");
        for k in 0..t {
            for c in 0..2 {
                values[(k * 3 + c) * n + p] = values[(k * 3 + c) * n + src];
            }
        }
    }
}

/// Which of the n points of normalised frames ever move (`STATIC_BELOW`).
fn moving_points(values: &[f32], t: usize, n: usize) -> Vec<bool> {
    (0..n).map(|p| (0..t).any(|k| values[(k * 3) * n + p].hypot(values[(k * 3 + 1) * n + p]) >= STATIC_BELOW)).collect()
}

/// The points whose centroid `end_point` follows: the moving ones, or every point when none moves.
fn end_points_of(values: &[f32], t: usize, n: usize) -> Vec<usize> {
    let moving = moving_points(values, t, n);
    let points: Vec<usize> = (0..n).filter(|&p| moving[p]).collect();
    if points.is_empty() {
        (0..n).collect()
    } else {
        points
    }
}

/// A flow as the autoencoder trains on it: `normalise_flow`, then
/// `fill_static` when the config asks for it.
pub fn training_frames(flow: &Flow, size: usize, fill: bool) -> Vec<f32> {
    let mut v = normalise_flow(flow, size);
    if fill {
        fill_static(&mut v, flow.t, flow.h, flow.w);
    }
    v
}

/// Where the moving points of a flow end: the centroid of their last-frame
/// positions, (u, v) in [-1, 1], from normalised frames ([T, 3, H, W], as
/// the denoiser learns them: after `fill_static` when the config fills)
/// and the frame-0 keypoints in pixels. Moving as in `fill_static`; every
/// point when none moves. The end-point head's target.
pub fn end_point(values: &[f32], keypoints: &[[f32; 2]], t: usize, h: usize, w: usize, size: usize) -> [f32; 2] {
    let n = h * w;
    centroid_end(values, keypoints, &end_points_of(values, t, n), t, n, size)
}

/// The last-frame centroid of `points`, (u, v) in [-1, 1] (`end_point`'s sum).
fn centroid_end(values: &[f32], keypoints: &[[f32; 2]], points: &[usize], t: usize, n: usize, size: usize) -> [f32; 2] {
    let scale = DISPLACEMENT_RANGE * size as f32;
    let last = (t - 1) * 3 * n;
    let mut sum = [0f32; 2];
    for &p in points {
        for c in 0..2 {
            sum[c] += keypoints[p][c] + values[last + c * n + p] * scale;
        }
    }
    let m = points.len() as f32;
    [sum[0] / m / size as f32 * 2.0 - 1.0, sum[1] / m / size as f32 * 2.0 - 1.0]
}

/// Moves the moving points of normalised frames ([T, 3, H, W]) so that
/// `end_point` becomes `end`: each frame takes the shift times the
/// centroid's progress from its first frame along its net displacement (0
/// at the start, 1 at the end; the frame's share of the episode when the
/// centroid ends where it began), so the path keeps its timing and only its
/// goal moves.
pub fn anchor_end(values: &mut [f32], keypoints: &[[f32; 2]], end: [f32; 2], [t, h, w]: [usize; 3], size: usize) {
    let n = h * w;
    let points = end_points_of(values, t, n);
    let now = centroid_end(values, keypoints, &points, t, n, size);
    // [-1, 1] image units to displacement units (a quarter of the image).
    let to_flow = 0.5 / DISPLACEMENT_RANGE;
    let shift = [(end[0] - now[0]) * to_flow, (end[1] - now[1]) * to_flow];
    let centroid = |k: usize, c: usize| points.iter().map(|&p| values[(k * 3 + c) * n + p]).sum::<f32>() / points.len() as f32;
    let path: Vec<[f32; 2]> = (0..t).map(|k| [centroid(k, 0), centroid(k, 1)]).collect();
    let net = [path[t - 1][0] - path[0][0], path[t - 1][1] - path[0][1]];
    let length2 = net[0] * net[0] + net[1] * net[1];
    for (k, c) in path.iter().enumerate() {
        let moved = [c[0] - path[0][0], c[1] - path[0][1]];
        let progress = if length2 > STATIC_BELOW * STATIC_BELOW {
            ((moved[0] * net[0] + moved[1] * net[1]) / length2).clamp(0.0, 1.0)
        } else {
            k as f32 / (t - 1).max(1) as f32
        };
        for &p in &points {
            for (axis, s) in shift.iter().enumerate() {
                values[(k * 3 + axis) * n + p] += s * progress;
            }
        }
    }
}

/// The inverse of `normalise_flow`, from [T, 3, H, W] values and the
/// points' frame-0 positions (pixels, row-major H x W).
pub fn denormalise_flow(values: &[f32], keypoints: &[[f32; 2]], t: usize, h: usize, w: usize, size: usize) -> Flow {
    let n = h * w;
    let scale = DISPLACEMENT_RANGE * size as f32;
    let mut data = vec![0f32; 3 * t * n];
    for k in 0..t {
        for p in 0..n {
            data[k * n + p] = keypoints[p][0] + values[(k * 3) * n + p] * scale;
            data[(t + k) * n + p] = keypoints[p][1] + values[(k * 3 + 1) * n + p] * scale;
            data[(2 * t + k) * n + p] = (values[(k * 3 + 2) * n + p] > 0.0) as u8 as f32;
        }
    }
    Flow { t, h, w, data }
}

/// An RGB image [S, S, 3] as a [1, 3, S, S] tensor in [-1, 1].
pub fn image_tensor(rgb: &[u8], size: usize, device: &Device) -> Tensor<4> {
    let mut v = vec![0f32; 3 * size * size];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            v[c * size * size + i] = px[c] as f32 / 127.5 - 1.0;
        }
    }
    Tensor::from_data(TensorData::new(v, [1, 3, size, size]), device)
}

/// Keypoints in pixels to [-1, 1].
pub fn normalise_points(points: &[[f32; 2]], size: usize) -> Vec<[f32; 2]> {
    points.iter().map(|p| [p[0] / size as f32 * 2.0 - 1.0, p[1] / size as f32 * 2.0 - 1.0]).collect()
}

impl Denoiser {
    /// Context tokens for a batch of conditions (each with the same image size).
    pub fn context(&self, conds: &[&Condition], grid_w: usize, device: &Device) -> Tensor<3> {
        self.context_without(conds, grid_w, None, device)
    }

    /// The context with one part's tokens zeroed (`None`: all of it).
    pub fn context_without(&self, conds: &[&Condition], grid_w: usize, drop: Option<ConditionPart>, device: &Device) -> Tensor<3> {
        self.condition(conds, grid_w, drop, device).tokens
    }

    /// Everything the UNet is conditioned on, with one part left out
    /// (`None`: all of it). The end-point head's guess enters the embedding
    /// as data, so the denoiser's loss does not train the head; the guess
    /// comes from the first frame, so leaving the image out zeroes it too.
    pub fn condition(&self, conds: &[&Condition], grid_w: usize, drop: Option<ConditionPart>, device: &Device) -> Conditions {
        let images = Tensor::cat(conds.iter().map(|c| image_tensor(&c.image, c.size, device)).collect(), 0);
        let texts: Vec<&str> = conds.iter().map(|c| c.text.as_str()).collect();
        let points: Vec<Vec<[f32; 2]>> = conds.iter().map(|c| normalise_points(&c.keypoints, c.size)).collect();
        let c = &self.conditioning;
        let mut end = c.predict_end(images.clone());
        let mut embedding = end.as_ref().and_then(|end| c.end_embedding(&end_values(end), &points, device));
        let mut parts = [c.encode_text(&texts, device), c.encode_image(images), c.encode_keypoints(&points, grid_w, device)];
        if let Some(d) = drop {
            let i = match d {
                ConditionPart::Text => 0,
                ConditionPart::Image => 1,
                ConditionPart::Keypoints => 2,
            };
            parts[i] = parts[i].zeros_like();
            if d == ConditionPart::Image {
                embedding = embedding.map(|e| e.zeros_like());
                end = None;
            }
        }
        Conditions { tokens: Tensor::cat(parts.to_vec(), 1), embedding, end }
    }

    /// Generates a flow of `t` frames on an `h` x `w` grid with DDIM and
    /// classifier-free guidance, the mean of `sampling.samples` draws made
    /// as one batch; the same seed gives the same flow.
    #[allow(clippy::too_many_arguments)]
    pub fn generate(&self, autoencoder: &Autoencoder, cond: &Condition, [t, h, w]: [usize; 3], space: &LatentSpace, sampling: &Sampling, seed: u64, device: &Device) -> Flow {
        let scheduler = Scheduler::stable_diffusion();
        let zc = autoencoder.latent_channels;
        let levels = autoencoder.encoder.downs.len();
        let (lh, lw) = (h >> levels, w >> levels);
        let k = sampling.samples.max(1);
        let mut x = Tensor::<5>::from_data(initial_noise([k, t, zc, lh, lw], seed), device);
        let conditions = self.condition(&[cond], w, sampling.drop, device);
        let [_, m, d] = conditions.tokens.dims();
        let ctx = conditions.tokens.expand([k, m, d]);
        let embedding = conditions.embedding.clone().map(|e| {
            let [_, width] = e.dims();
            e.expand([k, width])
        });
        let ts = scheduler.ddim_timesteps(sampling.steps);
        // A scale of 1 is the conditional model alone: its unconditional
        // half would be computed only to cancel, so it is not run.
        let unguided = sampling.guidance == 1.0;
        let (ctx, embedding) = if unguided {
            (ctx, embedding)
        } else {
            (Tensor::cat(vec![ctx.zeros_like(), ctx], 0), embedding.map(|e| Tensor::cat(vec![e.zeros_like(), e], 0)))
        };
        for (i, &step) in ts.iter().enumerate() {
            let eps = if unguided {
                let out = self.unet.forward_with(x.clone(), &vec![step; k], ctx.clone(), embedding.clone(), true);
                sampling.prediction.to_epsilon(&scheduler, x.clone(), out, step)
            } else {
                let out = self.unet.forward_with(Tensor::cat(vec![x.clone(), x.clone()], 0), &vec![step; 2 * k], ctx.clone(), embedding.clone(), true);
                let uncond = sampling.prediction.to_epsilon(&scheduler, x.clone(), out.clone().narrow(0, 0, k), step);
                let condi = sampling.prediction.to_epsilon(&scheduler, x.clone(), out.narrow(0, k, k), step);
                guide(uncond, condi, sampling.guidance)
            };
            x = scheduler.ddim_step(x, eps, step, ts.get(i + 1).copied());
        }
        let mut z = x.div_scalar(space.scale);
        if let Some(mean) = &space.mean {
            z = z + Tensor::<4>::from_data(TensorData::new(mean.clone(), [t, zc, lh, lw]), device).unsqueeze_dim(0);
        }
        let frames = autoencoder.decode(z.reshape([k * t, zc, lh, lw]));
        let values: Vec<f32> = frames.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 frames");
        let per = t * 3 * h * w;
        let mut mean: Vec<f32> = (0..per).map(|j| (0..k).map(|s| values[s * per + j]).sum::<f32>() / k as f32).collect();
        if let (true, Some(end)) = (sampling.end_anchor, &conditions.end) {
            anchor_end(&mut mean, &cond.keypoints, end_values(end)[0], [t, h, w], cond.size);
        }
        denormalise_flow(&mean, &cond.keypoints, t, h, w, cond.size)
    }
}

/// The end-point head's guesses [B, 2] as (u, v) pairs on the CPU.
pub(super) fn end_values(end: &Tensor<2>) -> Vec<[f32; 2]> {
    let values: Vec<f32> = end.clone().into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 end points");
    values.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
}

/// The sampler's starting noise for `seed`: N(0, 1) drawn from a stream of
/// its own (not the device's global seed), so that flows made at once on
/// several threads do not race for one generator. The stream is the one
/// burn's CPU backend seeds with `device.seed(seed)`, so the numbers are
/// those `Tensor::random` gave before, and the same on every device.
fn initial_noise(shape: [usize; 5], seed: u64) -> TensorData {
    use rand_burn::SeedableRng;
    let mut rng = rand_burn::rngs::StdRng::seed_from_u64(seed);
    TensorData::random::<f32, _, _>(shape, Distribution::Normal(0.0, 1.0), &mut rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_samplers_noise_is_the_seeded_cpu_backends_draw() {
        let shape = [2, 3, 4, 5, 6];
        let values = |d: TensorData| d.convert::<f32>().try_into_vec::<f32>().unwrap();
        let drawn = {
            let (_seeded, device) = crate::nn::seeded_for_test(77);
            values(Tensor::<5>::random(shape, Distribution::Normal(0.0, 1.0), &device).into_data())
        };
        assert_eq!(values(initial_noise(shape, 77)), drawn);
        assert_ne!(values(initial_noise(shape, 78)), drawn);
    }

    #[test]
    fn static_points_take_the_nearest_moving_points_motion() {
        // A 1 x 3 grid over 2 frames: point 0 moves 0.5 right, points 1 and 2 stay.
        let mut v = vec![0f32; 2 * 3 * 3];
        v[3 * 3] = 0.5; // frame 1, channel u, point 0
        for p in 0..3 {
            v[2 * 3 + p] = 1.0; // frame 0 visibility
            v[5 * 3 + p] = if p == 2 { -1.0 } else { 1.0 };
        }
        let before = v.clone();
        fill_static(&mut v, 2, 1, 3);
        assert_eq!(&v[9..12], &[0.5, 0.5, 0.5], "u of frame 1");
        assert_eq!(&v[15..18], &before[15..18], "visibility is kept");
        let mut still = vec![0f32; 2 * 3 * 3];
        fill_static(&mut still, 2, 1, 3);
        assert!(still.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn the_anchor_moves_only_the_moving_points_and_in_step_with_them() {
        // A 1 x 2 grid over 3 frames at 64 px: point 0 moves 0.2 then 0.4 units right, point 1 stays.
        let mut v = vec![0f32; 3 * 3 * 2];
        v[3 * 2] = 0.2;
        v[6 * 2] = 0.4;
        let keypoints = [[10.0, 20.0], [40.0, 20.0]];
        let before = end_point(&v, &keypoints, 3, 1, 2, 64);
        assert!((before[0] - ((10.0 + 0.4 * 16.0) / 64.0 * 2.0 - 1.0)).abs() < 1e-6, "{before:?}");
        let target = [before[0] + 0.1, before[1] - 0.05];
        anchor_end(&mut v, &keypoints, target, [3, 1, 2], 64);
        let after = end_point(&v, &keypoints, 3, 1, 2, 64);
        assert!((after[0] - target[0]).abs() < 1e-5 && (after[1] - target[1]).abs() < 1e-5, "{after:?} against {target:?}");
        // 0.1 image units are 0.2 displacement units; half of it at the half-way frame.
        assert!((v[3 * 2] - 0.3).abs() < 1e-5 && (v[4 * 2] + 0.05).abs() < 1e-5, "frame 1: {:?}", &v[6..10]);
        assert_eq!((v[0], v[2]), (0.0, 0.0), "frame 0 stays");
        assert!((0..3).all(|k| v[k * 6 + 1] == 0.0 && v[k * 6 + 3] == 0.0), "the static point stays");
    }

    #[test]
    fn a_carry_of_most_of_the_image_is_kept() {
        // 70 px at 128 px (pick-n-place's longest carries) is 2.2 units; clamping at 1.5 cut it.
        let flow = Flow { t: 2, h: 1, w: 1, data: vec![10.0, 80.0, 20.0, 20.0, 1.0, 1.0] };
        let back = denormalise_flow(&normalise_flow(&flow, 128), &[[10.0, 20.0]], 2, 1, 1, 128);
        assert!((back.at(1, 0).0 - 80.0).abs() < 1e-4, "{:?}", back.at(1, 0));
    }

    #[test]
    fn flow_normalisation_round_trips() {
        let data: Vec<f32> = (0..3 * 2 * 4).map(|i| if i >= 16 { (i % 2) as f32 } else { i as f32 * 3.0 }).collect();
        let flow = Flow { t: 2, h: 2, w: 2, data };
        let keypoints: Vec<[f32; 2]> = (0..4).map(|p| { let (u, v, _) = flow.at(0, p); [u, v] }).collect();
        let back = denormalise_flow(&normalise_flow(&flow, 64), &keypoints, 2, 2, 2, 64);
        for (a, b) in flow.data.iter().zip(&back.data) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }
}
