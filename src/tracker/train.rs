//! `train-tracker`: seeded clips from a dataset's training episodes, a
//! position loss over the refinement iterations and a visibility loss,
//! AdamW; validation on held-out episodes' clips; a run folder that resumes
//! after a kill (weights, config, state, metrics CSV and a loss PNG).
//!
//! Run folder (`io::RunDir`): `tracker.safetensors`, `config.json`, `state.json`,
//! `metrics.csv`, `loss.png`, `optimizer.bpk` (AdamW's moments). A resumed
//! run ends with the tensors and rows of an uninterrupted one.

use anyhow::{bail, Context, Result};
use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

use super::data::{load_episode, sample_clip, Clip, TrackingEpisode};
use super::model::{TrackerNet, WindowInput, WindowOutput, STRIDE};
use super::TrackerConfig;
use crate::data::Dataset;
use crate::nn::{load_module, load_optimizer, save_module, save_optimizer, with_stable_ids};

/// AdamW's moments, beside the weights.
const OPTIMIZER_FILE: &str = "optimizer.bpk";

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackerState {
    pub step: usize,
    pub size: usize,
    pub dataset: String,
    pub train_episodes: Vec<usize>,
    pub val_episodes: Vec<usize>,
    /// Seconds of training so far, over every resumed part.
    #[serde(default)]
    pub seconds: f64,
    /// The losses since the last metrics row (that row reports their mean).
    #[serde(default)]
    pub recent_losses: Vec<f64>,
    /// sha256 of the dataset's `manifest.json`: a resume on another dataset is refused.
    #[serde(default)]
    pub dataset_sha256: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrackerRow {
    pub step: usize,
    pub loss: f64,
    /// Held-out clips: mean end-point error of visible points (px) and
    /// visibility accuracy (%).
    #[serde(rename = "val_epe_px")]
    pub val_epe: Option<f64>,
    #[serde(rename = "val_visibility_pct")]
    pub val_vis: Option<f64>,
    pub steps_per_s: f64,
}

/// A trained (or training) tracker run folder.
pub type TrackerRun = crate::io::SavedRun<TrackerConfig, TrackerState>;

impl TrackerRun {
    pub fn open(dir: &Path) -> Result<Self> {
        Self::read(dir, "train-tracker")
    }

    pub fn load(&self, device: &Device) -> Result<TrackerNet> {
        let mut net = TrackerNet::new(&self.config.model, device);
        load_module(&mut net, &self.dir.join("tracker.safetensors"))?;
        Ok(net)
    }
}

/// A batch of clips as tensors and the window input.
struct Batch {
    frames: Tensor<4>,
    input: WindowInput,
    truth: Tensor<4>,
    position_weight: Tensor<4>,
    visible: Tensor<3>,
    visibility_mask: Tensor<3>,
    query_points: Vec<Vec<[f32; 2]>>,
}

fn batch(clips: &[Clip], cfg: &TrackerConfig, size: usize, device: &Device) -> Batch {
    let (b, n, s) = (clips.len(), cfg.points, cfg.model.window);
    let frames: Vec<f32> = clips.iter().flat_map(|c| c.frames.iter().copied()).collect();
    let cat = |f: &dyn Fn(&Clip) -> Vec<f32>| clips.iter().flat_map(f).collect::<Vec<f32>>();
    let truth = cat(&|c: &Clip| c.truth.iter().flat_map(|p| if p.u.is_finite() && p.v.is_finite() { [p.u, p.v] } else { [0.0, 0.0] }).collect());
    let weight = cat(&|c: &Clip| {
        c.truth.iter().zip(&c.active).map(|(p, a)| if p.u.is_finite() && p.v.is_finite() { a * if p.visible { 1.0 } else { cfg.occluded_weight } } else { 0.0 }).collect()
    });
    let visible = cat(&|c: &Clip| c.truth.iter().map(|p| if p.visible { 1.0 } else { 0.0 }).collect());
    let vis_mask = cat(&|c: &Clip| c.truth.iter().zip(&c.active).map(|(p, a)| if p.u.is_finite() { *a } else { 0.0 }).collect());
    let input = WindowInput {
        queries: Tensor::<3>::zeros([b, n, 1], device),
        query_xy: clips.iter().flat_map(|c| c.query_xy.iter().copied()).collect(),
        init_xy: clips.iter().flat_map(|c| c.init_xy.iter().copied()).collect(),
        init_vis: cat(&|c: &Clip| c.init_vis.clone()),
        active: cat(&|c: &Clip| c.active.clone()),
        b,
        n,
        s,
    };
    Batch {
        frames: Tensor::from_data(TensorData::new(frames, [b * (s + 1), 3, size, size]), device),
        input,
        truth: Tensor::from_data(TensorData::new(truth, [b, n, s, 2]), device),
        position_weight: Tensor::from_data(TensorData::new(weight, [b, n, s, 1]), device),
        visible: Tensor::from_data(TensorData::new(visible, [b, n, s]), device),
        visibility_mask: Tensor::from_data(TensorData::new(vis_mask, [b, n, s]), device),
        query_points: clips.iter().map(|c| c.query_xy.clone()).collect(),
    }
}

/// Runs the net on a batch: encodes the S + 1 frames of every clip, takes
/// the query features from the first, the window from the rest.
fn forward(net: &TrackerNet, batch: Batch) -> (WindowOutput, Batch) {
    forward_timed(net, batch, &mut StepTimes::default())
}

/// `forward`, adding the encoder's and the window's seconds to `times`
/// (the backend runs eagerly, so a clock around each part times it).
fn forward_timed(net: &TrackerNet, mut batch: Batch, times: &mut StepTimes) -> (WindowOutput, Batch) {
    let (b, s) = (batch.input.b, batch.input.s);
    let clock = Instant::now();
    let feats = net.encoder.forward(batch.frames.clone());
    times.encoder += clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let [_, c, h, w] = feats.dims();
    let feats = feats.reshape([b, s + 1, c, h, w]);
    let query_maps = feats.clone().slice([0..b, 0..1, 0..c, 0..h, 0..w]).reshape([b, c, h, w]);
    batch.input.queries = net.query_features(query_maps, &batch.query_points);
    let window = feats.slice([0..b, 1..s + 1, 0..c, 0..h, 0..w]).reshape([b * s, c, h, w]);
    let pyramid: Vec<Tensor<5>> = net
        .pyramid(window)
        .into_iter()
        .map(|m| {
            let [_, c, h, w] = m.dims();
            m.reshape([b, s, c, h, w])
        })
        .collect();
    let out = net.forward_window(&pyramid, &batch.input);
    times.window += clock.elapsed().as_secs_f64();
    (out, batch)
}

/// Seconds one training step spent in each part.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StepTimes {
    /// Cutting and jittering the clips.
    pub clips: f64,
    /// Building the batch's tensors.
    pub batch: f64,
    /// The CNN on the S + 1 frames of every clip.
    pub encoder: f64,
    /// The pyramid, the correlations and the transformer's iterations.
    pub window: f64,
    pub loss: f64,
    /// Gradients of everything above.
    pub backward: f64,
    /// AdamW with clipping.
    pub optimiser: f64,
}

