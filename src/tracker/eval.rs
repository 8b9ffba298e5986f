//! `eval tracker`: TAP-Vid metrics of a trained tracker on held-out
//! episodes (or every episode of a dataset it did not train on), beside
//! zero motion, and a GIF of the first episode's tracks.

use anyhow::{bail, Context, Result};
use image::{Rgb, RgbImage};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

use super::data::{load_episode, truth_of};
use super::metrics::{zero_motion_tracks, TapVidCounts, TapVidMetrics};
use super::{track_offline, track_online, Query, TrackPoint, TrackerRun};
use crate::data::Dataset;
use crate::io::Report;
use crate::nn::ComputeDevice;

#[derive(Clone, Debug, Serialize)]
pub struct TrackerEval {
    pub checkpoint: String,
    pub dataset: String,
    /// "held-out" (the run's own held-out episodes) or "all" (another dataset).
    pub episodes_used: &'static str,
    pub episodes: usize,
    pub points: usize,
    pub frame_step: usize,
    pub online: bool,
    /// Frames between windows (the model's own unless overridden).
    pub stride: usize,
    /// The first episode's frames with the true (white rings) and learned (dots) tracks (and a .png of five of them).
    pub gif: String,
    pub learned: TapVidMetrics,
    pub zero_motion: TapVidMetrics,
    /// The same per task, in the order the tasks first appear.
    pub per_task: Vec<TaskEval>,
    pub frames_per_s: f64,
}

/// One task's share of an evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct TaskEval {
    pub task: String,
    pub episodes: usize,
    pub learned: TapVidMetrics,
    pub zero_motion: TapVidMetrics,
}

/// One task's counts while an evaluation runs.
#[derive(Default)]
struct TaskCounts {
    task: String,
    episodes: usize,
    learned: TapVidCounts,
    zero: TapVidCounts,
}

