//! One episode of `collect`: rollout, detection, keypoints, tracking, flow,
//! filters.

use anyhow::Result;

use super::{CollectConfig, Job, Keep};
use crate::data::{EpisodeArrays, EpisodeRecord};
use crate::env::Env;
use crate::flow::{grid_in_box, moving_mask, resample_indices, sample_points, segment_mask, Detector, Flow, SegmentationDetector};
use crate::sim::Renderer;
use crate::tasks::ExpertNoise;
use crate::tracker::{LearnedTracker, Observation, OracleTracker, PointTracker, TrackPoint};

/// Who acts in an episode: the task's scripted expert, or a trained
/// genflow policy (a train-rl run; it acts on its own observations, which
/// its RL env builds, every action held for its action repeat).
pub enum Driver<'a> {
    Expert(ExpertNoise),
    Policy(&'a mut crate::rl::Policy),
}

/// What one episode records while it runs.
struct Recorder {
    camera: crate::sim::Camera,
    tracker: OracleTracker,
    tracks: Vec<Vec<TrackPoint>>,
    actions: Vec<f64>,
    proprio: Vec<f64>,
    poses: Vec<f64>,
    success: Vec<bool>,
    frames: Vec<u8>,
    frames_index: Vec<i64>,
    video: Vec<Vec<u8>>,
    keep_video: bool,
    rendered: usize,
    frames_every: usize,
}

impl Recorder {
    fn record_state(&mut self, env: &Env) {
        self.proprio.extend(env.robot().proprio(env.world()));
        for p in env.task().object_poses(env.world()) {
            self.poses.extend(p);
        }
        self.success.push(env.phase().success);
    }

    /// After every environment step: the action, the state, a frame and the tracks.
    fn after_step(&mut self, env: &mut Env, renderer: &mut Renderer, action: &[f64]) -> Result<()> {
        self.actions.extend_from_slice(action);
        self.record_state(env);
        let frame = env.render(renderer, true)?;
        self.rendered += 1;
        let obs = Observation { frame: &frame, segmentation: None, camera: &self.camera, world: env.world() };
        self.tracks.push(self.tracker.step(&obs)?);
        if self.keep_video {
            self.video.push(frame.rgb.clone());
        }
        let step = env.steps();
        if self.frames_every > 0 && step % self.frames_every == 0 {
            self.frames.extend_from_slice(&frame.rgb);
            self.frames_index.push(step as i64);
        }
        Ok(())
    }
}

/// Runs one episode with the scripted expert and builds its arrays. Returns
/// the record, the arrays (None when there is nothing to keep) and the
/// number of frames rendered.
/// With `learned`, the flow comes from the learned tracker run offline on
/// every rendered frame; the stored full-rate tracks stay the oracle's.
pub fn collect_episode(env: &mut Env, renderer: &mut Renderer, job: &Job, cfg: &CollectConfig, noise: ExpertNoise, learned: Option<&LearnedTracker>) -> Result<(EpisodeRecord, Option<EpisodeArrays>, usize)> {
    run_episode(Some(env), renderer, job, cfg, Driver::Expert(noise), learned)
}

/// `collect_episode` with either driver; `env` is the expert's (a policy
/// brings its own).
pub fn run_episode(env: Option<&mut Env>, renderer: &mut Renderer, job: &Job, cfg: &CollectConfig, driver: Driver, learned: Option<&LearnedTracker>) -> Result<(EpisodeRecord, Option<EpisodeArrays>, usize)> {
    match driver {
        Driver::Expert(noise) => {
            let Some(env) = env else { anyhow::bail!("an expert episode needs its env") };
            env.reset(job.seed)?;
            let mut expert = env.expert(noise, job.seed);
            let mut st = match start(env, renderer, job, cfg, learned.is_some())? {
                Ok(st) => st,
                Err(record) => return Ok((record, None, 2)),
            };
            loop {
                let action = env.expert_action(expert.as_mut());
                let info = env.step(&action)?;
                st.rec.after_step(env, renderer, &action)?;
                if info.done {
                    break;
                }
            }
            finish(env, st, job, cfg, learned, false)
        }
        Driver::Policy(p) => {
            p.env.reset(job.seed, job.seed)?;
            let mut st = match start(&mut p.env.env, renderer, job, cfg, learned.is_some())? {
                Ok(st) => st,
                Err(record) => return Ok((record, None, 2)),
            };
            let mut obs = p.env.observe()?;
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(job.seed);
            loop {
                let a = p.agent.act(&obs, 0.0, &mut rng);
                let mut over = false;
                let out = p.env.step_with(&a, &mut |env, full, info| {
                    over |= info.done;
                    st.rec.after_step(env, renderer, full)
                })?;
                obs = out.obs;
                if out.done || over {
                    break;
                }
            }
            finish(&p.env.env, st, job, cfg, learned, true)
        }
    }
}

/// The first frame, the object's box, the keypoint grid and the tracker's start.
struct Started {
    record: EpisodeRecord,
    first: crate::sim::Frame,
    seg: crate::sim::Segmentation,
    queries: Vec<[f32; 2]>,
    bbox: crate::flow::BBox,
    camera: crate::sim::Camera,
    object_bodies: Vec<usize>,
    rec: Recorder,
}