impl StepTimes {
    pub fn total(&self) -> f64 {
        self.clips + self.batch + self.encoder + self.window + self.loss + self.backward + self.optimiser
    }

    /// Every part divided by `n` (totals over n steps -> per step).
    fn divided(&self, n: f64) -> Self {
        Self { clips: self.clips / n, batch: self.batch / n, encoder: self.encoder / n, window: self.window / n, loss: self.loss / n, backward: self.backward / n, optimiser: self.optimiser / n }
    }
}

/// The clips of training step `step`: episodes drawn by a generator seeded
/// by the run's seed and the step alone, so that a resumed run draws the same.
fn step_clips(train_eps: &[TrackingEpisode], cfg: &TrackerConfig, seed: u64, step: usize) -> Vec<Clip> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7ac6_0000_0000 ^ step as u64);
    let mut clips = Vec::with_capacity(cfg.batch);
    while clips.len() < cfg.batch {
        let e = &train_eps[rng.random_range(0..train_eps.len())];
        if let Some(c) = sample_clip(e, cfg, &mut rng) {
            clips.push(c);
        }
    }
    clips
}

/// One optimiser step of training step `step`; returns the net and the loss.
#[allow(clippy::too_many_arguments)]
fn train_step(net: TrackerNet, opt: &mut ModuleOptimizer, train_eps: &[TrackingEpisode], cfg: &TrackerConfig, size: usize, seed: u64, step: usize, device: &Device, times: &mut StepTimes) -> (TrackerNet, f64) {
    let clock = Instant::now();
    let clips = step_clips(train_eps, cfg, seed, step);
    times.clips += clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let b = batch(&clips, cfg, size, device);
    times.batch += clock.elapsed().as_secs_f64();
    let (out, b) = forward_timed(&net, b, times);
    let clock = Instant::now();
    let l = loss(&out, &b, cfg);
    let value = l.clone().into_scalar::<f32>() as f64;
    times.loss += clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let grads = GradientsParams::from_grads(l.backward(), &net);
    times.backward += clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let net = opt.step(learning_rate(cfg, step), net, grads);
    times.optimiser += clock.elapsed().as_secs_f64();
    (net, value)
}

