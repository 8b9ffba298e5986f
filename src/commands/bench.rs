//! `genflow bench sim`: throughput of physics, environment steps and
//! rendering.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

use super::emit;
use crate::env::Env;
use crate::robots::RobotKind;
use crate::sim::{FrameProfile, RenderQuality};
use crate::tasks::ExpertNoise;

#[derive(Serialize)]
pub struct SimBench {
    pub task: String,
    pub robot: String,
    pub physics_steps_per_s: f64,
    pub env_steps_per_s: f64,
    pub render_fps_128: f64,
    pub render_fps_480: f64,
    pub render_depth_seg_fps_128: f64,
    /// Where an RGB frame's time goes, at each size, as configured and with
    /// the shadow map or the reflections turned off (their differences are
    /// what those passes cost).
    pub frame_profile: Vec<FrameProfileRow>,
}

#[derive(Serialize)]
pub struct FrameProfileRow {
    pub size: usize,
    /// "as configured", "no shadows" or "no reflections".
    pub setting: &'static str,
    pub scene_update_ms: f64,
    pub draw_ms: f64,
    pub read_back_ms: f64,
    pub convert_ms: f64,
    pub total_ms: f64,
}

/// Mean stage times of `frames` RGB frames of `env` (after one untimed frame).
fn profile_frames(env: &mut Env, size: usize, quality: RenderQuality, setting: &'static str, frames: usize) -> Result<FrameProfileRow> {
    let mut r = env.renderer_with(size, quality)?;
    match setting {
        "no shadows" => r.set_shadows(false),
        "no reflections" => r.set_reflections(false),
        _ => {}
    }
    let camera = env.camera_id();
    r.profile(env.world_mut(), camera)?;
    let mut sum = FrameProfile::default();
    for _ in 0..frames {
        let (_, p) = r.profile(env.world_mut(), camera)?;
        sum = FrameProfile {
            scene_update: sum.scene_update + p.scene_update,
            draw: sum.draw + p.draw,
            read_back: sum.read_back + p.read_back,
            convert: sum.convert + p.convert,
        };
    }
    let ms = |s: f64| 1e3 * s / frames as f64;
    Ok(FrameProfileRow {
        size,
        setting,
        scene_update_ms: ms(sum.scene_update),
        draw_ms: ms(sum.draw),
        read_back_ms: ms(sum.read_back),
        convert_ms: ms(sum.convert),
        total_ms: ms(sum.total()),
    })
}

fn rate(n: usize, start: Instant) -> f64 {
    n as f64 / start.elapsed().as_secs_f64().max(1e-9)
}

pub fn sim(task: &str, robot: RobotKind, seconds: f64, quality: RenderQuality, json: bool) -> Result<SimBench> {
    let mut env = Env::new(task, robot)?;
    env.reset(0)?;
    // Physics alone: the robot holds its pose.
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed().as_secs_f64() < seconds {
        env.world_mut().step(100)?;
        n += 100;
    }
    let physics = rate(n, start);

    // Environment steps under the expert, resetting as episodes end.
    let mut expert = env.expert(ExpertNoise::NONE, 0);
    env.reset(0)?;
    let (start, mut n, mut episode) = (Instant::now(), 0, 0);
    while start.elapsed().as_secs_f64() < seconds {
        let a = env.expert_action(expert.as_mut());
        n += 1;
        if env.step(&a)?.done {
            episode += 1;
            env.reset(episode)?;
            expert = env.expert(ExpertNoise::NONE, episode);
        }
    }
    let env_rate = rate(n, start);

    let mut fps = |size: usize, full: bool| -> Result<f64> {
        let mut r = env.renderer_with(size, quality)?;
        // The first frame of a context compiles the rasteriser's shaders and
        // uploads the textures: a one-off cost, kept out of the rate.
        env.render(&mut r, full)?;
        if full {
            env.segment(&mut r)?;
        }
        let (start, mut n) = (Instant::now(), 0);
        while start.elapsed().as_secs_f64() < seconds || n < 3 {
            env.render(&mut r, full)?;
            if full {
                env.segment(&mut r)?;
            }
            n += 1;
        }
        Ok(rate(n, start))
    };
    let (f128, f480, fseg) = (fps(128, false)?, fps(480, false)?, fps(128, true)?);
    let mut frame_profile = Vec::new();
    for size in [128, 480] {
        for setting in ["as configured", "no shadows", "no reflections"] {
            frame_profile.push(profile_frames(&mut env, size, quality, setting, 10)?);
        }
    }
    let b = SimBench {
        task: task.into(),
        robot: robot.name().into(),
        physics_steps_per_s: physics,
        env_steps_per_s: env_rate,
        render_fps_128: f128,
        render_fps_480: f480,
        render_depth_seg_fps_128: fseg,
        frame_profile,
    };
    emit(&b, json, |b| {
        let mut text = format!(
            "{} on {}: {:.0} physics steps/s, {:.1} env steps/s (expert, no rendering), render {:.1} frames/s at 128 px, {:.1} at 480 px, {:.1} at 128 px with depth + segmentation\n",
            b.task, b.robot, b.physics_steps_per_s, b.env_steps_per_s, b.render_fps_128, b.render_fps_480, b.render_depth_seg_fps_128
        );
        text += &format!("an RGB frame, ms (mean of 10):\n{:>5} {:<15} {:>12} {:>8} {:>9} {:>8} {:>8}", "size", "setting", "scene update", "draw", "read-back", "convert", "total");
        for r in &b.frame_profile {
            text += &format!(
                "\n{:>5} {:<15} {:>12.2} {:>8.2} {:>9.2} {:>8.2} {:>8.2}",
                r.size, r.setting, r.scene_update_ms, r.draw_ms, r.read_back_ms, r.convert_ms, r.total_ms
            );
        }
        text
    })?;
    Ok(b)
}

