//! `genflow generate`: one flow from a trained model, for a task's reset or
//! for an image, a text and keypoints given as files, written with pictures.

use anyhow::{bail, Context, Result};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::{Condition, FlowGenerator};
use crate::flow::{draw_keypoints, draw_tracks, grid_in_box, point_tracks};
use crate::io::{write_gif, write_png, Npz};
use crate::nn::{device, ComputeDevice};
use crate::robots::RobotKind;

/// Where the condition of `generate` comes from.
pub enum Source<'a> {
    Reset { task: &'a str, robot: RobotKind, seed: u64 },
    Files { image: &'a Path, text: &'a str, keypoints: Option<&'a Path> },
}

/// What `generate` wrote.
#[derive(Clone, Debug, Serialize)]
pub struct Generated {
    pub out: String,
    pub png: String,
    pub gif: String,
    pub frames: usize,
    pub points: usize,
    pub seconds: f64,
}

/// Generates one flow from a trained model for `source`'s condition and
/// writes it as `.npz` (flow, keypoints, filtered indices, first frame), a
/// `.png` of its tracks and a `.gif` of its points moving.
pub fn generate_to(checkpoint: &Path, source: Source, seed: u64, out: &Path, kind: ComputeDevice) -> Result<Generated> {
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
            draw_keypoints(&mut f, points.iter().map(|&p| flow.at(k, p)), (size as i32 / 128).max(1));
            f.into_raw()
        })
        .collect();
    let gif_path = out.with_extension("gif");
    write_gif(&gif_path, &frames, size, size, 8.0)?;
    Ok(Generated { out: out.display().to_string(), png: png_path.display().to_string(), gif: gif_path.display().to_string(), frames: flow.t, points: points.len(), seconds })

}
