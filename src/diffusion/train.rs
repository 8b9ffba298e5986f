//! `genflow train-flow`: the training stages of the flow model.
//!
//! - `vae`: the autoencoder on single flow frames (reconstruction + KL).
//! - `decoder`: the decoder fine-tuned with the encoder frozen (the paper's first step).
//! - `spatial`: the conditioning encoders and the UNet without motion
//!   modules, on single frames (it stands in for the pretrained Stable
//!   Diffusion the paper starts from).
//! - `motion`: motion modules (from scratch) and LoRA, spatial base frozen.
//! - `joint`: after `vae`, the UNet with motion modules and everything trainable in one stage.
//! - `all`: vae, decoder, spatial, motion in turn.
//!
//! A run folder holds the resolved config, `metrics.csv`, `loss.png`, the
//! weights (`autoencoder.safetensors`, `denoiser.safetensors` and, with
//! `flow.ema_decay`, their moving average `denoiser_ema.safetensors`)
//! and `state.json`. A killed run, started again, resumes from the last
//! checkpoint (weights, AdamW's moments in `optimizer.bpk`, stage, step,
//! committed together) and ends with the tensors an uninterrupted run ends
//! with: every step's random numbers come from (seed, stage, step). A NaN
//! loss stops training with a message and leaves the last good checkpoint.

use anyhow::{bail, Context, Result};
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

use super::model::end_point;
use super::{training_frames, Autoencoder, Condition, Denoiser, FlowModelConfig, LatentSpace, Prediction, Scheduler};
use crate::data::{Dataset, FlowSample};
use crate::io::{write_state, Report, RunDir};
use crate::nn::{load_module as load, load_optimizer, save_module as save, save_optimizer, with_stable_ids};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Vae,
    Decoder,
    Spatial,
    Motion,
    Joint,
    All,
}

