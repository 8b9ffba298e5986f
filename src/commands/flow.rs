//! `genflow generate` and `genflow eval flow`: flows from a trained flow
//! model, and how close they come to the true ones.

use anyhow::{bail, Context, Result};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::emit;
use crate::data::Dataset;
use crate::diffusion::{Condition, FlowGenerator, Run};
use crate::flow::{apply_displacement, draw_tracks, flow_errors, grid_in_box, mean_displacement, zero_motion, Flow, FlowErrors};
use crate::io::{write_gif, write_atomic, Npz};
use crate::nn::{device, ComputeDevice};
use crate::robots::RobotKind;

/// Where the condition of `generate` comes from.
pub enum Source<'a> {
    Reset { task: &'a str, robot: RobotKind, seed: u64 },
    Files { image: &'a Path, text: &'a str, keypoints: Option<&'a Path> },
}

fn png(img: &RgbImage, path: &Path) -> Result<()> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)?;
    write_atomic(path, buf.get_ref())
}

/// Tracks of `points` over all frames of `flow`.
fn tracks_of(flow: &Flow, points: &[usize]) -> Vec<Vec<(f32, f32)>> {
    points.iter().map(|&p| (0..flow.t).map(|k| { let (u, v, _) = flow.at(k, p); (u, v) }).collect()).collect()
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
    draw_tracks(&mut img, &tracks_of(&flow, &points), (size as i32 / 128).max(1));
    let png_path = out.with_extension("png");
    png(&img, &png_path)?;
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

/// A flow through the autoencoder and back (every frame), normalised as in training.
fn reconstruct(ae: &crate::diffusion::Autoencoder, flow: &Flow, keypoints: &[[f32; 2]], size: usize, fill: bool, dev: &burn::tensor::Device) -> Flow {
    let v = crate::diffusion::training_frames(flow, size, fill);
    let x = burn::tensor::Tensor::<4>::from_data(burn::tensor::TensorData::new(v, [flow.t, 3, flow.h, flow.w]), dev);
    let out: Vec<f32> = ae.decode(ae.encode(x)).into_data().convert::<f32>().try_into_vec::<f32>().expect("f32");
    crate::diffusion::denormalise_flow(&out, keypoints, flow.t, flow.h, flow.w, size)
}


#[derive(Serialize, Default, Clone, Copy)]
struct Scores {
    model: FlowErrors,
    autoencoder: FlowErrors,
    zero_motion: FlowErrors,
    mean_flow: FlowErrors,
}

#[derive(Serialize)]
pub struct EvalFlow {
    pub checkpoint: String,
    pub dataset: String,
    pub episodes: usize,
    pub model: FlowErrors,
    /// The true flow through the autoencoder alone: the floor the model can reach.
    pub autoencoder: FlowErrors,
    pub zero_motion: FlowErrors,
    pub mean_flow: FlowErrors,
    pub seconds_per_flow: f64,
    pub picture: String,
}

fn add(a: &mut FlowErrors, b: &FlowErrors, n: f64) {
    a.ade += b.ade / n;
    a.fde += b.fde / n;
    a.translation_error += b.translation_error / n;
    a.rotation_error += b.rotation_error / n;
    a.visibility_accuracy += b.visibility_accuracy / n;
}

/// Held-out episodes of the run: generated flow vs truth on the filtered
/// points, beside zero motion and the mean flow of the training episodes.
pub fn eval(checkpoint: &Path, dataset: &Path, seed: u64, kind: ComputeDevice, json: bool) -> Result<EvalFlow> {
    let run = Run::open(checkpoint)?;
    let ds = Dataset::open(dataset)?;
    let st = &run.state;
    let held: Vec<usize> = st.val_episodes.iter().copied().filter(|&i| i < ds.len()).collect();
    if held.is_empty() {
        bail!("{}: the run holds out no episode of {}", checkpoint.display(), dataset.display());
    }
    let dev = device(kind, seed)?;
    let ae = run.load_autoencoder(&dev)?;
    let den = run.load_denoiser(&dev)?;
    let scale = st.latent_scale.context("the run has no trained denoiser yet")?;
    let m = &run.config.model;
    // Mean displacement per task over training episodes.
    let mut means = std::collections::HashMap::new();
    for &i in &st.train_episodes {
        if i < ds.len() {
            means.entry(ds.manifest.episodes[i].task.clone()).or_insert_with(Vec::new).push(ds.sample(i)?.flow);
        }
    }
    let means: std::collections::HashMap<String, Vec<(f32, f32, f32)>> = means.into_iter().map(|(k, v)| { let r: Vec<&Flow> = v.iter().collect(); (k, mean_displacement(&r)) }).collect();
    let mut s = Scores::default();
    let n = held.len() as f64;
    let mut secs = 0.0;
    let mut picture = None;
    for (j, &i) in held.iter().enumerate() {
        let sample = ds.sample(i)?;
        let cond = Condition { text: sample.entry.text.clone(), image: sample.first_frame.clone(), size: sample.size, keypoints: sample.keypoints.chunks(2).map(|p| [p[0], p[1]]).collect() };
        let t0 = Instant::now();
        let generated = den.generate(&ae, &cond, st.t, st.h, st.w, scale, m.ddim_steps, m.guidance, seed.wrapping_add(j as u64), &dev);
        secs += t0.elapsed().as_secs_f64() / n;
        let pts: Vec<usize> = sample.filtered_indices.iter().map(|&p| p as usize).collect();
        add(&mut s.model, &flow_errors(&generated, &sample.flow, &pts), n);
        add(&mut s.zero_motion, &flow_errors(&zero_motion(&sample.flow), &sample.flow, &pts), n);
        let recon = reconstruct(&ae, &sample.flow, &cond.keypoints, sample.size, m.fill_static, &dev);
        add(&mut s.autoencoder, &flow_errors(&recon, &sample.flow, &pts), n);
        let mean = means.get(&sample.entry.task).map(|d| apply_displacement(&sample.flow, d)).unwrap_or_else(|| zero_motion(&sample.flow));
        add(&mut s.mean_flow, &flow_errors(&mean, &sample.flow, &pts), n);
        if picture.is_none() {
            // Generated (left) beside true (right) tracks.
            let sz = sample.size as u32;
            let base = RgbImage::from_raw(sz, sz, sample.first_frame.clone()).expect("S x S x 3");
            let (mut a, mut b) = (base.clone(), base);
            let r = (sample.size as i32 / 128).max(1);
            draw_tracks(&mut a, &tracks_of(&generated, &pts), r);
            draw_tracks(&mut b, &tracks_of(&sample.flow, &pts), r);
            let mut both = RgbImage::new(2 * sz + 4, sz);
            image::imageops::replace(&mut both, &a, 0, 0);
            image::imageops::replace(&mut both, &b, (sz + 4) as i64, 0);
            let path = checkpoint.join("eval_flow.png");
            png(&both, &path)?;
            picture = Some(path.display().to_string());
        }
    }
    let e = EvalFlow {
        checkpoint: checkpoint.display().to_string(),
        dataset: dataset.display().to_string(),
        episodes: held.len(),
        model: s.model,
        autoencoder: s.autoencoder,
        zero_motion: s.zero_motion,
        mean_flow: s.mean_flow,
        seconds_per_flow: secs,
        picture: picture.unwrap_or_default(),
    };
    emit(&e, json, |e| {
        let row = |name: &str, f: &FlowErrors| format!("{name:<12} {:>8.2} {:>8.2} {:>12.2} {:>10.1} {:>9.1}%", f.ade, f.fde, f.translation_error, f.rotation_error, 100.0 * f.visibility_accuracy);
        format!(
            "{} held-out episodes ({:.2} s per generated flow); errors in pixels:\n{:<12} {:>8} {:>8} {:>12} {:>10} {:>10}\n{}\n{}\n{}\n{}\ngenerated (left) and true (right) tracks: {}",
            e.episodes, e.seconds_per_flow, "", "ADE", "FDE", "translation", "rotation", "visibility",
            row("model", &e.model), row("autoencoder", &e.autoencoder), row("zero motion", &e.zero_motion), row("mean flow", &e.mean_flow), e.picture
        )
    })?;
    Ok(e)
}
