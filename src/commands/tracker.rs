//! `train-tracker`, `track`, `eval tracker` and `bench tracker`.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::emit;
use crate::nn::ComputeDevice;
use crate::tracker::metrics::TapVidMetrics;
use crate::tracker::{TrackerConfig, TrackerRun};

#[derive(Serialize)]
struct TrainSummary {
    out: String,
    steps: usize,
    final_loss: Option<f64>,
    val_epe_px: Option<f64>,
    val_visibility_pct: Option<f64>,
    steps_per_s: Option<f64>,
    train_seconds: f64,
}

pub fn train_tracker(cfg: &TrackerConfig, dataset: &Path, out: &Path, device: ComputeDevice, seed: u64, json: bool) -> Result<()> {
    let rows = crate::tracker::train(cfg, dataset, out, device, seed, super::report_for(json))?;
    let state = TrackerRun::open(out)?.state;
    let last = rows.last();
    let s = TrainSummary {
        out: out.display().to_string(),
        steps: state.step,
        final_loss: last.map(|r| r.loss),
        val_epe_px: last.and_then(|r| r.val_epe),
        val_visibility_pct: last.and_then(|r| r.val_vis),
        steps_per_s: last.map(|r| r.steps_per_s),
        train_seconds: state.seconds,
    };
    emit(&s, json, |s| {
        format!(
            "trained a tracker into {} (tracker.safetensors, metrics.csv, loss.png): {} steps in {:.0} s ({} steps/s), loss {}, held-out end-point error {} px, visibility {} %",
            s.out,
            s.steps,
            s.train_seconds,
            s.steps_per_s.map_or("-".into(), |v| format!("{v:.2}")),
            s.final_loss.map_or("-".into(), |v| format!("{v:.4}")),
            s.val_epe_px.map_or("-".into(), |v| format!("{v:.2}")),
            s.val_visibility_pct.map_or("-".into(), |v| format!("{v:.1}")),
        )
    })
}

/// `eval tracker`: the library's evaluation, printed.
pub fn eval_tracker(checkpoint: &Path, dataset: &Path, frame_step: usize, online: bool, stride: Option<usize>, device: ComputeDevice, json: bool) -> Result<()> {
    let s = crate::tracker::eval::evaluate(checkpoint, dataset, frame_step, online, stride, device, super::report_for(json))?;
    emit(&s, json, |s| {
        let row = |name: &str, m: &TapVidMetrics| format!("  {name:<12} delta_avg {:>5.1}  OA {:>5.1}  AJ {:>5.1}  (delta at 1/2/4/8/16 px@256: {})", m.delta_avg, m.occlusion_accuracy, m.average_jaccard, m.delta.iter().map(|d| format!("{d:.0}")).collect::<Vec<_>>().join("/"));
        format!(
            "tracker {} on {} ({} episodes: {}, {} points, every {} frame(s), {}, window stride {}; {:.1} frames/s; {}):\n{}\n{}",
            s.checkpoint,
            s.dataset,
            s.episodes,
            s.episodes_used,
            s.points,
            s.frame_step,
            if s.online { "online" } else { "offline" },
            s.stride,
            s.frames_per_s,
            s.gif,
            row("learned", &s.learned),
            row("zero motion", &s.zero_motion)
        ) + &per_task(&s.per_task)
    })
}

/// Per-task rows, when the episodes hold more than one task.
fn per_task(tasks: &[crate::tracker::eval::TaskEval]) -> String {
    if tasks.len() < 2 {
        return String::new();
    }
    let mut out = String::from("\nper task (learned / zero motion):");
    for t in tasks {
        out += &format!(
            "\n  {:<14} {:>3} episodes  delta_avg {:>5.1} / {:>5.1}  OA {:>5.1} / {:>5.1}  AJ {:>5.1} / {:>5.1}",
            t.task, t.episodes, t.learned.delta_avg, t.zero_motion.delta_avg, t.learned.occlusion_accuracy, t.zero_motion.occlusion_accuracy, t.learned.average_jaccard, t.zero_motion.average_jaccard
        );
    }
    out
}

/// `genflow track`.
#[allow(clippy::too_many_arguments)]
pub fn track(checkpoint: &Path, video: &Path, queries: &Path, out: &Path, online: bool, stride: Option<usize>, device: ComputeDevice, json: bool) -> Result<()> {
    let s = crate::tracker::video::track_video(checkpoint, video, queries, out, online, stride, device)?;
    emit(&s, json, |s| format!("tracked {} points through {} frames ({}, {:.1} frames/s) into {}", s.points, s.frames, if s.online { "online" } else { "offline" }, s.frames_per_s, s.out))
}

/// `genflow bench tracker`.
pub fn bench(cfg: &TrackerConfig, frames: usize, train_steps: usize, json: bool) -> Result<()> {
    let report = crate::bench::tracker::run(cfg, frames, train_steps)?;
    let m = &cfg.model;
    emit(&report, json, |r| {
        let lines: Vec<String> = r.inference.iter().map(|r| format!("  {:>4} px  {:<17} {} points  {:>7.1} frames/s", r.size, r.mode, r.points, r.frames_per_s)).collect();
        let t = &r.train;
        let p = &t.parts;
        let total = p.total();
        let part = |name: &str, x: f64| format!("    {name:<10} {:>7.1} ms  {:>4.0}%", 1e3 * x, 100.0 * x / total);
        let parts = [part("clips", p.clips), part("batch", p.batch), part("encoder", p.encoder), part("window", p.window), part("loss", p.loss), part("backward", p.backward), part("optimiser", p.optimiser)];
        format!(
            "tracker (window {}, stride {}, {} iterations), {frames} frames:\n{}\ntraining at {} px, batch {} x {} points, {} steps: {:.2} steps/s, per step:\n{}",
            m.window,
            m.stride,
            m.iterations,
            lines.join("\n"),
            t.size,
            t.batch,
            t.points,
            t.steps,
            t.steps_per_s,
            parts.join("\n")
        )
    })
}
