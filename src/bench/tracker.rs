//! `genflow bench tracker`: tracking frames/s and a training step part by part.

use anyhow::Result;
use serde::Serialize;
use std::time::Instant;

use crate::nn::ComputeDevice;
use crate::tracker::data::TrackingEpisode;
use crate::tracker::model::TrackerNet;
use crate::tracker::{track_offline, track_online, Query, TrackPoint, TrackerConfig};

/// One tracking measurement.
#[derive(Serialize)]
pub struct BenchRow {
    pub size: usize,
    pub mode: &'static str,
    pub points: usize,
    pub frames_per_s: f64,
}

/// Frames/s offline, online (the model's stride) and online with a window
/// at every frame (what RL runs), at 128 and 256 px for 128 points. The
/// weights do not change the cost, so an untrained net of the config's
/// size runs on a synthetic video (a textured square moving across noise).
pub fn run(cfg: &TrackerConfig, frames: usize, train_steps: usize) -> Result<BenchReport> {
    let dev = crate::nn::device(ComputeDevice::Flex, 0)?;
    let net = TrackerNet::new(&cfg.model, &dev);
    let m = &cfg.model;
    let mut rows = Vec::new();
    for size in [128usize, 256] {
        let video = synthetic_video(size, frames);
        let refs: Vec<&[u8]> = video.iter().map(|f| f.as_slice()).collect();
        let queries: Vec<Query> = (0..128).map(|i| Query { frame: 0, xy: [(8 + (i % 16) * (size - 16) / 16) as f32, (8 + (i / 16) * (size - 16) / 8) as f32] }).collect();
        let t0 = Instant::now();
        let _ = track_offline(&net, m.window, m.stride, &refs, size, size, queries.clone(), &dev);
        rows.push(BenchRow { size, mode: "offline", points: 128, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
        for (mode, stride) in [("online", m.stride), ("online, stride 1", 1)] {
            let t0 = Instant::now();
            let _ = track_online(&net, m.window, stride, &refs, size, size, queries.clone(), &dev);
            rows.push(BenchRow { size, mode, points: 128, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
        }
    }
    let episode = synthetic_episode(128, frames.max(3 * m.window));
    let (steps_per_s, parts) = crate::tracker::train::profile_steps(cfg, std::slice::from_ref(&episode), train_steps, 0)?;
    let report = BenchReport { inference: rows, train: TrainBench { size: 128, batch: cfg.batch, points: cfg.points, steps: train_steps, steps_per_s, parts } };
    Ok(report)
}

#[derive(Serialize)]
pub struct TrainBench {
    pub size: usize,
    pub batch: usize,
    pub points: usize,
    pub steps: usize,
    pub steps_per_s: f64,
    /// Mean seconds per step in each part.
    pub parts: crate::tracker::train::StepTimes,
}

#[derive(Serialize)]
pub struct BenchReport {
    pub inference: Vec<BenchRow>,
    pub train: TrainBench,
}

/// `synthetic_video` with its true tracks: a 32 x 32 grid over the frame,
/// the points on the square moving with it one pixel a frame.
fn synthetic_episode(size: usize, frames: usize) -> TrackingEpisode {
    let video = synthetic_video(size, frames);
    let grid: Vec<[f32; 2]> = (0..32 * 32).map(|k| [((k % 32) * size / 32 + size / 64) as f32, ((k / 32) * size / 32 + size / 64) as f32]).collect();
    let on_square = |p: &[f32; 2]| (p[0] as isize - (size / 4) as isize).unsigned_abs() < size / 8 && (p[1] as isize - (size / 2) as isize).unsigned_abs() < size / 8;
    let object_points: Vec<usize> = (0..grid.len()).filter(|&k| on_square(&grid[k])).collect();
    let tracks = (0..frames)
        .map(|t| grid.iter().map(|p| TrackPoint { u: p[0] + if on_square(p) { t as f32 } else { 0.0 }, v: p[1], visible: true }).collect())
        .collect();
    TrackingEpisode { size, frames: video.concat(), tracks, object_points, name: "synthetic".into() }
}

fn synthetic_video(size: usize, frames: usize) -> Vec<Vec<u8>> {
    (0..frames)
        .map(|t| {
            let mut f = vec![0u8; size * size * 3];
            for y in 0..size {
                for x in 0..size {
                    let inside = (x as isize - (size / 4 + t) as isize).unsigned_abs() < size / 8 && (y as isize - (size / 2) as isize).unsigned_abs() < size / 8;
                    let v = if inside { ((x * 7 + y * 13) % 64 + 160) as u8 } else { ((x * 31 + y * 17) % 97) as u8 };
                    f[(y * size + x) * 3..(y * size + x) * 3 + 3].copy_from_slice(&[v, v / 2, 255 - v]);
                }
            }
            f
        })
        .collect()
}
