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
}

impl Sampling {
    /// The model config's own settings.
    pub fn of(m: &FlowModelConfig) -> Self {
        Self { steps: m.ddim_steps, guidance: m.guidance, samples: m.samples.max(1), prediction: m.prediction, drop: None }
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
        Ok(())
    }

    pub fn init_autoencoder(&self, device: &Device) -> Autoencoder {
        self.autoencoder.init(device)
    }
    pub fn init_denoiser(&self, image_size: usize, device: &Device) -> Denoiser {
        Denoiser {
            conditioning: self.conditioning.init(image_size, device),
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
    let moving: Vec<bool> = (0..n)
        .map(|p| (0..t).any(|k| values[(k * 3) * n + p].hypot(values[(k * 3 + 1) * n + p]) >= STATIC_BELOW))
        .collect();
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

/// A flow as the autoencoder trains on it: `normalise_flow`, then
/// `fill_static` when the config asks for it.
pub fn training_frames(flow: &Flow, size: usize, fill: bool) -> Vec<f32> {
    let mut v = normalise_flow(flow, size);
    if fill {
        fill_static(&mut v, flow.t, flow.h, flow.w);
    }
    v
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
        let images = Tensor::cat(conds.iter().map(|c| image_tensor(&c.image, c.size, device)).collect(), 0);
        let texts: Vec<&str> = conds.iter().map(|c| c.text.as_str()).collect();
        let points: Vec<Vec<[f32; 2]>> = conds.iter().map(|c| normalise_points(&c.keypoints, c.size)).collect();
        let c = &self.conditioning;
        let mut parts = [c.encode_text(&texts, device), c.encode_image(images), c.encode_keypoints(&points, grid_w, device)];
        if let Some(d) = drop {
            let i = match d {
                ConditionPart::Text => 0,
                ConditionPart::Image => 1,
                ConditionPart::Keypoints => 2,
            };
            parts[i] = parts[i].zeros_like();
        }
        Tensor::cat(parts.to_vec(), 1)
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
        let ctx = self.context_without(&[cond], w, sampling.drop, device);
        let [_, m, d] = ctx.dims();
        let ctx = ctx.expand([k, m, d]);
        let both = Tensor::cat(vec![ctx.zeros_like(), ctx], 0);
        let ts = scheduler.ddim_timesteps(sampling.steps);
        for (i, &step) in ts.iter().enumerate() {
            let out = self.unet.forward(Tensor::cat(vec![x.clone(), x.clone()], 0), &vec![step; 2 * k], both.clone(), true);
            let uncond = sampling.prediction.to_epsilon(&scheduler, x.clone(), out.clone().narrow(0, 0, k), step);
            let condi = sampling.prediction.to_epsilon(&scheduler, x.clone(), out.narrow(0, k, k), step);
            x = scheduler.ddim_step(x, guide(uncond, condi, sampling.guidance), step, ts.get(i + 1).copied());
        }
        let mut z = x.div_scalar(space.scale);
        if let Some(mean) = &space.mean {
            z = z + Tensor::<4>::from_data(TensorData::new(mean.clone(), [t, zc, lh, lw]), device).unsqueeze_dim(0);
        }
        let frames = autoencoder.decode(z.reshape([k * t, zc, lh, lw]));
        let values: Vec<f32> = frames.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 frames");
        let per = t * 3 * h * w;
        let mean: Vec<f32> = (0..per).map(|j| (0..k).map(|s| values[s * per + j]).sum::<f32>() / k as f32).collect();
        denormalise_flow(&mean, &cond.keypoints, t, h, w, cond.size)
    }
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