/// Times `steps` training steps of a fresh net on `episodes` (the same
/// steps `train` takes): steps/s and the mean seconds per part.
pub fn profile_steps(cfg: &TrackerConfig, episodes: &[TrackingEpisode], steps: usize, seed: u64) -> Result<(f64, StepTimes)> {
    if episodes.is_empty() || steps == 0 {
        bail!("profiling the tracker's training needs at least one episode and one step");
    }
    let device = crate::nn::device(crate::nn::ComputeDevice::Flex, seed)?;
    let ad = device.autodiff();
    let size = episodes[0].size;
    let mut net = with_stable_ids(TrackerNet::new(&cfg.model, &ad), "tracker");
    let mut opt = optimiser(cfg);
    // One step unmeasured: first-touch allocations.
    let mut scratch = StepTimes::default();
    (net, _) = train_step(net, &mut opt, episodes, cfg, size, seed, 0, &ad, &mut scratch);
    let mut times = StepTimes::default();
    let t0 = Instant::now();
    for step in 1..=steps {
        (net, _) = train_step(net, &mut opt, episodes, cfg, size, seed, step, &ad, &mut times);
    }
    let rate = steps as f64 / t0.elapsed().as_secs_f64();
    Ok((rate, times.divided(steps as f64)))
}

fn optimiser(cfg: &TrackerConfig) -> ModuleOptimizer {
    AdamWConfig::new().with_weight_decay(cfg.weight_decay).with_grad_clipping(Some(GradientClippingConfig::Norm(1.0))).init()
}

/// The training loss: gamma-weighted L1 (in stride-4 cells) over the
/// iterations, plus weighted binary cross-entropy of visibility.
fn loss(out: &WindowOutput, batch: &Batch, cfg: &TrackerConfig) -> Tensor<1> {
    let k = out.positions.len();
    let norm = batch.position_weight.clone().sum().add_scalar(1e-6);
    let mut total: Option<Tensor<1>> = None;
    for (i, p) in out.positions.iter().enumerate() {
        let gamma = cfg.gamma.powi((k - 1 - i) as i32);
        let l1 = (p.clone() - batch.truth.clone()).abs().div_scalar(STRIDE) * batch.position_weight.clone();
        let term = (l1.sum() / norm.clone()).mul_scalar(gamma);
        total = Some(match total {
            Some(t) => t + term,
            None => term,
        });
    }
    let z = out.visibility.clone();
    // log(1 + exp(z)) - y z, written stably.
    let bce = relu(z.clone()) - z.clone() * batch.visible.clone() + z.abs().neg().exp().add_scalar(1.0).log();
    let vis = (bce * batch.visibility_mask.clone()).sum() / batch.visibility_mask.clone().sum().add_scalar(1e-6);
    total.expect("at least one iteration") + vis.mul_scalar(cfg.visibility_weight)
}