/// Starts an episode on a reset env; Err(record) when the object is not in view.
fn start(env: &mut Env, renderer: &mut Renderer, job: &Job, cfg: &CollectConfig, keep_video: bool) -> Result<std::result::Result<Started, EpisodeRecord>> {
    let size = cfg.size;
    let camera = env.camera(size, size);
    let object_bodies = env.task().object_bodies().to_vec();
    let text = env.spec().description;

    let first = env.render(renderer, true)?;
    let seg = env.segment(renderer)?;
    let mut record = EpisodeRecord {
        task: job.task.into(),
        robot: job.robot.name().into(),
        index: job.index,
        seed: job.seed,
        success: false,
        kept: false,
        reason: None,
        length: 0,
        points_passed: 0,
        file: None,
        sha256: None,
    };
    let Some(bbox) = SegmentationDetector::default().detect(&first, &seg, &object_bodies, text) else {
        record.reason = Some("the object is not in view in the first frame".into());
        return Ok(Err(record));
    };
    let queries = grid_in_box(&bbox, cfg.grid_h, cfg.grid_w);
    let mut tracker = OracleTracker::new();
    let obs = Observation { frame: &first, segmentation: Some(&seg), camera: &camera, world: env.world() };
    tracker.start(&obs, &queries)?;
    let tracks: Vec<Vec<TrackPoint>> = vec![tracker.step(&obs)?];
    let mut rec = Recorder {
        camera: camera.clone(),
        tracker,
        tracks,
        actions: vec![],
        proprio: vec![],
        poses: vec![],
        success: vec![],
        frames: vec![],
        frames_index: vec![],
        video: if keep_video { vec![first.rgb.clone()] } else { vec![] },
        keep_video,
        rendered: 2,
        frames_every: cfg.frames_every,
    };
    rec.record_state(env);
    if cfg.frames_every > 0 {
        rec.frames.extend_from_slice(&first.rgb);
        rec.frames_index.push(0i64);
    }
    Ok(Ok(Started { record, first, seg, queries, bbox, camera, object_bodies, rec }))
}

/// Builds the episode's arrays from what it recorded.
fn finish(env: &Env, st: Started, job: &Job, cfg: &CollectConfig, learned: Option<&LearnedTracker>, policy_driven: bool) -> Result<(EpisodeRecord, Option<EpisodeArrays>, usize)> {
    let size = cfg.size;
    let Started { mut record, first, seg, queries, bbox, camera, object_bodies, rec } = st;
    let Recorder { tracks, actions, proprio, poses, success, frames, frames_index, video, rendered, .. } = rec;
    let length = env.steps();
    record.length = length;
    // An expert's episode counts when it ends in success; a policy's when it
    // succeeded at any step (as train-rl and eval count it).
    record.success = if policy_driven { success.iter().any(|&s| s) } else { *success.last().unwrap_or(&false) };

    let flow_index = resample_indices(tracks.len(), cfg.t);
    let flow = match learned {
        Some(l) => {
            let refs: Vec<&[u8]> = video.iter().map(|f| f.as_slice()).collect();
            Flow::from_tracks(&l.track_video(&refs, &queries), &flow_index, cfg.grid_h, cfg.grid_w)
        }
        None => Flow::from_tracks(&tracks, &flow_index, cfg.grid_h, cfg.grid_w),
    };
    let moving = moving_mask(&flow, cfg.filters.moving_threshold(size));
    let on_object = segment_mask(&queries, &seg, &object_bodies, cfg.filters.segment_rule, cfg.filters.area_threshold(size));
    let both: Vec<bool> = moving.iter().zip(&on_object).map(|(a, b)| *a && *b).collect();
    record.points_passed = both.iter().filter(|&&b| b).count();
    let filtered = sample_points(&both, cfg.filters.points, job.seed ^ 0xF17E);

    record.kept = match cfg.keep {
        Keep::All => true,
        Keep::Success => record.success,
    };
    if !record.success {
        record.reason = Some(if policy_driven { "the policy did not succeed" } else { "the expert did not succeed" }.into());
    }
    if record.points_passed == 0 {
        record.kept = false;
        record.reason = Some("no keypoint passed the moving and segment filters".into());
    }
    let n = queries.len();
    let arrays = EpisodeArrays {
        size,
        first_frame: first.rgb.clone(),
        first_depth: first.depth.clone().unwrap_or_default(),
        first_segmentation: seg.body.iter().map(|&b| b as i64).collect(),
        frames,
        frames_index,
        flow,
        flow_frame_index: flow_index.iter().map(|&i| i as i64).collect(),
        keypoints: queries.iter().flatten().copied().collect(),
        tracks: cfg.store_tracks.then(|| tracks.iter().flat_map(|f| f.iter().flat_map(|p| [p.u, p.v, p.visible as u8 as f32])).collect()),
        moving_mask: moving,
        segment_mask: on_object,
        filtered_indices: filtered.iter().map(|&i| i as i64).collect(),
        bbox: bbox.to_array(),
        action_dim: env.robot().action_dim(),
        actions,
        proprio_dim: env.robot().proprio(env.world()).len(),
        proprio,
        objects: object_bodies.len(),
        object_poses: poses,
        success,
        intrinsics: camera.intrinsics.matrix(),
        extrinsics: camera.extrinsics_opencv(),
    };
    debug_assert_eq!(arrays.keypoints.len(), 2 * n);
    Ok((record, Some(arrays), rendered))
}
