//! `genflow generate` and `genflow eval flow`: flows from a trained flow
//! model, and how close they come to the true ones.

use anyhow::{bail, Context, Result};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::emit;
use crate::diffusion::{Condition, FlowGenerator};
use crate::flow::{draw_tracks, grid_in_box, point_tracks};
use crate::diffusion::{EvalFlow, EvalOptions};
use crate::io::{write_gif, write_png, Npz};
use crate::nn::{device, ComputeDevice};
use crate::robots::RobotKind;

/// Where the condition of `generate` comes from.
pub enum Source<'a> {
    Reset { task: &'a str, robot: RobotKind, seed: u64 },
    Files { image: &'a Path, text: &'a str, keypoints: Option<&'a Path> },
}

#[derive(Serialize)]
struct Generated {
    out: String,
    png: String,
    gif: String,
    frames: usize,
    points: usize,
    seconds: f64,
}

pub fn generate(checkpoint: &Path, source: Source, seed: u64, out: &Path, kind: ComputeDevice, json: bool) -> Result<()> {
    let generator = FlowGenerator::open(checkpoint, device(kind, seed)?)?;
    let st = &generator.run.state;
    let size = st.image_size;
    let t0 = Instant::now();
    let (flow, cond, points) = match source {
        Source::Reset { task, robot, seed: reset_seed } => {
            let mut env = crate::env::Env::new(task, robot)?;
            env.reset(reset_seed)?;
            let g = generator.from_env(&mut env, seed)?;
            (g.flow, g.condition, g.points)
        }
        Source::Files { image, text, keypoints } => {
            let img = image::open(image).with_context(|| format!("cannot read image {}", image.display()))?.to_rgb8();
            if img.width() as usize != size || img.height() as usize != size {
                bail!("{}: {}x{} pixels, the model was trained on {size}x{size}", image.display(), img.width(), img.height());
            }
            let pts: Vec<[f32; 2]> = match keypoints {
                Some(k) => {
                    let (v, shape) = crate::io::read_npy_f64(k)?;
                    if shape != [st.h * st.w, 2] {
                        bail!("{}: keypoints of shape {shape:?}, expected [{}, 2]", k.display(), st.h * st.w);
                    }
                    v.chunks(2).map(|p| [p[0] as f32, p[1] as f32]).collect()
                }
                None => grid_in_box(&crate::flow::BBox { x0: 0.0, y0: 0.0, x1: size as f32, y1: size as f32 }, st.h, st.w),
            };
            let cond = Condition { text: text.to_string(), image: img.into_raw(), size, keypoints: pts };
            let flow = generator.generate(&cond, seed);
            let points = generator.filter(&flow, None, seed);
            (flow, cond, points)
        }
    };
    let seconds = t0.elapsed().as_secs_f64();
    let mut npz = Npz::new();
    npz.f32("flow", &flow.shape(), flow.data.clone())
        .f32("keypoints", &[cond.keypoints.len(), 2], cond.keypoints.iter().flatten().copied().collect())
        .i64("filtered_indices", &[points.len()], points.iter().map(|&p| p as i64).collect())
        .u8("first_frame", &[size, size, 3], cond.image.clone());
    npz.save(out)?;
    let base = RgbImage::from_raw(size as u32, size as u32, cond.image.clone()).expect("S x S x 3");
    let mut img = base.clone();
    draw_tracks(&mut img, &point_tracks(&flow, &points), (size as i32 / 128).max(1));
    let png_path = out.with_extension("png");
    write_png(&img, &png_path)?;
    let frames: Vec<Vec<u8>> = (0..flow.t)
        .map(|k| {
            let mut f = base.clone();
            for &p in &points {
                let (u, v, vis) = flow.at(k, p);
                let c = if vis { image::Rgb([255, 230, 0]) } else { image::Rgb([60, 120, 255]) };
                imageproc::drawing::draw_filled_circle_mut(&mut f, (u as i32, v as i32), (size as i32 / 128).max(1), c);
            }
            f.into_raw()
        })
        .collect();
    let gif_path = out.with_extension("gif");
    write_gif(&gif_path, &frames, size, size, 8.0)?;
    let g = Generated { out: out.display().to_string(), png: png_path.display().to_string(), gif: gif_path.display().to_string(), frames: flow.t, points: points.len(), seconds };
    emit(&g, json, |g| format!("generated a {}-frame flow ({} points after the filters) in {:.2} s: {}, {}, {}", g.frames, g.points, g.seconds, g.out, g.png, g.gif))
}

/// `eval flow`: the library's evaluation (`diffusion::evaluate`), printed.
pub fn eval(checkpoint: &Path, dataset: &Path, seed: u64, opts: EvalOptions, kind: ComputeDevice, json: bool) -> Result<EvalFlow> {
    let e = crate::diffusion::evaluate(checkpoint, dataset, seed, opts, kind)?;
    emit(&e, json, |e| {
        let mut s = format!(
            "{} held-out episodes, sampling seed {}, {} draw(s) averaged per flow, guidance {}, {} DDIM steps, the {} weights ({:.2} s per generated flow); errors in pixels (end: the centroid at the last frame; reach: how far along the true last-frame translation it gets):\n{:<20} {:>8} {:>8} {:>12} {:>8} {:>7} {:>10} {:>10}\n",
            e.episodes, e.seed, e.samples, e.guidance, e.ddim_steps, e.weights, e.seconds_per_flow, "", "ADE", "FDE", "translation", "end", "reach", "rotation", "visibility"
        );
        for r in &e.rows {
            let f = &r.errors;
            s.push_str(&format!("{:<20} {:>8.2} {:>8.2} {:>12.2} {:>8.2} {:>7.2} {:>10.1} {:>9.1}%\n", r.name, f.ade, f.fde, f.translation_error, f.end_translation_error, f.end_reach, f.rotation_error, 100.0 * f.visibility_accuracy));
        }
        s.push_str(&format!("generated (left) and true (right) tracks: {}", e.picture));
        s
    })?;
    Ok(e)
}