/// Held-out clips: mean end-point error (px) on visible active points and
/// visibility accuracy (%).
fn validate(net: &TrackerNet, clips: &[Clip], cfg: &TrackerConfig, size: usize, device: &Device) -> Option<(f64, f64)> {
    if clips.is_empty() {
        return None;
    }
    let (mut err, mut count, mut right, mut judged) = (0.0f64, 0usize, 0usize, 0usize);
    for chunk in clips.chunks(cfg.batch) {
        let (out, _) = forward(net, batch(chunk, cfg, size, device));
        let (xy, vis) = out.host();
        let truth = chunk.iter().flat_map(|c| c.truth.iter().zip(&c.active));
        for ((g, a), (p, v)) in truth.zip(xy.iter().zip(&vis)) {
            if *a == 0.0 || !g.u.is_finite() {
                continue;
            }
            judged += 1;
            if (*v > 0.5) == g.visible {
                right += 1;
            }
            if g.visible {
                err += (((p[0] - g.u).powi(2) + (p[1] - g.v).powi(2)) as f64).sqrt();
                count += 1;
            }
        }
    }
    Some((err / count.max(1) as f64, 100.0 * right as f64 / judged.max(1) as f64))
}

/// The tracker's schedule: `nn::warmup_cosine` over its steps.
pub fn learning_rate(cfg: &TrackerConfig, step: usize) -> f64 {
    crate::nn::warmup_cosine(cfg.lr, step, cfg.steps)
}

/// `loss.png` beside the metrics file `path` (the rows themselves are committed with the checkpoint).
fn plot_rows(path: &Path, rows: &[TrackerRow]) -> Result<()> {
    let mut series = vec![crate::io::Series::new("training loss", rows.iter().map(|r| (r.step as f64, r.loss)).collect())];
    let val: Vec<(f64, f64)> = rows.iter().filter_map(|r| r.val_epe.map(|e| (r.step as f64, e))).collect();
    if !val.is_empty() {
        series.push(crate::io::Series::new("held-out end-point error (px)", val));
    }
    let plot = crate::io::Plot { title: "train-tracker", x_label: "step", y_label: "loss, error (log scale)", log_y: true, y_range: None };
    crate::io::line_plot(&path.with_file_name("loss.png"), &plot, &series)
}

