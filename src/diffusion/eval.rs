//! `eval flow`: a trained flow model on its held-out episodes, generated
//! flow against the truth on the filtered points, with each condition left
//! out in turn, beside the floors: the autoencoder alone, the oracle point
//! predictor, the mean flow of the training episodes and zero motion.

use anyhow::{bail, Result};
use image::RgbImage;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::{Condition, ConditionPart, OraclePredictor, Run, Sampling};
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


/// One row of `eval flow`: a flow source and its mean errors over the held-out episodes.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    pub name: String,
    pub errors: FlowErrors,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalFlow {
    pub checkpoint: String,
    pub dataset: String,
    pub episodes: usize,
    /// The sampling seed of the first held-out episode (episode j uses seed + j).
    pub seed: u64,
    /// Flows drawn and averaged per generated flow.
    pub samples: usize,
    /// The classifier-free guidance scale and DDIM steps the flows were drawn with.
    pub guidance: f32,
    pub ddim_steps: usize,
    /// Which denoiser weights sampled: `average` (the run keeps a moving average) or `last`.
    pub weights: &'static str,
    /// The model, the model with one condition left out at sampling, and the
    /// floors: the true flow through the autoencoder alone, the oracle point
    /// predictor, the mean flow of the training episodes and zero motion.
    pub rows: Vec<EvalRow>,
    pub seconds_per_flow: f64,
    /// With an end-point head: its mean distance (pixels) from the true end
    /// it learns (`end_point` of the flow as trained on), over the episodes.
    pub end_point_error: Option<f64>,
    pub picture: String,
}

impl EvalFlow {
    /// The row named `name`.
    pub fn row(&self, name: &str) -> Option<&FlowErrors> {
        self.rows.iter().find(|r| r.name == name).map(|r| &r.errors)
    }
}

fn add(a: &mut FlowErrors, b: &FlowErrors, n: f64) {
    a.ade += b.ade / n;
    a.fde += b.fde / n;
    a.translation_error += b.translation_error / n;
    a.end_translation_error += b.end_translation_error / n;
    a.end_reach += b.end_reach / n;
    a.rotation_error += b.rotation_error / n;
    a.visibility_accuracy += b.visibility_accuracy / n;
}

/// Row names, in the order printed.
pub const MODEL: &str = "model";
const ABLATIONS: [(&str, ConditionPart); 3] = [("model, no text", ConditionPart::Text), ("model, no image", ConditionPart::Image), ("model, no keypoints", ConditionPart::Keypoints)];
/// With `flow.model.end_anchor`: the model sampled without moving its end to the head's.
pub const UNANCHORED: &str = "model, no end anchor";
pub const AUTOENCODER: &str = "autoencoder";
pub const ORACLE: &str = "oracle points";
pub const MEAN_FLOW: &str = "mean flow";
pub const ZERO_MOTION: &str = "zero motion";

/// What `eval flow` computes beyond the model's row and the floors.
#[derive(Clone, Copy, Debug)]
pub struct EvalOptions {
    /// The rows with one condition left out at sampling (each costs as much as the model's row).
    pub ablations: bool,
    /// Flows drawn and averaged per generated flow; `None`: the run's `flow.model.samples`.
    pub samples: Option<usize>,
    /// Classifier-free guidance scale; `None`: the run's `flow.model.guidance`.
    pub guidance: Option<f32>,
    /// DDIM steps; `None`: the run's `flow.model.ddim_steps` (train-rl's
    /// flows may use fewer: `rl.ddim_steps`).
    pub ddim_steps: Option<usize>,
}

