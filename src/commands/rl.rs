//! `genflow train-rl`, `genflow eval` (of a policy) and `genflow bench rl`.

use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

use super::emit;
use crate::nn::ComputeDevice;
use crate::rl::{self, ObsKind, RewardKind, RlConfig};
use crate::robots::RobotKind;

/// Command-line overrides of the config's `rl` section.
#[derive(Clone, Debug, Default)]
pub struct RlOverrides {
    pub task: Option<String>,
    pub robot: Option<RobotKind>,
    pub reward: Option<RewardKind>,
    pub obs: Option<ObsKind>,
    pub frames: Option<usize>,
    pub keypoints: Option<usize>,
    pub flow_checkpoint: Option<PathBuf>,
    pub flow_source: Option<crate::rl::FlowSource>,
    pub tracker: Option<crate::tracker::TrackerKind>,
    pub tracker_checkpoint: Option<PathBuf>,
}

impl RlOverrides {
    pub fn apply(&self, cfg: &mut RlConfig) -> Result<()> {
        if let Some(t) = &self.task {
            cfg.task = t.clone();
        }
        if let Some(r) = self.robot {
            cfg.robot = r;
        }
        if let Some(r) = self.reward {
            cfg.reward = r;
        }
        if let Some(o) = self.obs {
            cfg.obs = o;
        }
        if let Some(f) = self.frames {
            cfg.frames = f;
        }
        if let Some(k) = self.keypoints {
            if !rl::KEYPOINT_CHOICES.contains(&k) {
                bail!("--keypoints: expected 32, 64 or 128, got {k}");
            }
            cfg.keypoints = k;
        }
        if let Some(c) = &self.flow_checkpoint {
            cfg.flow_checkpoint = Some(c.clone());
        }
        if let Some(f) = self.flow_source {
            cfg.flow_source = f;
        }
        if let Some(t) = self.tracker {
            cfg.tracker = t;
        }
        if let Some(c) = &self.tracker_checkpoint {
            cfg.tracker_checkpoint = Some(c.clone());
        }
        cfg.validate()
    }
}

#[derive(Serialize)]
pub struct TrainSummary {
    pub out: String,
    pub task: String,
    pub robot: String,
    pub reward: String,
    pub obs: String,
    pub frames: usize,
    pub episodes: usize,
    pub seconds: f64,
    pub frames_per_s: f64,
    pub final_success_rate: f64,
    pub best_success_rate: f64,
    pub evals: Vec<rl::EvalRow>,
    /// Where this invocation's share of the run spent its time.
    pub profile: rl::LoopTimes,
}

pub fn train_rl(cfg: &RlConfig, seed: u64, out: &Path, kind: ComputeDevice, json: bool) -> Result<TrainSummary> {
    let o = rl::train(cfg, seed, out, kind, super::report_for(json))?;
    let last = o.evals.last().map(|e| e.success_rate).unwrap_or(0.0);
    let best = o.evals.iter().map(|e| e.success_rate).fold(0.0, f64::max);
    let s = TrainSummary {
        out: out.display().to_string(),
        task: cfg.task.clone(),
        robot: cfg.robot.name().into(),
        reward: cfg.reward.name().into(),
        obs: cfg.obs.name().into(),
        frames: o.state.frames,
        episodes: o.state.episodes,
        seconds: o.state.seconds,
        frames_per_s: o.state.frames as f64 / o.state.seconds.max(1e-9),
        final_success_rate: last,
        best_success_rate: best,
        evals: o.evals,
        profile: o.times,
    };
    emit(&s, json, |s| {
        let mut text = format!(
            "train-rl {} on {} ({} reward, {} observation): {} frames, {} episodes in {:.0} s ({:.0} frames/s); final eval success {:.0}% (best {:.0}%); curves in {}/success.png and rewards.png",
            s.task, s.robot, s.reward, s.obs, s.frames, s.episodes, s.seconds, s.frames_per_s, 100.0 * s.final_success_rate, 100.0 * s.best_success_rate, s.out
        );
        if s.profile.agent_steps > 0 {
            text.push_str("\nwhere the time went:");
            for (what, value, unit) in s.profile.rows() {
                text.push_str(&format!("\n  {what:<48} {value:>9.2} {unit}"));
            }
        }
        text
    })?;
    Ok(s)
}

pub use crate::rl::{chosen_policy, load_policy, read_run_config, ChosenPolicy, Policy};

#[derive(Serialize)]
pub struct EvalSummary {
    pub checkpoint: String,
    pub episodes: usize,
    /// `held-out` or `training` starts.
    pub starts: rl::EvalStarts,
    pub rows: Vec<rl::NoiseEvalRow>,
    pub gif: Option<String>,
    /// `--trace`: the per-decision CSV.
    pub trace: Option<String>,
    /// The networks evaluated.
    pub policy: ChosenPolicy,
}

