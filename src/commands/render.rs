//! `genflow render`: one expert episode as a GIF.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::{emit, progress};
use crate::env::Env;
use crate::io::write_gif;
use crate::robots::RobotKind;
use crate::tasks::ExpertNoise;

#[derive(Serialize)]
struct RenderSummary {
    task: String,
    robot: String,
    seed: u64,
    frames: usize,
    success: bool,
    out: String,
}

pub fn render(task: &str, robot: RobotKind, seed: u64, size: usize, noise: ExpertNoise, out: &Path, json: bool) -> Result<()> {
    if !(16..=640).contains(&size) {
        anyhow::bail!("--size: expected 16..=640 pixels, got {size}");
    }
    let mut env = Env::new(task, robot)?;
    let mut renderer = env.renderer(size)?;
    env.reset(seed)?;
    let mut expert = env.expert(noise, seed);
    let mut frames = vec![env.render(&mut renderer, false)?.rgb];
    let bar = progress(env.max_steps() as u64, "steps");
    let success = loop {
        let action = env.expert_action(expert.as_mut());
        let info = env.step(&action)?;
        frames.push(env.render(&mut renderer, false)?.rgb);
        bar.inc(1);
        if info.done {
            break info.phase.success;
        }
    };
    bar.finish_and_clear();
    let fps = 1.0 / env.robot().control_period(env.world());
    write_gif(out, &frames, size, size, fps)?;
    let s = RenderSummary { task: task.into(), robot: robot.name().into(), seed, frames: frames.len(), success, out: out.display().to_string() };
    emit(&s, json, |s| format!("{} frames of {} on {} (seed {}, success {}) written to {}", s.frames, s.task, s.robot, s.seed, s.success, s.out))
}

/// Draws episode `index` of a dataset: a `.png` of the first frame with
/// the filtered tracks over it (coloured by time), or a `.gif` of the stored
/// frames with the filtered keypoints moving.
pub fn dataset_episode(dir: &Path, index: usize, out: &Path, json: bool) -> Result<()> {
    let ds = crate::data::Dataset::open(dir)?;
    let ep = ds.episode(index)?;
    let s = ep.size;
    let n = ep.points();
    let radius = (s as i32 / 128).max(1);
    let kind = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    let frames_written = match kind {
        "png" => {
            let mut img = image::RgbImage::from_raw(s as u32, s as u32, ep.first_frame.clone()).expect("first frame is S x S x 3");
            let tracks: Vec<Vec<(f32, f32)>> = ep.filtered_indices.iter().map(|&p| (0..ep.flow.t).map(|k| { let (u, v, _) = ep.flow.at(k, p as usize); (u, v) }).collect()).collect();
            crate::flow::draw_tracks(&mut img, &tracks, radius);
            let mut buf = std::io::Cursor::new(Vec::new());
            img.write_to(&mut buf, image::ImageFormat::Png)?;
            crate::io::write_atomic(out, buf.get_ref())?;
            1
        }
        "gif" => {
            let Some(tracks) = ep.tracks.as_ref() else { anyhow::bail!("{}: episode {index} has no full-rate tracks (collect.store_tracks)", dir.display()) };
            if ep.frames_index.is_empty() {
                anyhow::bail!("{}: episode {index} stores no frames (collect.frames_every = 0); draw a .png instead", dir.display());
            }
            let frames: Vec<Vec<u8>> = ep.frames_index.iter().enumerate().map(|(f, &step)| {
                let mut img = image::RgbImage::from_raw(s as u32, s as u32, ep.frames[f * s * s * 3..(f + 1) * s * s * 3].to_vec()).expect("frame is S x S x 3");
                let t = step as usize;
                for &p in &ep.filtered_indices {
                    let o = (t * n + p as usize) * 3;
                    let colour = if tracks[o + 2] > 0.5 { image::Rgb([255, 230, 0]) } else { image::Rgb([60, 120, 255]) };
                    imageproc::drawing::draw_filled_circle_mut(&mut img, (tracks[o] as i32, tracks[o + 1] as i32), radius, colour);
                }
                img.into_raw()
            }).collect();
            write_gif(out, &frames, s, s, 10.0)?;
            frames.len()
        }
        _ => anyhow::bail!("{}: expected a .png or .gif output", out.display()),
    };
    #[derive(Serialize)]
    struct Drawn { dataset: String, episode: usize, points: usize, frames: usize, out: String }
    let d = Drawn { dataset: dir.display().to_string(), episode: index, points: ep.filtered_indices.len(), frames: frames_written, out: out.display().to_string() };
    emit(&d, json, |d| format!("episode {} of {}: {} filtered points drawn into {}", d.episode, d.dataset, d.points, d.out))
}