/// TAP-Vid metrics of the learned tracker on held-out episodes (or every
/// episode of a dataset it did not train on), beside zero motion. Queries:
/// each episode's filtered object points in its first frame.
pub fn evaluate(checkpoint: &Path, dataset: &Path, frame_step: usize, online: bool, stride: Option<usize>, device: ComputeDevice, report: &dyn Report) -> Result<TrackerEval> {
    if frame_step == 0 {
        bail!("--frame-step: expected at least 1");
    }
    let run = TrackerRun::open(checkpoint)?;
    let dev = crate::nn::device(device, 0)?;
    let net = run.load(&dev)?;
    let ds = Dataset::open(dataset)?;
    if ds.manifest.size != run.state.size {
        bail!("{}: images of {} px, but the tracker was trained on {} px", dataset.display(), ds.manifest.size, run.state.size);
    }
    let same = std::fs::canonicalize(dataset).ok() == std::fs::canonicalize(&run.state.dataset).ok();
    let episodes: Vec<usize> = if same { run.state.val_episodes.clone() } else { (0..ds.len()).collect() };
    if episodes.is_empty() {
        bail!("{}: no episodes to evaluate (the run held none out of its own dataset)", dataset.display());
    }
    let m = &with_stride(&run, stride)?;
    // Per task, in the order the tasks first appear; the totals merge them.
    let mut tasks: Vec<TaskCounts> = vec![];
    let (mut frames_tracked, mut seconds, mut points) = (0usize, 0.0f64, 0usize);
    let bar = report.bar(episodes.len() as u64, "eval tracker");
    let gif = checkpoint.join(if same { "eval_tracker.gif" } else { "eval_tracker_other.gif" });
    for (n, &i) in episodes.iter().enumerate() {
        let ep = load_episode(&ds, i)?;
        let pts: Vec<usize> = if ep.object_points.is_empty() { (0..ep.tracks[0].len()).collect() } else { ep.object_points.clone() };
        let pts: Vec<usize> = pts.into_iter().filter(|&k| ep.tracks[0][k].visible && ep.tracks[0][k].u.is_finite()).collect();
        let truth = truth_of(&ep, &pts, 0, frame_step);
        let queries: Vec<Query> = truth[0].iter().map(|p| Query { frame: 0, xy: [p.u, p.v] }).collect();
        let frames: Vec<&[u8]> = (0..ep.frames_len()).step_by(frame_step).map(|t| ep.frame(t)).collect();
        let t0 = Instant::now();
        let pred = if online {
            track_online(&net, m.window, m.stride, &frames, ep.size, ep.size, queries.clone(), &dev)
        } else {
            track_offline(&net, m.window, m.stride, &frames, ep.size, ep.size, queries.clone(), &dev)
        };
        seconds += t0.elapsed().as_secs_f64();
        frames_tracked += frames.len();
        points += pts.len();
        let qf = vec![0; pts.len()];
        let task = &ds.manifest.episodes[i].task;
        let k = match tasks.iter().position(|t| &t.task == task) {
            Some(k) => k,
            None => {
                tasks.push(TaskCounts { task: task.clone(), ..Default::default() });
                tasks.len() - 1
            }
        };
        let counts = &mut tasks[k];
        counts.episodes += 1;
        counts.learned.add(&truth, &pred, &qf, ep.size as f32);
        if n == 0 {
            let video: Vec<Vec<u8>> = frames.iter().map(|f| f.to_vec()).collect();
            write_comparison_gif(&gif, &video, ep.size, &truth, &pred)?;
        }
        let qxy: Vec<[f32; 2]> = queries.iter().map(|q| q.xy).collect();
        tasks[k].zero.add(&truth, &zero_motion_tracks(&truth, &qxy), &qf, ep.size as f32);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let (mut learned, mut zero) = (TapVidCounts::default(), TapVidCounts::default());
    for t in &tasks {
        learned.merge(&t.learned);
        zero.merge(&t.zero);
    }
    Ok(TrackerEval {
        checkpoint: checkpoint.display().to_string(),
        dataset: dataset.display().to_string(),
        episodes_used: if same { "held-out" } else { "all" },
        episodes: episodes.len(),
        points,
        frame_step,
        online,
        stride: m.stride,
        gif: gif.display().to_string(),
        learned: learned.metrics(),
        zero_motion: zero.metrics(),
        per_task: tasks.into_iter().map(|t| TaskEval { task: t.task, episodes: t.episodes, learned: t.learned.metrics(), zero_motion: t.zero.metrics() }).collect(),
        frames_per_s: frames_tracked as f64 / seconds.max(1e-9),
    })
}

/// The run's model config with the window stride overridden (`--stride`:
/// 1 runs a window at every frame, so online tracks have no lag).
pub fn with_stride(run: &TrackerRun, stride: Option<usize>) -> Result<crate::tracker::TrackerModelConfig> {
    let mut m = run.config.model.clone();
    if let Some(s) = stride {
        if s == 0 || s >= m.window {
            bail!("--stride: expected 1..{} (below the window of {} frames), got {s}", m.window, m.window);
        }
        m.stride = s;
    }
    Ok(m)
}

/// Frames with the truth (white rings; none where hidden) and the learned
/// tracks (dots: yellow visible, blue called hidden), scaled up 2x.
fn write_comparison_gif(out: &Path, frames: &[Vec<u8>], size: usize, truth: &[Vec<TrackPoint>], pred: &[Vec<TrackPoint>]) -> Result<()> {
    use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut};
    let k = 2u32;
    let side = size as u32 * k;
    let mut out_frames = Vec::with_capacity(frames.len());
    for (t, f) in frames.iter().enumerate() {
        let img = RgbImage::from_raw(size as u32, size as u32, f.clone()).expect("a frame of its own size");
        let mut img = image::imageops::resize(&img, side, side, image::imageops::FilterType::Nearest);
        for (g, p) in truth[t].iter().zip(&pred[t]) {
            if g.visible && g.u.is_finite() {
                draw_hollow_circle_mut(&mut img, ((g.u * k as f32) as i32, (g.v * k as f32) as i32), 3, Rgb([255, 255, 255]));
            }
            let c = if p.visible { Rgb([255, 220, 0]) } else { Rgb([0, 120, 255]) };
            draw_filled_circle_mut(&mut img, ((p.u * k as f32) as i32, (p.v * k as f32) as i32), 1, c);
        }
        out_frames.push(img.into_raw());
    }
    crate::io::write_gif(out, &out_frames, side as usize, side as usize, 15.0)?;
    // Five frames side by side, first to last, as a PNG beside the GIF.
    let picks: Vec<usize> = (0..5).map(|k| k * (out_frames.len() - 1) / 4).collect();
    let mut strip = RgbImage::new(side * 5, side);
    for (k, &t) in picks.iter().enumerate() {
        let img = RgbImage::from_raw(side, side, out_frames[t].clone()).expect("a frame of its own size");
        image::imageops::replace(&mut strip, &img, (k as u32 * side) as i64, 0);
    }
    let png = out.with_extension("png");
    let mut bytes = std::io::Cursor::new(Vec::new());
    strip.write_to(&mut bytes, image::ImageFormat::Png).context("encoding the PNG strip")?;
    crate::io::write_atomic(&png, bytes.get_ref())
}