/// Parses `gauss=G,drift=D`.
pub fn parse_noise(s: &str) -> Result<(f64, f64)> {
    let (mut g, mut d) = (0.0, 0.0);
    for part in s.split(',') {
        let (k, v) = part.split_once('=').with_context(|| format!("--noise: expected gauss=G,drift=D, got '{s}'"))?;
        let v: f64 = v.trim().parse().with_context(|| format!("--noise: '{v}' is not a number"))?;
        if v < 0.0 {
            bail!("--noise: {k} must be non-negative, got {v}");
        }
        match k.trim() {
            "gauss" => g = v,
            "drift" => d = v,
            other => bail!("--noise: unknown key '{other}' (expected gauss, drift)"),
        }
    }
    Ok((g, d))
}

pub fn eval_policy(dir: &Path, episodes: usize, noise: Option<(f64, f64)>, sweep: bool, starts: rl::EvalStarts, trace: Option<&Path>, kind: ComputeDevice, json: bool) -> Result<EvalSummary> {
    if episodes == 0 {
        bail!("--episodes: expected at least 1");
    }
    if let Some(t) = trace {
        let parent = t.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !parent.is_dir() {
            bail!("--trace {}: the folder {} does not exist", t.display(), parent.display());
        }
        if t.is_dir() {
            bail!("--trace {}: expected a CSV file path, got a folder", t.display());
        }
    }
    let run = rl::evaluate_run(dir, &rl::EvalRequest { episodes, noise, sweep, starts, trace: trace.map(Path::to_path_buf) }, kind)?;
    let (rows, gif, policy) = (run.rows, run.gif.map(|g| g.display().to_string()), run.policy);
    let s = EvalSummary { checkpoint: dir.display().to_string(), episodes, starts, rows, gif, trace: trace.map(|t| t.display().to_string()), policy };
    emit(&s, json, |s| {
        let which = match &s.policy.best {
            Some(b) => format!("the best policy (frame {}, {:.0}% at its training evaluation)", b.frame, 100.0 * b.success_rate),
            None => "the last policy".into(),
        };
        let from = match s.starts {
            rl::EvalStarts::HeldOut => "held-out starts",
            rl::EvalStarts::Training => "its training starts",
        };
        let mut t = format!("{} ({which}) over {} episodes from {from}\n{:<12} {:>6} {:>6} {:>9} {:>12}\n", s.checkpoint, s.episodes, "noise", "gauss", "drift", "success", "mean return");
        for r in &s.rows {
            t.push_str(&format!("{:<12} {:>6.1} {:>6.1} {:>8.0}% {:>12.2}\n", r.setting, r.gauss, r.drift, 100.0 * r.success_rate, r.mean_return));
        }
        for r in &s.rows {
            t.push_str(&format!("episodes ({}): {}\n", r.setting, r.outcomes.describe()));
        }
        if let Some(g) = &s.gif {
            t.push_str(&format!("rollout with generated (yellow) and tracked (cyan) keypoints: {g}"));
        }
        if let Some(tr) = &s.trace {
            t.push_str(&format!("\nevery decision: {tr}"));
        }
        t
    })?;
    Ok(s)
}

/// `genflow bench rl`: each row as it is measured, or all as one JSON list at the end.
pub fn bench_rl(cfg: &RlConfig, paper: &RlConfig, seconds: f64, kind: ComputeDevice, json: bool) -> Result<()> {
    if cfg.flow_checkpoint.is_none() && cfg.reward == RewardKind::Genflow {
        eprintln!("env steps with the reward: skipped (give --flow-checkpoint or set rl.flow_checkpoint)");
    }
    let rows = crate::bench::rl::run(cfg, paper, seconds, kind, &mut |r| {
        if !json {
            println!("{:<72} {:>10.1} {}", r.what, r.per_s, r.unit);
        }
    })?;
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    }
    Ok(())
}

#[derive(Serialize)]
struct ReportSummary {
    runs: usize,
    evaluated: usize,
    markdown: String,
    plot: Option<String>,
}

/// `genflow report`: gathers the runs below `runs`, writes the report into `out` and prints its tables.
pub fn report(runs: &Path, out: &Path, json: bool) -> Result<()> {
    let found = rl::results::gather(runs)?;
    if found.is_empty() {
        bail!("--runs {}: no train-rl run folder (config.json with an rl section beside state.json) below it", runs.display());
    }
    let (md, text, png) = rl::results::write_report(&found, out)?;
    let s = ReportSummary { runs: found.len(), evaluated: found.iter().filter(|r| r.heldout.is_some()).count(), markdown: md.display().to_string(), plot: png.map(|p| p.display().to_string()) };
    emit(&s, json, |s| {
        format!("{text}\n{} runs ({} evaluated on held-out starts); report in {}{}", s.runs, s.evaluated, s.markdown, s.plot.as_ref().map_or(String::new(), |p| format!(", curves in {p}")))
    })
}
