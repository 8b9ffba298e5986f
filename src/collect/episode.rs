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

/// Runs one episode and builds its arrays. Returns the record, the arrays
/// (None when there is nothing to keep) and the number of frames rendered.
/// With `learned`, the flow comes from the learned tracker run offline on
/// every rendered frame; the stored full-rate tracks stay the oracle's.
pub fn collect_episode(env: &mut Env, renderer: &mut Renderer, job: &Job, cfg: &CollectConfig, noise: ExpertNoise, learned: Option<&LearnedTracker>) -> Result<(EpisodeRecord, Option<EpisodeArrays>, usize)> {
    let size = cfg.size;
    env.reset(job.seed)?;
    let mut expert = env.expert(noise, job.seed);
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
        return Ok((record, None, 2));
    };
    let queries = grid_in_box(&bbox, cfg.grid_h, cfg.grid_w);
    let mut tracker = OracleTracker::new();
    let obs = Observation { frame: &first, segmentation: Some(&seg), camera: &camera, world: env.world() };
    tracker.start(&obs, &queries)?;
    let mut tracks: Vec<Vec<TrackPoint>> = vec![tracker.step(&obs)?];

    let record_state = |env: &Env, proprio: &mut Vec<f64>, poses: &mut Vec<f64>, success: &mut Vec<bool>| {
        proprio.extend(env.robot().proprio(env.world()));
        for p in env.task().object_poses(env.world()) {
            poses.extend(p);
        }
        success.push(env.phase().success);
    };
    let (mut actions, mut proprio, mut poses, mut success) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    record_state(env, &mut proprio, &mut poses, &mut success);
    let mut frames = Vec::new();
    let mut frames_index = Vec::new();
    if cfg.frames_every > 0 {
        frames.extend_from_slice(&first.rgb);
        frames_index.push(0i64);
    }
    let mut rendered = 2;
    let mut video: Vec<Vec<u8>> = if learned.is_some() { vec![first.rgb.clone()] } else { vec![] };
    loop {
        let action = env.expert_action(expert.as_mut());
        let info = env.step(&action)?;
        actions.extend_from_slice(&action);
        record_state(env, &mut proprio, &mut poses, &mut success);
        let frame = env.render(renderer, true)?;
        rendered += 1;
        let obs = Observation { frame: &frame, segmentation: None, camera: &camera, world: env.world() };
        tracks.push(tracker.step(&obs)?);
        if learned.is_some() {
            video.push(frame.rgb.clone());
        }
        let step = env.steps();
        if cfg.frames_every > 0 && step % cfg.frames_every == 0 {
            frames.extend_from_slice(&frame.rgb);
            frames_index.push(step as i64);
        }
        if info.done {
            break;
        }
    }
    let length = env.steps();
    record.length = length;
    record.success = *success.last().unwrap_or(&false);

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
        record.reason = Some("the expert did not succeed".into());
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
