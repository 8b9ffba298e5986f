//! A trained flow model ready to generate: from an environment's current
//! state (first frame, text, keypoints in the object's box) to a flow
//! post-processed as `collect` does it (moving and segment filters, then a
//! fixed number of points). `generate` and the RL reward both use it.

use anyhow::{bail, Context, Result};
use burn::tensor::Device;
use std::path::Path;

use super::{Autoencoder, Condition, Denoiser, LatentSpace, Run, Sampling};
use crate::env::Env;
use crate::flow::{grid_in_box, moving_mask, resample_indices, sample_points, segment_mask, Detector, FilterConfig, Flow, SegmentationDetector};
use crate::tasks::ExpertNoise;
use crate::tracker::{Observation, OracleTracker, PointTracker, TrackPoint};
use crate::sim::{Frame, Segmentation};

pub struct FlowGenerator {
    pub run: Run,
    autoencoder: Autoencoder,
    denoiser: Denoiser,
    space: LatentSpace,
    pub filters: FilterConfig,
    /// DDIM steps, guidance and draws per flow (the run's config; RL may set fewer steps).
    pub sampling: Sampling,
    device: Device,
}

/// A generated flow with its condition and the points kept by the filters.
#[derive(Clone, Debug)]
pub struct GeneratedFlow {
    pub flow: Flow,
    pub condition: Condition,
    /// Grid indices of the kept points (at most `filters.points`).
    pub points: Vec<usize>,
}

impl FlowGenerator {
    /// Loads the run in `dir` (its autoencoder and denoiser must be trained).
    pub fn open(dir: &Path, device: Device) -> Result<Self> {
        let run = Run::open(dir)?;
        let space = run.latent_space()?;
        let autoencoder = run.load_autoencoder(&device)?;
        let denoiser = run.load_denoiser(&device)?;
        // Runs trained before the filters were recorded read them from their dataset.
        let filters = match run.state.filters.clone() {
            Some(f) => f,
            None => crate::data::Manifest::load(Path::new(&run.state.dataset))
                .ok()
                .and_then(|m| super::train::dataset_filters(&m))
                .with_context(|| format!("{}: the run does not record its point filters, and its dataset {} does not give them", dir.display(), run.state.dataset))?,
        };
        let sampling = Sampling::of(&run.config.model);
        Ok(Self { run, autoencoder, denoiser, space, filters, sampling, device })
    }

    /// Image size the model was trained on.
    pub fn image_size(&self) -> usize {
        self.run.state.image_size
    }

    /// Frames of a generated flow.
    pub fn frames(&self) -> usize {
        self.run.state.t
    }

    /// A flow for `cond`, unfiltered.
    pub fn generate(&self, cond: &Condition, seed: u64) -> Flow {
        let st = &self.run.state;
        self.denoiser.generate(&self.autoencoder, cond, [st.t, st.h, st.w], &self.space, &self.sampling, seed, &self.device)
    }

    /// Renders the environment's current state and generates its flow.
    pub fn from_env(&self, env: &mut Env, seed: u64) -> Result<GeneratedFlow> {
        let mut r = env.renderer(self.image_size())?;
        let frame = env.render(&mut r, true)?;
        let seg = env.segment(&mut r)?;
        self.from_frame(env, &frame, &seg, seed)
    }

    /// Generates the flow of a first frame (rendered at the model's size,
    /// with its segmentation) of `env`'s task; the kept points pass the
    /// moving filter and lie on the task's object (the points on the object
    /// only, should nothing move).
    pub fn from_frame(&self, env: &Env, frame: &Frame, seg: &Segmentation, seed: u64) -> Result<GeneratedFlow> {
        let (condition, on) = self.condition_of(env, frame, seg)?;
        let flow = self.generate(&condition, seed);
        let points = self.filter(&flow, Some(&on), seed);
        Ok(GeneratedFlow { flow, condition, points })
    }

    /// The condition of a first frame and which grid keypoints lie on the task's object.
    fn condition_of(&self, env: &Env, frame: &Frame, seg: &Segmentation) -> Result<(Condition, Vec<bool>)> {
        let st = &self.run.state;
        let size = st.image_size;
        if frame.width != size || frame.height != size {
            bail!("a {}x{} frame for a flow model trained on {size}x{size} images", frame.width, frame.height);
        }
        let bodies = env.task().object_bodies().to_vec();
        let text = env.spec().description.to_string();
        let bbox = SegmentationDetector::default().detect(frame, seg, &bodies, &text).context("the task's object is not in view")?;
        let keypoints = grid_in_box(&bbox, st.h, st.w);
        let on = segment_mask(&keypoints, seg, &bodies, self.filters.segment_rule, self.filters.area_threshold(size));
        Ok((Condition { text, image: frame.rgb.clone(), size, keypoints }, on))
    }

    /// The flow that the scripted expert (without noise) makes from `env`'s
    /// initial condition of `seed`, tracked by the oracle on the same grid
    /// and post-processed like a generated flow: train-rl's `expert` flow
    /// source, the flow a perfect flow model would give. `env` is reset.
    pub fn expert_flow(&self, env: &mut Env, seed: u64) -> Result<GeneratedFlow> {
        let st = &self.run.state;
        env.reset(seed)?;
        let mut renderer = env.renderer(self.image_size())?;
        let frame = env.render(&mut renderer, true)?;
        let seg = env.segment(&mut renderer)?;
        let (condition, on) = self.condition_of(env, &frame, &seg)?;
        let camera = env.camera(frame.width, frame.height);
        let mut tracker = OracleTracker::new();
        let obs = Observation { frame: &frame, segmentation: Some(&seg), camera: &camera, world: env.world() };
        tracker.start(&obs, &condition.keypoints)?;
        let mut tracks: Vec<Vec<TrackPoint>> = vec![condition.keypoints.iter().map(|k| TrackPoint { u: k[0], v: k[1], visible: true }).collect()];
        let mut expert = env.expert(ExpertNoise::NONE, seed);
        loop {
            let action = env.expert_action(expert.as_mut());
            let done = env.step(&action)?.done;
            let last = tracks.last().expect("the first frame");
            let now = tracker.project(env.world(), &camera).into_iter().zip(last).map(|(p, l)| p.map_or(*l, |[u, v]| TrackPoint { u: u as f32, v: v as f32, visible: true })).collect();
            tracks.push(now);
            if done {
                break;
            }
        }
        let flow = Flow::from_tracks(&tracks, &resample_indices(tracks.len(), st.t), st.h, st.w);
        let points = self.filter(&flow, Some(&on), seed);
        Ok(GeneratedFlow { flow, condition, points })
    }

    /// The post-processing of `collect`: moving filter (and the segment
    /// filter where `on_object` is given), then `filters.points` points.
    /// When nothing passes the moving filter, the points on the object are used.
    pub fn filter(&self, flow: &Flow, on_object: Option<&[bool]>, seed: u64) -> Vec<usize> {
        let moving = moving_mask(flow, self.filters.moving_threshold(self.image_size()));
        let keep: Vec<bool> = match on_object {
            Some(on) => moving.iter().zip(on).map(|(a, b)| *a && *b).collect(),
            None => moving.clone(),
        };
        let points = sample_points(&keep, self.filters.points, seed);
        match (points.is_empty(), on_object) {
            (true, Some(on)) => sample_points(on, self.filters.points, seed),
            _ => points,
        }
    }
}
