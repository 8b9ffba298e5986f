//! `eval flow`: a trained flow model on its held-out episodes, generated
//! flow against the truth on the filtered points, beside the autoencoder
//! alone, zero motion and the mean flow of the training episodes.

use anyhow::{bail, Context, Result};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::{Condition, Run};
use crate::data::Dataset;
use crate::flow::{apply_displacement, draw_tracks, flow_errors, mean_displacement, point_tracks, zero_motion, Flow, FlowErrors};
use crate::io::write_png;
use crate::nn::{device, ComputeDevice};

/// A flow through the autoencoder and back (every frame), normalised as in training.
fn reconstruct(ae: &super::Autoencoder, flow: &Flow, keypoints: &[[f32; 2]], size: usize, fill: bool, dev: &burn::tensor::Device) -> Flow {
    let v = super::training_frames(flow, size, fill);
    let x = burn::tensor::Tensor::<4>::from_data(burn::tensor::TensorData::new(v, [flow.t, 3, flow.h, flow.w]), dev);
    let out: Vec<f32> = ae.decode(ae.encode(x)).into_data().convert::<f32>().try_into_vec::<f32>().expect("f32");
    super::denormalise_flow(&out, keypoints, flow.t, flow.h, flow.w, size)
}


#[derive(Serialize, Default, Clone, Copy)]
struct Scores {
    model: FlowErrors,
    autoencoder: FlowErrors,
    zero_motion: FlowErrors,
    mean_flow: FlowErrors,
}

#[derive(Clone, Debug, Serialize)]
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
pub fn evaluate(checkpoint: &Path, dataset: &Path, seed: u64, kind: ComputeDevice) -> Result<EvalFlow> {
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
            draw_tracks(&mut a, &point_tracks(&generated, &pts), r);
            draw_tracks(&mut b, &point_tracks(&sample.flow, &pts), r);
            let mut both = RgbImage::new(2 * sz + 4, sz);
            image::imageops::replace(&mut both, &a, 0, 0);
            image::imageops::replace(&mut both, &b, (sz + 4) as i64, 0);
            let path = checkpoint.join("eval_flow.png");
            write_png(&both, &path)?;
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
    Ok(e)
}
