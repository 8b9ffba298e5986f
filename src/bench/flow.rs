//! `genflow bench flow`: the flow model's training steps/s and generation time.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

use super::rate;

#[derive(Serialize)]
pub struct FlowBenchRow {
    pub config: &'static str,
    pub stage: &'static str,
    pub batch: usize,
    pub steps_per_s: f64,
}

/// A part of the flow model's bench, to time (or profile) one alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FlowBenchStage {
    Vae,
    Spatial,
    Motion,
    Joint,
    /// One generated flow (DDIM sampling).
    Generate,
}

impl FlowBenchStage {
    /// The stage's name in the summary (and train-flow's).
    fn name(self) -> &'static str {
        match self {
            Self::Vae => "vae",
            Self::Spatial => "spatial",
            Self::Motion => "motion",
            Self::Joint => "joint",
            Self::Generate => "generate",
        }
    }
}

#[derive(Serialize)]
pub struct FlowBench {
    pub training: Vec<FlowBenchRow>,
    /// Seconds per generated flow (DDIM with the config's steps and guidance), per config.
    pub generate_seconds: Vec<(&'static str, f64)>,
}

/// Training steps/s of each stage and seconds per
/// generated flow, at the given config's sizes (the quickstart's unless
/// `--config`/`--set` say otherwise) and, with `paper`, the paper's, on
/// synthetic batches of the right shapes. `only` empty: every stage.
pub fn run(cfg: &crate::config::Config, label: &'static str, steps: usize, paper: bool, only: &[FlowBenchStage]) -> Result<FlowBench> {
    let timed = |s: FlowBenchStage| only.is_empty() || only.contains(&s);
    use burn::module::Module;
    use burn::optim::{AdamWConfig, GradientsParams};
    use burn::tensor::{Distribution, Tensor};
    let mut configs = vec![(label, cfg.clone())];
    if paper {
        configs.push(("paper", crate::config::Config::paper()));
    }
    let dev = crate::nn::device(crate::nn::ComputeDevice::Flex, 0)?;
    let ad = dev.clone().autodiff();
    let mut out = FlowBench { training: vec![], generate_seconds: vec![] };
    for (name, cfg) in configs {
        let (m, c) = (&cfg.flow.model, &cfg.collect);
        let (t, h, w, size) = (c.t, c.grid_h, c.grid_w, c.size);
        let levels = m.autoencoder.levels;
        let (lh, lw, z) = (h >> levels, w >> levels, m.autoencoder.latent_channels);
        let cond = crate::diffusion::Condition {
            text: "Put the red mug onto the green plate.".into(),
            image: vec![128; size * size * 3],
            size,
            keypoints: (0..h * w).map(|i| [(i % w) as f32, (i / w) as f32]).collect(),
        };
        if timed(FlowBenchStage::Vae) {
            let mut ae = m.init_autoencoder(&ad);
            let mut opt = AdamWConfig::new().init();
            let b = cfg.flow.vae.batch;
            let x = Tensor::<4>::random([b, 3, h, w], Distribution::Uniform(-1.0, 1.0), &ad);
            let start = Instant::now();
            for _ in 0..steps {
                let (loss, _) = ae.loss(x.clone(), &m.autoencoder);
                let g = GradientsParams::from_grads(loss.backward(), &ae);
                ae = opt.step(1e-4, ae, g);
            }
            out.training.push(FlowBenchRow { config: name, stage: FlowBenchStage::Vae.name(), batch: b, steps_per_s: rate(steps, start) });
        }
        // Denoiser: single frames (spatial), sequences with the spatial base
        // frozen (motion), and sequences with everything trained (joint).
        let stages = [(FlowBenchStage::Spatial, 1, false, cfg.flow.spatial.batch), (FlowBenchStage::Motion, t, true, cfg.flow.motion.batch), (FlowBenchStage::Joint, t, true, cfg.flow.joint.batch)];
        for (stage, frames, motion, b) in stages.into_iter().filter(|s| timed(s.0)) {
            let mut den = m.init_denoiser(size, &ad);
            if stage == FlowBenchStage::Motion {
                den.unet = den.unet.freeze_spatial();
                den.conditioning = den.conditioning.no_grad();
            }
            let mut opt = AdamWConfig::new().init();
            let conds: Vec<&crate::diffusion::Condition> = (0..b).map(|_| &cond).collect();
            let start = Instant::now();
            for _ in 0..steps {
                let x = Tensor::<5>::random([b, frames, z, lh, lw], Distribution::Normal(0.0, 1.0), &ad);
                // As train-flow's step: the end-point head, when the config has one,
                // conditions the UNet and (outside the motion stage) learns from its own error.
                let c = den.condition(&conds, w, None, &ad);
                let ts: Vec<usize> = (0..b).map(|i| 100 + i).collect();
                let mut loss = (den.unet.forward_with(x.clone(), &ts, c.tokens, c.embedding, motion) - x).powi_scalar(2).mean();
                if let Some(end) = c.end.filter(|_| stage != FlowBenchStage::Motion) {
                    loss = loss + end.powi_scalar(2).mean();
                }
                let g = GradientsParams::from_grads(loss.backward(), &den);
                den = opt.step(1e-4, den, g);
            }
            out.training.push(FlowBenchRow { config: name, stage: stage.name(), batch: b, steps_per_s: rate(steps, start) });
        }
        if !timed(FlowBenchStage::Generate) {
            continue;
        }
        let (ae, den) = (m.init_autoencoder(&dev), m.init_denoiser(size, &dev));
        let start = Instant::now();
        let space = crate::diffusion::LatentSpace { scale: 1.0, mean: None };
        den.generate(&ae, &cond, [t, h, w], &space, &crate::diffusion::Sampling::of(m), 0, &dev);
        out.generate_seconds.push((name, start.elapsed().as_secs_f64()));
    }
    Ok(out)
}