/// Trains a tracker on `dataset` into `dir` (resuming when it holds a run
/// of the same config). Returns the metric rows.
pub fn train(cfg: &TrackerConfig, dataset: &Path, dir: &Path, device_kind: crate::nn::ComputeDevice, seed: u64, report: &dyn crate::io::Report) -> Result<Vec<TrackerRow>> {
    cfg.validate()?;
    let ds = Dataset::open(dataset)?;
    if ds.is_empty() {
        bail!("{}: the dataset has no episodes", dataset.display());
    }
    let run = crate::io::RunDir::open(dir, "train-tracker", cfg, |a, b| a == b)?;
    let dataset_sha256 = crate::data::file_sha256(&dataset.join("manifest.json"))?;
    let mut state = if let Some(s) = run.state::<TrackerState>()? {
        let trained = crate::data::TrainedOn { path: &s.dataset, sha256: s.dataset_sha256.as_deref(), episodes: s.train_episodes.iter().chain(&s.val_episodes).copied().max() };
        trained.ensure_same(dir, dataset, &dataset_sha256, ds.len())?;
        s
    } else {
        let (train_episodes, val_episodes) = crate::data::split(ds.len(), cfg.holdout_every);
        TrackerState { step: 0, size: ds.manifest.size, dataset: dataset.display().to_string(), train_episodes, val_episodes, seconds: 0.0, recent_losses: vec![], dataset_sha256: Some(dataset_sha256.clone()) }
    };
    let load = |ids: &[usize]| ids.iter().map(|&i| load_episode(&ds, i)).collect::<Result<Vec<TrackingEpisode>>>();
    let train_eps = load(&state.train_episodes)?;
    let val_eps = load(&state.val_episodes)?;
    let size = state.size;
    run.create(cfg)?;
    // Fixed held-out clips.
    let mut vrng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a11);
    let val_clips: Vec<Clip> = if val_eps.is_empty() {
        vec![]
    } else {
        (0..8 * cfg.batch).filter_map(|i| sample_clip(&val_eps[i % val_eps.len()], cfg, &mut vrng)).collect()
    };
    let device = crate::nn::device(device_kind, seed)?;
    let ad = device.clone().autodiff();
    let weights = dir.join("tracker.safetensors");
    // Ids from paths, so that the saved AdamW moments find their parameters on resume.
    let mut net = with_stable_ids(TrackerNet::new(&cfg.model, &ad), "tracker");
    let mut opt = optimiser(cfg);
    if state.step > 0 {
        load_module(&mut net, &weights).context("the tracker to continue from")?;
        opt = load_optimizer(opt, &dir.join(OPTIMIZER_FILE)).context("the tracker to continue from")?;
    }
    let metrics_path = dir.join("metrics.csv");
    let mut rows: Vec<TrackerRow> = crate::io::read_csv::<TrackerRow>(&metrics_path)?.into_iter().filter(|r| r.step <= state.step).collect();
    let bar = report.bar(cfg.steps as u64, "tracker");
    bar.set_position(state.step as u64);
    let (t0, start, seconds0) = (Instant::now(), state.step, state.seconds);
    let mut recent = std::mem::take(&mut state.recent_losses);
    for step in state.step..cfg.steps {
        // A non-finite loss stops the run before anything of this step is saved.
        let value;
        (net, value) = train_step(net, &mut opt, &train_eps, cfg, size, seed, step, &ad, &mut StepTimes::default());
        if !value.is_finite() {
            return Err(run.non_finite(&format!("the tracker loss became {value}"), &format!("step {step}")));
        }
        recent.push(value);
        let done = step + 1;
        bar.set_position(done as u64);
        bar.set_message(format!("loss {value:.3}"));
        let last = done == cfg.steps;
        if done % cfg.val_every == 0 || last {
            let v = validate(&net.valid(), &val_clips, cfg, size, &device);
            let mean = recent.iter().sum::<f64>() / recent.len().max(1) as f64;
            recent.clear();
            let row = TrackerRow { step: done, loss: mean, val_epe: v.map(|x| x.0), val_vis: v.map(|x| x.1), steps_per_s: (done - start) as f64 / t0.elapsed().as_secs_f64() };
            report.line(&bar, &format!("step {done}: loss {mean:.4}, held-out end-point error {} px, visibility {} %", row.val_epe.map_or("-".into(), |x| format!("{x:.2}")), row.val_vis.map_or("-".into(), |x| format!("{x:.1}"))));
            rows.push(row);
        }
        if done % cfg.checkpoint_every == 0 || last {
            state.step = done;
            state.seconds = seconds0 + t0.elapsed().as_secs_f64();
            state.recent_losses = recent.clone();
            // Weights, moments, rows and step land together (`io::Commit`).
            let commit = run.checkpoint()?;
            let stage = commit.staging();
            save_module(&net.valid(), &stage.join("tracker.safetensors"))?;
            save_optimizer(&opt, &stage.join(OPTIMIZER_FILE))?;
            crate::io::write_csv(&stage.join("metrics.csv"), &rows)?;
            crate::io::write_state(stage, &state)?;
            commit.finish()?;
            plot_rows(&metrics_path, &rows)?;
        }
    }
    bar.finish_and_clear();
    Ok(rows)
}
