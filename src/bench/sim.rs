//! `genflow bench sim`: throughput of physics, environment steps and
//! rendering, and where a rendered frame's time goes.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

use super::rate;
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
    pub setting: FrameSetting,
    pub scene_update_ms: f64,
    pub draw_ms: f64,
    pub read_back_ms: f64,
    pub convert_ms: f64,
    pub total_ms: f64,
}

/// How a profiled frame is drawn: as configured, or with one pass left out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameSetting {
    AsConfigured,
    NoShadows,
    NoReflections,
}

impl FrameSetting {
    pub const ALL: [Self; 3] = [Self::AsConfigured, Self::NoShadows, Self::NoReflections];

    pub fn name(self) -> &'static str {
        match self {
            Self::AsConfigured => "as configured",
            Self::NoShadows => "no shadows",
            Self::NoReflections => "no reflections",
        }
    }
}

/// Written as its name ("as configured", ...), as the text table shows it.
impl Serialize for FrameSetting {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// RGB frames averaged per row of the profile.
pub const PROFILE_FRAMES: usize = 10;

/// Mean stage times of `frames` RGB frames of `env` (after one untimed frame).
fn profile_frames(env: &mut Env, size: usize, quality: RenderQuality, setting: FrameSetting, frames: usize) -> Result<FrameProfileRow> {
    let mut r = env.renderer_with(size, quality)?;
    match setting {
        FrameSetting::AsConfigured => {}
        FrameSetting::NoShadows => r.set_shadows(false),
        FrameSetting::NoReflections => r.set_reflections(false),
    }
    let camera = env.camera_id();
    r.profile(env.world_mut(), camera)?;
    let mut sum = FrameProfile::default();
    for _ in 0..frames {
        sum += r.profile(env.world_mut(), camera)?.1;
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

/// Physics steps/s, expert env steps/s, render frames/s at 128 and 480 px
/// and the profile of one frame, for `task` on `robot` at `quality`.
pub fn run(task: &str, robot: RobotKind, seconds: f64, quality: RenderQuality) -> Result<SimBench> {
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
        for setting in FrameSetting::ALL {
            frame_profile.push(profile_frames(&mut env, size, quality, setting, PROFILE_FRAMES)?);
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
    Ok(b)
}