#[derive(Serialize)]
pub struct CollectBenchRow {
    pub workers: usize,
    pub size: usize,
    pub episodes: usize,
    pub seconds: f64,
    pub episodes_per_s: f64,
    pub frames_per_s: f64,
}

/// `genflow bench collect`: `collect` throughput with 1 and 2 workers at each size.
pub fn collect(cfg: &crate::config::Config, episodes: usize, sizes: &[usize], json: bool) -> Result<Vec<CollectBenchRow>> {
    let mut rows = Vec::new();
    for &size in sizes {
        for workers in [1, 2] {
            let dir = std::env::temp_dir().join(format!("genflow-bench-collect-{}-{size}-{workers}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let mut c = cfg.collect.clone();
            c.size = size;
            c.workers = workers;
            c.episodes_per_task = episodes;
            let noise = ExpertNoise { std: cfg.envs.expert_noise_std, offset: cfg.envs.expert_noise_offset };
            let s = crate::collect::collect(&c, cfg.seed, noise, &dir, &crate::io::Console)?;
            std::fs::remove_dir_all(&dir).ok();
            rows.push(CollectBenchRow { workers, size, episodes: s.episodes_run, seconds: s.seconds, episodes_per_s: s.episodes_per_s, frames_per_s: s.frames_per_s });
        }
    }
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        println!("{:>7} {:>5} {:>8} {:>8} {:>11} {:>9}", "workers", "size", "episodes", "seconds", "episodes/s", "frames/s");
        for r in &rows {
            println!("{:>7} {:>5} {:>8} {:>8.1} {:>11.2} {:>9.1}", r.workers, r.size, r.episodes, r.seconds, r.episodes_per_s, r.frames_per_s);
        }
    }
    Ok(rows)
}

#[derive(Serialize)]
pub struct FlowBenchRow {
    pub config: &'static str,
    pub stage: &'static str,
    pub batch: usize,
    pub steps_per_s: f64,
}

#[derive(Serialize)]
pub struct FlowBench {
    pub training: Vec<FlowBenchRow>,
    /// Seconds per generated flow (DDIM with the config's steps and guidance), per config.
    pub generate_seconds: Vec<(&'static str, f64)>,
}

/// `genflow bench flow`: training steps/s of each stage and seconds per
/// generated flow, at the given config's sizes (the quickstart's unless
/// `--config`/`--set` say otherwise) and, with `paper`, the paper's, on
/// synthetic batches of the right shapes.
pub fn flow(cfg: &crate::config::Config, label: &'static str, steps: usize, paper: bool, json: bool) -> Result<FlowBench> {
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
        // Autoencoder.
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
        out.training.push(FlowBenchRow { config: name, stage: "vae", batch: b, steps_per_s: rate(steps, start) });
        // Denoiser: single frames (spatial), sequences with the spatial base
        // frozen (motion), and sequences with everything trained (joint).
        let stages = [("spatial", 1, false, cfg.flow.spatial.batch), ("motion", t, true, cfg.flow.motion.batch), ("joint", t, true, cfg.flow.joint.batch)];
        for (stage, frames, motion, b) in stages {
            let mut den = m.init_denoiser(size, &ad);
            if stage == "motion" {
                den.unet = den.unet.freeze_spatial();
                den.conditioning = den.conditioning.no_grad();
            }
            let mut opt = AdamWConfig::new().init();
            let conds: Vec<&crate::diffusion::Condition> = (0..b).map(|_| &cond).collect();
            let start = Instant::now();
            for _ in 0..steps {
                let x = Tensor::<5>::random([b, frames, z, lh, lw], Distribution::Normal(0.0, 1.0), &ad);
                let ctx = den.context(&conds, w, &ad);
                let ts: Vec<usize> = (0..b).map(|i| 100 + i).collect();
                let loss = (den.unet.forward(x.clone(), &ts, ctx, motion) - x).powi_scalar(2).mean();
                let g = GradientsParams::from_grads(loss.backward(), &den);
                den = opt.step(1e-4, den, g);
            }
            out.training.push(FlowBenchRow { config: name, stage, batch: b, steps_per_s: rate(steps, start) });
        }
        let (ae, den) = (m.init_autoencoder(&dev), m.init_denoiser(size, &dev));
        let start = Instant::now();
        let space = crate::diffusion::LatentSpace { scale: 1.0, mean: None };
        den.generate(&ae, &cond, [t, h, w], &space, &crate::diffusion::Sampling::of(m), 0, &dev);
        out.generate_seconds.push((name, start.elapsed().as_secs_f64()));
    }
    emit(&out, json, |o| {
        let mut s = format!("{:<11} {:<8} {:>5} {:>10}\n", "config", "stage", "batch", "steps/s");
        for r in &o.training {
            s.push_str(&format!("{:<11} {:<8} {:>5} {:>10.3}\n", r.config, r.stage, r.batch, r.steps_per_s));
        }
        for (c, secs) in &o.generate_seconds {
            s.push_str(&format!("{c}: {secs:.2} s per generated flow (DDIM)\n"));
        }
        s.trim_end().to_string()
    })?;
    Ok(out)
}