/// Held-out episodes of the run: generated flow vs truth on the filtered
/// points, with each condition left out in turn, beside the floors.
pub fn evaluate(checkpoint: &Path, dataset: &Path, seed: u64, opts: EvalOptions, kind: ComputeDevice) -> Result<EvalFlow> {
    let ablations = opts.ablations;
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
    let space = run.latent_space()?;
    let m = &run.config.model;
    let mut sampling = Sampling::of(m);
    if let Some(k) = opts.samples {
        if k == 0 {
            bail!("--samples: expected at least 1 flow per generated flow, got 0");
        }
        sampling.samples = k;
    }
    if let Some(g) = opts.guidance {
        if !g.is_finite() || g < 0.0 {
            bail!("--guidance: expected a finite scale >= 0 (1: the conditional model alone), got {g}");
        }
        sampling.guidance = g;
    }
    if let Some(k) = opts.ddim_steps {
        if k == 0 {
            bail!("--ddim-steps: expected at least 1 step, got 0");
        }
        sampling.steps = k;
    }
    let train: Vec<usize> = st.train_episodes.iter().copied().filter(|&i| i < ds.len()).collect();
    // Mean displacement per task over training episodes.
    let mut means = std::collections::HashMap::new();
    for &i in &train {
        means.entry(ds.manifest.episodes[i].task.clone()).or_insert_with(Vec::new).push(ds.sample(i)?.flow);
    }
    let means: std::collections::HashMap<String, Vec<(f32, f32, f32)>> = means.into_iter().map(|(k, v)| { let r: Vec<&Flow> = v.iter().collect(); (k, mean_displacement(&r)) }).collect();
    let mut oracle = OraclePredictor::fit(&ds, &train)?;
    let mut names = vec![MODEL];
    if ablations {
        names.extend(ABLATIONS.iter().map(|a| a.0));
    }
    let anchored = den.conditioning.end_point.is_some() && sampling.end_anchor;
    if anchored {
        names.push(UNANCHORED);
    }
    names.extend([AUTOENCODER, ORACLE, MEAN_FLOW, ZERO_MOTION]);
    let mut rows: Vec<EvalRow> = names.iter().map(|n| EvalRow { name: n.to_string(), errors: FlowErrors::default() }).collect();
    let n = held.len() as f64;
    let mut secs = 0.0;
    let mut picture = None;
    let mut end_point_error = den.conditioning.end_point.as_ref().map(|_| 0.0);
    for (j, &i) in held.iter().enumerate() {
        let sample = ds.sample(i)?;
        let cond = Condition::of(&sample);
        let pts: Vec<usize> = sample.filtered_indices.iter().map(|&p| p as usize).collect();
        let draw_seed = seed.wrapping_add(j as u64);
        let t0 = Instant::now();
        if let (Some(sum), Some(end)) = (end_point_error.as_mut(), den.conditioning.predict_end(super::image_tensor(&cond.image, cond.size, &dev))) {
            let e = super::model::end_values(&end)[0];
            let truth = super::end_point(&super::training_frames(&sample.flow, sample.size, m.fill_static), &cond.keypoints, st.t, st.h, st.w, sample.size);
            let half = sample.size as f64 / 2.0;
            *sum += ((e[0] - truth[0]) as f64).hypot((e[1] - truth[1]) as f64) * half / n;
        }
        let generated = den.generate(&ae, &cond, [st.t, st.h, st.w], &space, &sampling, draw_seed, &dev);
        secs += t0.elapsed().as_secs_f64() / n;
        let mut flows: Vec<(&str, Flow)> = vec![(MODEL, generated.clone())];
        if ablations {
            for (name, part) in ABLATIONS {
                let without = Sampling { drop: Some(part), ..sampling };
                flows.push((name, den.generate(&ae, &cond, [st.t, st.h, st.w], &space, &without, draw_seed, &dev)));
            }
        }
        if anchored {
            flows.push((UNANCHORED, den.generate(&ae, &cond, [st.t, st.h, st.w], &space, &Sampling { end_anchor: false, ..sampling }, draw_seed, &dev)));
        }
        flows.push((AUTOENCODER, reconstruct(&ae, &sample.flow, &cond.keypoints, sample.size, m.fill_static, &dev)));
        flows.push((ORACLE, oracle.predict(&sample)?.unwrap_or_else(|| zero_motion(&sample.flow))));
        flows.push((MEAN_FLOW, means.get(&sample.entry.task).map(|d| apply_displacement(&sample.flow, d)).unwrap_or_else(|| zero_motion(&sample.flow))));
        flows.push((ZERO_MOTION, zero_motion(&sample.flow)));
        for (name, flow) in &flows {
            let row = rows.iter_mut().find(|r| r.name == *name).expect("a named row");
            add(&mut row.errors, &flow_errors(flow, &sample.flow, &pts), n);
        }
        if picture.is_none() {
            picture = Some(write_picture(checkpoint, &sample, &generated, &pts)?);
        }
    }
    Ok(EvalFlow {
        checkpoint: checkpoint.display().to_string(),
        dataset: dataset.display().to_string(),
        episodes: held.len(),
        seed,
        samples: sampling.samples,
        guidance: sampling.guidance,
        ddim_steps: sampling.steps,
        weights: if run.config.ema_decay.is_some() { "average" } else { "last" },
        rows,
        seconds_per_flow: secs,
        end_point_error,
        picture: picture.unwrap_or_default(),
    })
}

/// Generated (left) beside true (right) tracks of one episode: `eval_flow.png`.
fn write_picture(checkpoint: &Path, sample: &crate::data::FlowSample, generated: &Flow, pts: &[usize]) -> Result<String> {
    let sz = sample.size as u32;
    let base = RgbImage::from_raw(sz, sz, sample.first_frame.clone()).expect("S x S x 3");
    let (mut a, mut b) = (base.clone(), base);
    let r = (sample.size as i32 / 128).max(1);
    draw_tracks(&mut a, &point_tracks(generated, pts), r);
    draw_tracks(&mut b, &point_tracks(&sample.flow, pts), r);
    let mut both = RgbImage::new(2 * sz + 4, sz);
    image::imageops::replace(&mut both, &a, 0, 0);
    image::imageops::replace(&mut both, &b, (sz + 4) as i64, 0);
    let path = checkpoint.join("eval_flow.png");
    write_png(&both, &path)?;
    Ok(path.display().to_string())
}