impl Stage {
    fn plan(self) -> Vec<Stage> {
        match self {
            Stage::All => vec![Stage::Vae, Stage::Decoder, Stage::Spatial, Stage::Motion],
            Stage::Joint => vec![Stage::Vae, Stage::Joint],
            s => vec![s],
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Stage::Vae => "vae",
            Stage::Decoder => "decoder",
            Stage::Spatial => "spatial",
            Stage::Motion => "motion",
            Stage::Joint => "joint",
            Stage::All => "all",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    pub steps: usize,
    pub lr: f64,
    pub batch: usize,
    /// Warm-up then a cosine down to a tenth of `lr` (`nn::warmup_cosine`);
    /// off: `lr` throughout (older configs).
    #[serde(default)]
    pub cosine: bool,
}

impl StageConfig {
    fn lr_at(&self, step: usize) -> f64 {
        if self.cosine {
            crate::nn::warmup_cosine(self.lr, step, self.steps)
        } else {
            self.lr
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFlowConfig {
    pub model: FlowModelConfig,
    pub vae: StageConfig,
    pub decoder: StageConfig,
    pub spatial: StageConfig,
    pub motion: StageConfig,
    pub joint: StageConfig,
    /// AdamW (the paper: weight decay 1e-2, betas (0.9, 0.999), eps 1e-8).
    pub weight_decay: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub epsilon: f32,
    /// Probability of dropping the condition in training (classifier-free guidance).
    pub cond_drop: f64,
    /// Min-SNR-gamma weighting of the denoiser's loss (Hang et al. 2023; 5 in
    /// their paper); absent: the plain mean squared error.
    #[serde(default)]
    pub min_snr_gamma: Option<f64>,
    /// Decay of an exponential moving average of the denoiser's weights,
    /// kept beside them (`denoiser_ema.safetensors`) and used for sampling
    /// and validation, e.g. 0.99 (lower for a stage's first steps: (1 + step)
    /// / (10 + step) while that is smaller); absent: the weights as trained.
    #[serde(default)]
    pub ema_decay: Option<f64>,
    /// Every k-th episode is held out for validation.
    pub holdout_every: usize,
    pub val_every: usize,
    pub checkpoint_every: usize,
}

impl TrainFlowConfig {
    /// Checks the values serde cannot (the `flow` section of a config).
    pub fn validate(&self) -> Result<()> {
        self.model.validate()?;
        for (name, st) in [("vae", &self.vae), ("decoder", &self.decoder), ("spatial", &self.spatial), ("motion", &self.motion), ("joint", &self.joint)] {
            if st.batch == 0 {
                bail!("flow.{name}.batch: expected at least 1, got 0");
            }
            if !(st.lr > 0.0 && st.lr.is_finite()) {
                bail!("flow.{name}.lr: expected a positive learning rate, got {}", st.lr);
            }
        }
        for (key, v) in [("flow.val_every", self.val_every), ("flow.checkpoint_every", self.checkpoint_every)] {
            if v == 0 {
                bail!("{key}: expected at least 1, got 0");
            }
        }
        if !(0.0..=1.0).contains(&self.cond_drop) {
            bail!("flow.cond_drop: expected a probability in 0..=1, got {}", self.cond_drop);
        }
        if let Some(d) = self.ema_decay {
            if !(d > 0.0 && d < 1.0) {
                bail!("flow.ema_decay: expected a decay in (0, 1), e.g. 0.99, got {d}");
            }
        }
        if let Some(g) = self.min_snr_gamma {
            if !(g > 0.0 && g.is_finite()) {
                bail!("flow.min_snr_gamma: expected a positive number (5 in Hang et al.), got {g}");
            }
        }
        Ok(())
    }

    fn stage(&self, s: Stage) -> &StageConfig {
        match s {
            Stage::Vae => &self.vae,
            Stage::Decoder => &self.decoder,
            Stage::Spatial => &self.spatial,
            Stage::Motion => &self.motion,
            Stage::Joint | Stage::All => &self.joint,
        }
    }
}

/// Where a run stands; rewritten atomically with every checkpoint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub completed: Vec<Stage>,
    /// The stage under way and the steps it has done.
    pub current: Option<(Stage, usize)>,
    /// Latents are multiplied by this to have unit variance (set when the denoiser stages start).
    pub latent_scale: Option<f32>,
    /// The training latents' mean per frame, channel and position
    /// ([T, c, h, w], unscaled), when `flow.model.centre_latents` is on.
    #[serde(default)]
    pub latent_mean: Option<Vec<f32>>,
    pub image_size: usize,
    pub t: usize,
    pub h: usize,
    pub w: usize,
    pub train_episodes: Vec<usize>,
    pub val_episodes: Vec<usize>,
    pub dataset: String,
    /// sha256 of the dataset's `manifest.json`: a resume on another dataset is refused.
    #[serde(default)]
    pub dataset_sha256: Option<String>,
    /// The point filters the dataset was collected with (generated flows
    /// are filtered the same way).
    #[serde(default)]
    pub filters: Option<crate::flow::FilterConfig>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MetricRow {
    pub stage: Stage,
    pub step: usize,
    pub loss: f64,
    pub val_loss: Option<f64>,
    pub steps_per_s: f64,
}

pub use crate::data::split;


/// A train-flow run folder, read back.
pub type Run = crate::io::SavedRun<TrainFlowConfig, RunState>;

impl Run {
    pub fn open(dir: &Path) -> Result<Self> {
        Self::read(dir, "train-flow")
    }

    pub fn load_autoencoder(&self, device: &Device) -> Result<Autoencoder> {
        let mut ae = self.config.model.init_autoencoder(device);
        load(&mut ae, &self.dir.join(AUTOENCODER_FILE))?;
        Ok(ae)
    }

    /// How the run's denoiser latents map onto its autoencoder's.
    pub fn latent_space(&self) -> Result<LatentSpace> {
        let scale = self.state.latent_scale.with_context(|| format!("{}: the flow model has no trained denoiser yet", self.dir.display()))?;
        if self.config.model.centre_latents && self.state.latent_mean.is_none() {
            bail!("{}: the config centres its latents but state.json holds no latent_mean", self.dir.display());
        }
        Ok(LatentSpace { scale, mean: self.state.latent_mean.clone().filter(|_| self.config.model.centre_latents) })
    }

    /// The denoiser to sample with: the weights' moving average where the
    /// run keeps one, else the weights as trained.
    pub fn load_denoiser(&self, device: &Device) -> Result<Denoiser> {
        let mut d = self.config.model.init_denoiser(self.state.image_size, device);
        load(&mut d, &self.dir.join(denoiser_file(self.config.ema_decay.is_some())))?;
        Ok(d)
    }
}



/// In-memory training data: normalised flow frames and conditions.
struct Data {
    samples: Vec<FlowSample>,
    /// Per episode: [T, 3, H, W] normalised values.
    frames: Vec<Vec<f32>>,
    /// Per episode: where its moving points end, (u, v) in [-1, 1].
    ends: Vec<[f32; 2]>,
    t: usize,
    h: usize,
    w: usize,
}

impl Data {
    fn load(ds: &Dataset, indices: &[usize], fill: bool) -> Result<Self> {
        let samples: Vec<FlowSample> = indices.iter().map(|&i| ds.sample(i)).collect::<Result<_>>()?;
        let m = &ds.manifest;
        let frames: Vec<Vec<f32>> = samples.iter().map(|s| training_frames(&s.flow, s.size, fill)).collect();
        let ends = samples
            .iter()
            .zip(&frames)
            .map(|(s, f)| end_point(f, &s.keypoint_pairs(), m.t, m.h, m.w, s.size))
            .collect();
        Ok(Self { samples, frames, ends, t: m.t, h: m.h, w: m.w })
    }

    fn frame_len(&self) -> usize {
        3 * self.h * self.w
    }

    /// Frames [B, 3, H, W]: (episode, frame) picks.
    fn frames_tensor(&self, picks: &[(usize, usize)], device: &Device) -> Tensor<4> {
        let n = self.frame_len();
        let v: Vec<f32> = picks.iter().flat_map(|&(e, k)| self.frames[e][k * n..(k + 1) * n].iter().copied()).collect();
        Tensor::from_data(TensorData::new(v, [picks.len(), 3, self.h, self.w]), device)
    }

    fn condition(&self, e: usize) -> Condition {
        Condition::of(&self.samples[e])
    }
}

/// The denoiser's loss: the mean squared error against its target (the
/// noise, x_0 or v), each item weighted by min-SNR-gamma when `gamma` is set
/// (Hang et al. 2023), which stops the nearly noise-free steps from
/// dominating the gradient.
fn denoiser_loss<const D: usize>(pred: Tensor<D>, target: Tensor<D>, ts: &[usize], scheduler: &Scheduler, prediction: Prediction, gamma: Option<f64>, device: &Device) -> Tensor<1> {
    let b = ts.len();
    let per_item: Tensor<1> = (pred - target).powi_scalar(2).reshape([b as i32, -1]).mean_dim(1).reshape([b]);
    match gamma {
        None => per_item.mean(),
        Some(gamma) => {
            let w: Vec<f32> = ts.iter().map(|&t| prediction.min_snr_weight(scheduler.alphas_cumprod[t], gamma) as f32).collect();
            (per_item * Tensor::<1>::from_data(TensorData::new(w, [b]), device)).mean()
        }
    }
}

/// Every frame's latent (the autoencoder's posterior mean), unscaled.
struct LatentCache {
    /// Per episode: [T, c, h, w] values.
    episodes: Vec<Vec<f32>>,
    dims: [usize; 3],
}

impl LatentCache {
    fn encode(ae: &Autoencoder, data: &Data, device: &Device) -> Self {
        let mut dims = [0; 3];
        let episodes = (0..data.frames.len())
            .map(|e| {
                let picks: Vec<(usize, usize)> = (0..data.t).map(|k| (e, k)).collect();
                let z = ae.encode(data.frames_tensor(&picks, device));
                let [_, c, h, w] = z.dims();
                dims = [c, h, w];
                z.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 latents")
            })
            .collect();
        Self { episodes, dims }
    }

    /// [B, K, c, h, w] latents of (episode, frames) picks, less the space's
    /// mean of their frame, times its scale.
    fn batch(&self, picks: &[(usize, Vec<usize>)], space: &LatentSpace, device: &Device) -> Tensor<5> {
        let [c, h, w] = self.dims;
        let n = c * h * w;
        let v: Vec<f32> = picks
            .iter()
            .flat_map(|(e, ks)| {
                ks.iter().flat_map(move |&k| {
                    let mean = space.mean.as_ref().map(|m| &m[k * n..(k + 1) * n]);
                    self.episodes[*e][k * n..(k + 1) * n].iter().enumerate().map(move |(j, x)| (x - mean.map_or(0.0, |m| m[j])) * space.scale)
                })
            })
            .collect();
        Tensor::from_data(TensorData::new(v, [picks.len(), picks[0].1.len(), c, h, w]), device)
    }

    /// The mean latent of every frame over the episodes ([T, c, h, w]).
    fn mean(&self) -> Vec<f32> {
        let len = self.episodes[0].len();
        let mut acc = vec![0f64; len];
        for e in &self.episodes {
            for (a, &x) in acc.iter_mut().zip(e) {
                *a += x as f64;
            }
        }
        acc.iter().map(|a| (a / self.episodes.len() as f64) as f32).collect()
    }

    /// 1 / std of the latents (less `mean`, when given) of the first `episodes` episodes.
    fn unit_variance_scale(&self, episodes: usize, mean: Option<&[f32]>) -> f32 {
        let (mut n, mut sum, mut squares) = (0usize, 0f64, 0f64);
        for e in self.episodes.iter().take(episodes) {
            for (j, &x) in e.iter().enumerate() {
                let x = x as f64 - mean.map_or(0.0, |m| m[j] as f64);
                (n, sum, squares) = (n + 1, sum + x, squares + x * x);
            }
        }
        let mean = sum / n.max(1) as f64;
        let var = squares / n.max(1) as f64 - mean * mean;
        (1.0 / var.max(0.0).sqrt().max(1e-6)) as f32
    }
}

/// Trains `stage` (and the stages before it that `all`/`joint` imply) into `dir`.
pub fn train(cfg: &TrainFlowConfig, dataset: &Path, dir: &Path, stage: Stage, device_kind: crate::nn::ComputeDevice, seed: u64, report: &dyn Report) -> Result<Vec<MetricRow>> {
    cfg.validate()?;
    let ds = Dataset::open(dataset)?;
    if ds.is_empty() {
        bail!("{}: the dataset has no episodes", dataset.display());
    }
    let run = RunDir::open(dir, "train-flow", cfg, |a, b| a == b)?;
    let dataset_sha256 = crate::data::file_sha256(&dataset.join("manifest.json"))?;
    let mut state = if let Some(s) = run.state::<RunState>()? {
        let trained = crate::data::TrainedOn { path: &s.dataset, sha256: s.dataset_sha256.as_deref(), episodes: s.train_episodes.iter().chain(&s.val_episodes).copied().max() };
        trained.ensure_same(dir, dataset, &dataset_sha256, ds.len())?;
        s
    } else {
        let (train_episodes, val_episodes) = split(ds.len(), cfg.holdout_every);
        RunState {
            image_size: ds.manifest.size,
            t: ds.manifest.t,
            h: ds.manifest.h,
            w: ds.manifest.w,
            train_episodes,
            val_episodes,
            dataset: dataset.display().to_string(),
            dataset_sha256: Some(dataset_sha256),
            filters: dataset_filters(&ds.manifest),
            ..Default::default()
        }
    };
    let fill = cfg.model.fill_static;
    let train_data = Data::load(&ds, &state.train_episodes, fill)?;
    let val_data = Data::load(&ds, &state.val_episodes, fill)?;
    // Written once the dataset has been read: a refused run leaves nothing behind.
    run.create(cfg)?;
    let metrics_path = dir.join("metrics.csv");
    let mut rows = crate::io::read_csv::<MetricRow>(&metrics_path)?;
    let device = crate::nn::device(device_kind, seed)?;
    for s in stage.plan() {
        if state.completed.contains(&s) {
            // Trained before: its weights must still be readable (a corrupt
            // file is not reported as trained).
            check_weights(cfg, dir, s, &state, &device)?;
            continue;
        }
        let start_step = match state.current {
            Some((cur, step)) if cur == s => step,
            _ => 0,
        };
        let ctx = StageRun { cfg, run: &run, s, data: &train_data, val: &val_data, device: &device, seed, report };
        match s {
            Stage::Vae | Stage::Decoder => ctx.autoencoder(&mut state, start_step, &mut rows)?,
            _ => ctx.denoiser(&mut state, start_step, &mut rows)?,
        }
        state.completed.push(s);
        state.current = None;
        write_state(dir, &state)?;
    }
    write_metrics(&metrics_path, &rows)?;
    Ok(rows)
}

/// The `filters` section of the collect config a dataset records.
pub fn dataset_filters(m: &crate::data::Manifest) -> Option<crate::flow::FilterConfig> {
    m.config.get("filters").and_then(|f| serde_json::from_value(f.clone()).ok())
}

/// The moving average's decay after `step` steps of a stage: `decay`, held
/// lower while the stage is young ((1 + step) / (10 + step), as diffusers'
/// EMA warms up), so that a short stage's average is not its first weights.
fn ema_decay_at(decay: f64, step: usize) -> f64 {
    decay.min((1 + step) as f64 / (10 + step) as f64)
}

const AUTOENCODER_FILE: &str = "autoencoder.safetensors";
const DENOISER_FILE: &str = "denoiser.safetensors";
const DENOISER_EMA_FILE: &str = "denoiser_ema.safetensors";

/// The denoiser weights sampling reads: their moving average where there is one.
fn denoiser_file(ema: bool) -> &'static str {
    if ema {
        DENOISER_EMA_FILE
    } else {
        DENOISER_FILE
    }
}

/// Fails, naming the file, when the weights a finished stage wrote do not load.
fn check_weights(cfg: &TrainFlowConfig, dir: &Path, s: Stage, state: &RunState, device: &Device) -> Result<()> {
    match s {
        Stage::Vae | Stage::Decoder => load(&mut cfg.model.init_autoencoder(device), &dir.join(AUTOENCODER_FILE)),
        _ => load(&mut cfg.model.init_denoiser(state.image_size, device), &dir.join(DENOISER_FILE))
            .and_then(|_| if cfg.ema_decay.is_some() { load(&mut cfg.model.init_denoiser(state.image_size, device), &dir.join(DENOISER_EMA_FILE)) } else { Ok(()) }),
    }
    .with_context(|| format!("the {} stage, trained before", s.name()))
}

struct StageRun<'a> {
    cfg: &'a TrainFlowConfig,
    run: &'a RunDir,
    s: Stage,
    data: &'a Data,
    val: &'a Data,
    device: &'a Device,
    seed: u64,
    report: &'a dyn Report,
}

fn write_metrics(path: &Path, rows: &[MetricRow]) -> Result<()> {
    crate::io::write_csv(path, rows)?;
    plot_metrics(path, rows)
}

/// `loss.png` beside the metrics file `path`: each stage's loss, one after another.
fn plot_metrics(path: &Path, rows: &[MetricRow]) -> Result<()> {
    let stages: Vec<Stage> = rows.iter().map(|r| r.stage).fold(vec![], |mut v, s| {
        if !v.contains(&s) {
            v.push(s)
        }
        v
    });
    let mut series = Vec::new();
    let mut offset = 0.0;
    for s in stages {
        let pts: Vec<(f64, f64)> = rows.iter().filter(|r| r.stage == s).map(|r| (offset + r.step as f64, r.loss)).collect();
        offset = pts.last().map_or(offset, |p| p.0);
        series.push(crate::io::Series::new(s.name(), pts));
    }
    let plot = crate::io::Plot { title: "train-flow: training loss per stage", x_label: "step (stages one after another)", y_label: "loss (log scale)", log_y: true, y_range: None };
    crate::io::line_plot(&path.with_file_name("loss.png"), &plot, &series)
}

/// AdamW's moments of the stage in training, beside its weights.
const OPTIMIZER_FILE: &str = "optimizer.bpk";

fn optimizer(cfg: &TrainFlowConfig) -> AdamWConfig {
    AdamWConfig::new().with_weight_decay(cfg.weight_decay).with_beta_1(cfg.beta1).with_beta_2(cfg.beta2).with_epsilon(cfg.epsilon)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

/// Where a stage's loop stands after one optimiser step.
struct Step {
    done: usize,
    start: usize,
    total: usize,
    loss: f64,
    t0: Instant,
}

impl StageRun<'_> {
    /// Progress, validation rows and checkpoints at their intervals (and at the stage's end).
    #[allow(clippy::too_many_arguments)]
    fn after_step<M: ModuleSnapshot>(
        &self,
        step: &Step,
        bar: &indicatif::ProgressBar,
        validate: impl FnOnce() -> Option<f64>,
        weights: impl FnOnce() -> Vec<(&'static str, M)>,
        opt: &ModuleOptimizer,
        state: &mut RunState,
        rows: &mut Vec<MetricRow>,
    ) -> Result<()> {
        bar.set_position(step.done as u64);
        bar.set_message(format!("{} {:.4}", self.s.name(), step.loss));
        let last = step.done == step.total;
        if step.done % self.cfg.val_every == 0 || last {
            let steps_per_s = (step.done - step.start) as f64 / step.t0.elapsed().as_secs_f64();
            rows.push(MetricRow { stage: self.s, step: step.done, loss: step.loss, val_loss: validate(), steps_per_s });
            self.report(bar, rows.last().unwrap());
        }
        if step.done % self.cfg.checkpoint_every == 0 || last {
            // Weights, moments, rows and step land together (`io::Commit`).
            state.current = Some((self.s, step.done));
            let commit = self.run.checkpoint()?;
            let stage = commit.staging();
            for (file, module) in weights() {
                save(&module, &stage.join(file))?;
            }
            save_optimizer(opt, &stage.join(OPTIMIZER_FILE))?;
            crate::io::write_csv(&stage.join("metrics.csv"), rows)?;
            write_state(stage, state)?;
            commit.finish()?;
            plot_metrics(&self.run.path().join("metrics.csv"), rows)?;
        }
        Ok(())
    }

    fn bar(&self, steps: usize, start: usize) -> indicatif::ProgressBar {
        let bar = self.report.bar(steps as u64, self.s.name());
        bar.set_position(start as u64);
        bar
    }

    /// A fresh AdamW for a stage that starts at step 0; the saved moments
    /// for one that continues (the file holds the current stage's).
    fn optimizer(&self, start: usize) -> Result<ModuleOptimizer> {
        let opt = optimizer(self.cfg).init();
        if start == 0 {
            return Ok(opt);
        }
        load_optimizer(opt, &self.run.path().join(OPTIMIZER_FILE)).with_context(|| format!("the {} stage to continue from", self.s.name()))
    }

    fn rng(&self, step: usize) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed ^ ((self.s as u64) << 56) ^ step as u64)
    }

    fn check(&self, loss: f64, step: usize) -> Result<()> {
        if !loss.is_finite() {
            return Err(self.run.non_finite(&format!("the {} loss became {loss}", self.s.name()), &format!("step {step}")));
        }
        Ok(())
    }

    fn autoencoder(&self, state: &mut RunState, start: usize, rows: &mut Vec<MetricRow>) -> Result<()> {
        let sc = self.cfg.stage(self.s);
        let ad = self.device.clone().autodiff();
        let path = self.run.path().join(AUTOENCODER_FILE);
        let mut ae = with_stable_ids(self.cfg.model.init_autoencoder(&ad), "autoencoder");
        if start > 0 || self.s == Stage::Decoder {
            load(&mut ae, &path).context("the autoencoder to continue from")?;
        }
        if self.s == Stage::Decoder {
            ae.encoder = ae.encoder.no_grad();
        }
        let mut opt = self.optimizer(start)?;
        let bar = self.bar(sc.steps, start);
        let t0 = Instant::now();
        let frames_per_ep = self.data.t;
        for step in start..sc.steps {
            let mut rng = self.rng(step);
            let picks: Vec<(usize, usize)> = (0..sc.batch).map(|_| (rng.random_range(0..self.data.samples.len()), rng.random_range(0..frames_per_ep))).collect();
            ad.seed(self.seed.wrapping_add(step as u64));
            let (loss, _) = ae.loss(self.data.frames_tensor(&picks, &ad), &self.cfg.model.autoencoder);
            let value = scalar(loss.clone());
            self.check(value, step)?;
            let grads = GradientsParams::from_grads(loss.backward(), &ae);
            ae = opt.step(sc.lr_at(step), ae, grads);
            let step = Step { done: step + 1, start, total: sc.steps, loss: value, t0 };
            self.after_step(&step, &bar, || self.validate_ae(&ae.valid()), || vec![(AUTOENCODER_FILE, ae.valid())], &opt, state, rows)?;
        }
        bar.finish_and_clear();
        Ok(())
    }

    fn validate_ae(&self, ae: &Autoencoder) -> Option<f64> {
        if self.val.samples.is_empty() {
            return None;
        }
        let picks: Vec<(usize, usize)> = (0..self.val.samples.len()).flat_map(|e| [(e, 0), (e, self.val.t / 2), (e, self.val.t - 1)]).collect();
        let x = self.val.frames_tensor(&picks, self.device);
        let recon = ae.decode(ae.encode(x.clone()));
        Some(scalar((recon - x).powi_scalar(2).mean()))
    }

    fn report(&self, bar: &indicatif::ProgressBar, r: &MetricRow) {
        let val = r.val_loss.map_or("-".into(), |v| format!("{v:.4}"));
        self.report.line(bar, &format!("{} step {}: loss {:.4}, held-out loss {val}", r.stage.name(), r.step, r.loss));
    }

    fn denoiser(&self, state: &mut RunState, start: usize, rows: &mut Vec<MetricRow>) -> Result<()> {
        let sc = self.cfg.stage(self.s);
        let ad = self.device.clone().autodiff();
        let ae = {
            let mut a = self.cfg.model.init_autoencoder(self.device);
            load(&mut a, &self.run.path().join(AUTOENCODER_FILE)).context("the trained autoencoder (train the vae stage first)")?;
            a
        };
        // The autoencoder is frozen here and encodes to its posterior mean,
        // so every frame's latent is computed once, not at every step.
        let latents = LatentCache::encode(&ae, self.data, self.device);
        let val_latents = LatentCache::encode(&ae, self.val, self.device);
        if self.cfg.model.centre_latents && state.latent_mean.is_none() {
            state.latent_mean = Some(latents.mean());
        }
        let mean = state.latent_mean.clone().filter(|_| self.cfg.model.centre_latents);
        let scale = *state.latent_scale.get_or_insert_with(|| latents.unit_variance_scale(16, mean.as_deref()));
        let space = LatentSpace { scale, mean };
        let prediction = self.cfg.model.prediction;
        let path = self.run.path().join(DENOISER_FILE);
        let mut model = with_stable_ids(self.cfg.model.init_denoiser(state.image_size, &ad), "denoiser");
        if start > 0 || matches!(self.s, Stage::Motion) {
            load(&mut model, &path).context("the denoiser to continue from (train the spatial stage first)")?;
        }
        // The average starts at the weights after the stage's first step (a
        // copy taken before it would draw the lazily initialised weights at
        // another point of the device's random stream than training without
        // one does) and is saved with every checkpoint.
        let mut ema = match self.cfg.ema_decay {
            Some(_) if start > 0 => {
                let mut e = self.cfg.model.init_denoiser(state.image_size, self.device);
                load(&mut e, &self.run.path().join(DENOISER_EMA_FILE)).context("the weights' moving average to continue from")?;
                Some(e)
            }
            _ => None,
        };
        let motion = matches!(self.s, Stage::Motion | Stage::Joint);
        if self.s == Stage::Motion {
            model.unet = model.unet.freeze_spatial();
            model.conditioning = model.conditioning.no_grad();
        }
        let scheduler = Scheduler::stable_diffusion();
        let mut opt = self.optimizer(start)?;
        let bar = self.bar(sc.steps, start);
        let t0 = Instant::now();
        for step in start..sc.steps {
            let mut rng = self.rng(step);
            let eps: Vec<usize> = (0..sc.batch).map(|_| rng.random_range(0..self.data.samples.len())).collect();
            let picks: Vec<(usize, Vec<usize>)> = eps.iter().map(|&e| (e, if motion { (0..self.data.t).collect() } else { vec![rng.random_range(0..self.data.t)] })).collect();
            let z = latents.batch(&picks, &space, &ad);
            let ts: Vec<usize> = (0..sc.batch).map(|_| rng.random_range(0..scheduler.steps())).collect();
            let keep: Vec<f32> = (0..sc.batch).map(|_| if rng.random::<f64>() < self.cfg.cond_drop { 0.0 } else { 1.0 }).collect();
            ad.seed(self.seed.wrapping_add(step as u64));
            let noise = Tensor::<5>::random(z.dims(), Distribution::Normal(0.0, 1.0), &ad);
            let x_t = scheduler.add_noise(z.clone(), noise.clone(), &ts);
            let target = prediction.target(&scheduler, z, noise, &ts);
            let conds: Vec<Condition> = eps.iter().map(|&e| self.data.condition(e)).collect();
            let refs: Vec<&Condition> = conds.iter().collect();
            let conditions = model.condition(&refs, self.data.w, None, &ad).masked(keep, &ad);
            let b = refs.len();
            let pred = model.unet.forward_with(x_t, &ts, conditions.tokens, conditions.embedding, motion);
            let mut loss = denoiser_loss(pred, target, &ts, &scheduler, prediction, self.cfg.min_snr_gamma, &ad);
            // The end-point head learns from its own error (the motion stage keeps the conditioning frozen).
            if let Some(end) = conditions.end.filter(|_| self.s != Stage::Motion) {
                let truth: Vec<f32> = eps.iter().flat_map(|&e| self.data.ends[e]).collect();
                let truth = Tensor::<2>::from_data(TensorData::new(truth, [b, 2]), &ad);
                loss = loss + (end - truth).powi_scalar(2).mean();
            }
            let value = scalar(loss.clone());
            self.check(value, step)?;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = opt.step(sc.lr_at(step), model, grads);
            if let Some(d) = self.cfg.ema_decay {
                ema = Some(match ema.take() {
                    Some(e) => crate::nn::ema_update(e, &model.valid(), ema_decay_at(d, step)),
                    None => model.valid(),
                });
            }
            let step = Step { done: step + 1, start, total: sc.steps, loss: value, t0 };
            // Validation scores the weights that sampling will use.
            let sampled = || ema.clone().unwrap_or_else(|| model.valid());
            let weights = || {
                let mut w = vec![(DENOISER_FILE, model.valid())];
                w.extend(ema.clone().map(|e| (DENOISER_EMA_FILE, e)));
                w
            };
            self.after_step(&step, &bar, || self.validate_denoiser(&val_latents, &sampled(), &space, motion), weights, &opt, state, rows)?;
        }
        bar.finish_and_clear();
        Ok(())
    }

    /// The denoiser's loss on held-out episodes at fixed timesteps and noise.
    fn validate_denoiser(&self, latents: &LatentCache, model: &Denoiser, space: &LatentSpace, motion: bool) -> Option<f64> {
        if self.val.samples.is_empty() {
            return None;
        }
        let scheduler = Scheduler::stable_diffusion();
        let n = self.val.samples.len().min(4);
        let picks: Vec<(usize, Vec<usize>)> = (0..n).map(|e| (e, if motion { (0..self.val.t).collect() } else { vec![self.val.t / 2] })).collect();
        let z = latents.batch(&picks, space, self.device);
        self.device.seed(12345);
        let noise = Tensor::<5>::random(z.dims(), Distribution::Normal(0.0, 1.0), self.device);
        let ts: Vec<usize> = (0..n).map(|i| (i * 997 + 250) % scheduler.steps()).collect();
        let x_t = scheduler.add_noise(z.clone(), noise.clone(), &ts);
        let target = self.cfg.model.prediction.target(&scheduler, z, noise, &ts);
        let conds: Vec<Condition> = (0..n).map(|e| self.val.condition(e)).collect();
        let refs: Vec<&Condition> = conds.iter().collect();
        let c = model.condition(&refs, self.val.w, None, self.device);
        Some(scalar((model.unet.forward_with(x_t, &ts, c.tokens, c.embedding, motion) - target).powi_scalar(2).mean()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::{AutoencoderConfig, Reconstruction};

    #[test]
    fn the_average_warms_up_then_keeps_its_decay() {
        assert_eq!(ema_decay_at(0.99, 0), 0.1);
        assert!((ema_decay_at(0.99, 90) - 0.91).abs() < 1e-12);
        assert_eq!(ema_decay_at(0.99, 5000), 0.99);
    }

    #[test]
    fn min_snr_weights_cap_only_the_low_noise_steps() {
        let gamma = 5.0;
        // SNR = abar / (1 - abar): 1 at abar 0.5 (kept), 9 at abar 0.9 (weighted 5 / 9).
        let eps = Prediction::Epsilon;
        assert!((eps.min_snr_weight(0.5, gamma) - 1.0).abs() < 1e-12);
        assert!((eps.min_snr_weight(0.9, gamma) - 5.0 / 9.0).abs() < 1e-12);
        // The same weighting in x_0 terms whatever the target: min(SNR, gamma).
        assert!((Prediction::Sample.min_snr_weight(0.9, gamma) - 5.0).abs() < 1e-12);
        assert!((Prediction::V.min_snr_weight(0.9, gamma) - 0.5).abs() < 1e-12);
        let s = Scheduler::stable_diffusion();
        let w: Vec<f64> = s.alphas_cumprod.iter().map(|&a| eps.min_snr_weight(a, gamma)).collect();
        assert!(w[0] < 0.01, "the least noisy step is nearly dropped: {}", w[0]);
        assert_eq!(w[999], 1.0, "the noisiest step keeps its full weight");
        assert!(w.windows(2).all(|p| p[1] >= p[0]), "the weight grows with the noise");
    }

    #[test]
    fn the_weighted_loss_scales_each_items_error() {
        let (_seeded, device) = crate::nn::seeded_for_test(4);
        let s = Scheduler::stable_diffusion();
        // Item 0 is off by 1 everywhere, item 1 by 2: squared errors 1 and 4.
        let pred = Tensor::<3>::from_data(TensorData::new(vec![1f32, 1.0, 1.0, 2.0, 2.0, 2.0], [2, 1, 3]), &device);
        let noise = Tensor::<3>::zeros([2, 1, 3], &device);
        let ts = [10, 900];
        let eps = Prediction::Epsilon;
        let plain: f32 = denoiser_loss(pred.clone(), noise.clone(), &ts, &s, eps, None, &device).into_scalar();
        assert!((plain - 2.5).abs() < 1e-6, "{plain}");
        let weighted: f32 = denoiser_loss(pred, noise, &ts, &s, eps, Some(5.0), &device).into_scalar();
        let want = (eps.min_snr_weight(s.alphas_cumprod[10], 5.0) * 1.0 + eps.min_snr_weight(s.alphas_cumprod[900], 5.0) * 4.0) / 2.0;
        assert!((weighted as f64 - want).abs() < 1e-5, "{weighted} vs {want}");
        assert!(weighted < plain, "the low-noise item counts less");
    }

    #[test]
    fn cached_latents_are_the_encoders_for_the_same_frames() {
        let (_seeded, device) = crate::nn::seeded_for_test(3);
        let ae = AutoencoderConfig { channels: 8, levels: 2, latent_channels: 4, kl_weight: 1e-6, reconstruction: Reconstruction::L1, upsample: Default::default(), out_norm: true }.init(&device);
        let (t, h, w) = (3, 8, 8);
        let frames: Vec<Vec<f32>> = (0..2).map(|e| (0..t * 3 * h * w).map(|i| ((i * 7 + e * 13) % 17) as f32 / 8.5 - 1.0).collect()).collect();
        let data = Data { samples: Vec::new(), frames, ends: Vec::new(), t, h, w };
        let cache = LatentCache::encode(&ae, &data, &device);
        let picks = vec![(1, vec![2, 0]), (0, vec![1, 1])];
        let got = cache.batch(&picks, &LatentSpace { scale: 0.5, mean: None }, &device);
        assert_eq!(got.dims(), [2, 2, 4, 2, 2]);
        let flat: Vec<(usize, usize)> = picks.iter().flat_map(|(e, ks)| ks.iter().map(move |&k| (*e, k))).collect();
        let want = ae.encode(data.frames_tensor(&flat, &device)).mul_scalar(0.5).reshape([2, 2, 4, 2, 2]);
        let diff: f32 = (got - want).abs().max().into_scalar();
        assert!(diff < 1e-5, "cache and encoder differ by {diff}");
        let all = [(0, vec![0, 1, 2]), (1, vec![0, 1, 2])];
        let scale = cache.unit_variance_scale(2, None);
        let unit = cache.batch(&all, &LatentSpace { scale, mean: None }, &device);
        let (m, v): (f32, f32) = (unit.clone().mean().into_scalar(), unit.powi_scalar(2).mean().into_scalar());
        assert!((v - m * m - 1.0).abs() < 1e-3, "unit variance after scaling: {}", v - m * m);
        // Centred: every frame's mean over the episodes is zero, and the variance still one.
        let mean = cache.mean();
        let scale = cache.unit_variance_scale(2, Some(&mean));
        let centred = cache.batch(&all, &LatentSpace { scale, mean: Some(mean) }, &device);
        let per_frame: f32 = centred.clone().mean_dim(0).abs().max().into_scalar();
        assert!(per_frame < 1e-5, "a frame's mean over the episodes is {per_frame}");
        let v: f32 = centred.powi_scalar(2).mean().into_scalar();
        assert!((v - 1.0).abs() < 1e-3, "unit variance after centring: {v}");
    }
}
