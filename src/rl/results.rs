//! The paper's main table from run folders (`genflow report`): every
//! train-rl run below a folder, read from what the run itself wrote (its
//! task, robot, reward and seed in `config.json`, its frames and time in
//! `state.json`, its training evaluations in `eval.csv`) and from the
//! record that `genflow eval` leaves on its held-out starts
//! (`heldout.json`). Nothing in the table is typed by hand but the paper's
//! own figures, which stand in rows of their own.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::config::RewardKind;
use super::train::{EvalRow, RlState, RunConfig};
use crate::io::{grid_plot, read_csv, read_json, write_atomic, Plot, Series};
use crate::robots::RobotKind;

/// The record of `genflow eval` on a run's held-out starts, in its folder.
pub const HELDOUT_FILE: &str = "heldout.json";

/// The tasks in the order of the paper's tables: Im2Flow2Act's four and
/// pivoting, then Meta-World's five.
pub const PAPER_TASKS: [&str; 10] = ["pick-n-place", "pouring", "opening", "folding", "pivoting", "assembly", "coffee-push", "door-close", "lever-pull", "stick-pull"];

/// The robot each task runs on in the paper's tables (the table counts
/// runs on it only; the others are listed with the runs).
fn paper_robot(task: &str) -> RobotKind {
    match PAPER_TASKS.iter().position(|t| *t == task) {
        Some(i) if i >= 5 => RobotKind::Sawyer,
        _ => RobotKind::Ur5,
    }
}

/// The paper's success rates (%) on the first five tasks; Meta-World's are
/// curves in the paper, with no table.
const PAPER_ROWS: [(&str, [u32; 5]); 2] = [("GenFlowRL (paper)", [100, 100, 100, 95, 90]), ("Im2Flow2Act (paper)", [100, 95, 95, 90, 60])];

/// The paper's noise study (GenFlowRL, %), by setting, on the first five tasks.
const PAPER_NOISE: [(&str, [u32; 5]); 5] = [
    ("none", [95, 95, 95, 80, 85]),
    ("gauss x1", [95, 95, 90, 80, 85]),
    ("gauss x4", [95, 90, 90, 75, 80]),
    ("gauss x2, drift x1", [95, 90, 90, 70, 85]),
    ("gauss x2, drift x2", [85, 75, 85, 65, 75]),
];

/// What `genflow eval` measured on held-out starts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOut {
    pub episodes: usize,
    /// The frame of the networks evaluated (the best training evaluation's), if known.
    pub policy_frame: Option<usize>,
    /// One row per noise setting; the first is the run's own setting.
    pub rows: Vec<NoiseEvalRow>,
}

/// One noise setting's evaluation (`genflow eval`'s rows).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseEvalRow {
    pub setting: String,
    pub gauss: f64,
    pub drift: f64,
    pub success_rate: f64,
    pub mean_return: f64,
    /// How the episodes ended (absent in records written before it was kept).
    #[serde(default)]
    pub outcomes: super::outcome::OutcomeCounts,
}

impl HeldOut {
    /// Success on the run's own noise setting.
    pub fn success_rate(&self) -> Option<f64> {
        self.rows.first().map(|r| r.success_rate)
    }

    /// Writes the record into the run folder `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_atomic(dir.join(HELDOUT_FILE), serde_json::to_string_pretty(self)?.as_bytes())
    }
}

/// One train-rl run as its folder describes it.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub dir: PathBuf,
    pub task: String,
    pub robot: RobotKind,
    pub reward: RewardKind,
    pub seed: u64,
    pub frames: usize,
    pub target_frames: usize,
    pub seconds: f64,
    pub heldout: Option<HeldOut>,
    pub evals: Vec<EvalRow>,
    /// Training episodes (`train.csv`'s rows), those that succeeded, and the
    /// frame at the end of the first that did.
    pub episodes: usize,
    pub successes: usize,
    pub first_success: Option<usize>,
}

/// The columns of `train.csv` the report reads (the rest are left unread).
#[derive(Deserialize)]
struct EpisodeRow {
    frame: usize,
    success: bool,
}

/// Every train-rl run folder below `root` (`root` itself included), by path.
/// A folder is a train-rl run when it has `config.json` (with an `rl`
/// section) and `state.json`; one whose
/// files do not read as a train-rl run's is an error naming the file.
pub fn gather(root: &Path) -> Result<Vec<RunResult>> {
    if !root.is_dir() {
        anyhow::bail!("--runs {}: not a folder", root.display());
    }
    let mut dirs = vec![];
    find_runs(root, 0, &mut dirs)?;
    dirs.sort();
    dirs.iter().map(|d| read_run(d)).collect()
}

/// How deep below `--runs` run folders are looked for (a pipeline's is `OUT/rl`).
const MAX_DEPTH: usize = 4;

fn find_runs(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    let config = dir.join(crate::io::CONFIG_FILE);
    if config.is_file() && dir.join(crate::io::STATE_FILE).is_file() {
        // Every trainer's run folder has these two files; train-rl's config has an `rl` section.
        let v: serde_json::Value = read_json(&config, "run config")?;
        if v.get("rl").is_some() {
            out.push(dir.to_path_buf());
            return Ok(());
        }
    }
    if depth >= MAX_DEPTH {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()).collect();
    entries.sort();
    for e in entries {
        find_runs(&e, depth + 1, out)?;
    }
    Ok(())
}

fn read_run(dir: &Path) -> Result<RunResult> {
    let cfg: RunConfig = crate::io::read_run_config(dir, "train-rl")?;
    let state: RlState = crate::io::read_run_state(dir, "train-rl")?;
    let heldout_path = dir.join(HELDOUT_FILE);
    let heldout = if heldout_path.is_file() { Some(read_json(&heldout_path, "genflow eval record")?) } else { None };
    let episodes: Vec<EpisodeRow> = read_csv(&dir.join("train.csv"))?;
    Ok(RunResult {
        dir: dir.to_path_buf(),
        task: cfg.rl.task.clone(),
        robot: cfg.rl.robot,
        reward: cfg.rl.reward,
        seed: cfg.seed,
        frames: state.frames,
        target_frames: cfg.rl.frames,
        seconds: state.seconds,
        heldout,
        evals: read_csv(&dir.join("eval.csv"))?,
        episodes: episodes.len(),
        successes: episodes.iter().filter(|e| e.success).count(),
        first_success: episodes.iter().find(|e| e.success).map(|e| e.frame),
    })
}

/// Mean and range of the held-out success (%) of `runs`, as a table cell.
fn cell(runs: &[&RunResult]) -> String {
    let rates: Vec<f64> = runs.iter().filter_map(|r| r.heldout.as_ref().and_then(HeldOut::success_rate)).map(|r| 100.0 * r).collect();
    if rates.is_empty() {
        return if runs.is_empty() { String::new() } else { "not evaluated".into() };
    }
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    let (lo, hi) = rates.iter().fold((f64::MAX, f64::MIN), |a, &r| (a.0.min(r), a.1.max(r)));
    let n = if rates.len() == 1 { "1 run".to_string() } else { format!("{} runs, {lo:.0}-{hi:.0}", rates.len()) };
    format!("{mean:.0} ({n})")
}

/// The Markdown report: the main table (tasks as columns, rewards as rows,
/// the paper's rows beside), the noise study where runs were swept, and
/// every run with its frames, time and held-out record.
/// Paths are written relative to `base` (where the report is) when below it.
pub fn markdown(runs: &[RunResult], base: &Path, grid_png: Option<&str>) -> String {
    let rel = |p: &Path| p.strip_prefix(base).map(Path::to_path_buf).unwrap_or_else(|_| p.to_path_buf()).display().to_string();
    let mut md = String::from("# Results\n\nHeld-out success (%) of the policy each run selected, mean over the runs (their range), on the paper's robot for the task (the UR5 for the first five, the Sawyer for Meta-World's); from `genflow eval --checkpoint RUN` in each run folder below. Empty: no run. Every run, other robots included, is listed at the end.\n\n");
    md.push_str(&format!("| reward | {} |\n|---|{}\n", PAPER_TASKS.join(" | "), "---|".repeat(PAPER_TASKS.len())));
    let mut rewards: Vec<RewardKind> = runs.iter().map(|r| r.reward).collect();
    rewards.sort_by_key(|r| r.name());
    rewards.dedup();
    for reward in rewards {
        if !runs.iter().any(|r| r.reward == reward && r.robot == paper_robot(&r.task)) {
            continue;
        }
        let cells: Vec<String> = PAPER_TASKS.iter().map(|t| cell(&runs.iter().filter(|r| r.reward == reward && r.task == *t && r.robot == paper_robot(t)).collect::<Vec<_>>())).collect();
        md.push_str(&format!("| {} | {} |\n", reward.name(), cells.join(" | ")));
    }
    for (name, figures) in PAPER_ROWS {
        let cells: Vec<String> = PAPER_TASKS.iter().enumerate().map(|(i, _)| figures.get(i).map_or("curves only".into(), |f| f.to_string())).collect();
        md.push_str(&format!("| {name} | {} |\n", cells.join(" | ")));
    }
    let swept: Vec<&RunResult> = runs.iter().filter(|r| r.reward == RewardKind::Genflow && r.robot == paper_robot(&r.task) && r.heldout.as_ref().is_some_and(|h| h.rows.len() > 1)).collect();
    if !swept.is_empty() {
        md.push_str("\n## Noise on the generated flow (`eval --sweep noise`, genflow reward)\n\nmeasured / paper, %\n\n");
        md.push_str(&format!("| setting | {} |\n|---|{}\n", PAPER_TASKS[..5].join(" | "), "---|".repeat(5)));
        let mut settings: Vec<(usize, String)> = vec![];
        for r in &swept {
            for (i, row) in r.heldout.as_ref().expect("swept").rows.iter().enumerate() {
                if !settings.iter().any(|(_, s)| s == &row.setting) {
                    settings.push((i, row.setting.clone()));
                }
            }
        }
        settings.sort();
        for (i, setting) in settings {
            let cells: Vec<String> = PAPER_TASKS[..5]
                .iter()
                .enumerate()
                .map(|(k, t)| {
                    let rates: Vec<f64> = swept.iter().filter(|r| r.task == *t).filter_map(|r| r.heldout.as_ref().and_then(|h| h.rows.iter().find(|x| x.setting == setting)).map(|x| 100.0 * x.success_rate)).collect();
                    let measured = if rates.is_empty() { "-".to_string() } else { format!("{:.0}", rates.iter().sum::<f64>() / rates.len() as f64) };
                    let paper = PAPER_NOISE.get(i).map_or("-".to_string(), |(_, f)| f[k].to_string());
                    format!("{measured} / {paper}")
                })
                .collect();
            md.push_str(&format!("| {setting} | {} |\n", cells.join(" | ")));
        }
    }
    if let Some(png) = grid_png {
        md.push_str(&format!("\n## Training evaluations\n\n![success curves]({png})\n"));
    }
    md.push_str("\n## Runs\n\nTraining episodes: how many `train.csv` has, how many of them succeeded, and the frame at the end of the first that did.\n\n| run | task | robot | reward | seed | frames | train-rl time | training episodes: succeeded / all (first at frame) | held-out success | rollout |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for r in runs {
        let frames = if r.frames >= r.target_frames { r.frames.to_string() } else { format!("{} of {}", r.frames, r.target_frames) };
        let held = match &r.heldout {
            Some(h) => format!("{:.0}% over {}{}", 100.0 * h.success_rate().unwrap_or(0.0), h.episodes, h.policy_frame.map_or(String::new(), |f| format!(" (policy of frame {f})"))),
            None => "not evaluated".into(),
        };
        let gif = r.dir.join("eval.gif");
        let gif = if gif.is_file() { format!("[eval.gif]({})", rel(&gif)) } else { String::new() };
        let train = format!("{} / {}{}", r.successes, r.episodes, r.first_success.map_or(String::new(), |f| format!(" ({f})")));
        md.push_str(&format!("| `{}` | {} | {} | {} | {} | {frames} | {:.0} min | {train} | {held} | {gif} |\n", rel(&r.dir), r.task, r.robot.name(), r.reward.name(), r.seed, r.seconds / 60.0));
    }
    md
}

/// Writes `results.md` and `success_curves.png` (one panel per task with
/// runs, a line per run's training evaluations) into `out`; returns the
/// Markdown's path and text and the plot's path.
pub fn write_report(runs: &[RunResult], out: &Path) -> Result<(PathBuf, String, Option<PathBuf>)> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut by_task: BTreeMap<usize, Vec<&RunResult>> = BTreeMap::new();
    for r in runs {
        let order = PAPER_TASKS.iter().position(|t| *t == r.task).unwrap_or(PAPER_TASKS.len());
        by_task.entry(order).or_default().push(r);
    }
    let titles: Vec<String> = by_task.values().map(|rs| format!("{} ({})", rs[0].task, rs[0].robot.name())).collect();
    let plots: Vec<Plot> = titles.iter().map(|t| Plot { title: t, x_label: "frames", y_label: "evaluation success", log_y: false, y_range: Some((0.0, 1.0)) }).collect();
    let series: Vec<Vec<Series>> = by_task
        .values()
        .map(|rs| rs.iter().map(|r| Series::new(&format!("{} ({}, seed {})", r.dir.strip_prefix(out).unwrap_or(&r.dir).display(), r.reward.name(), r.seed), r.evals.iter().map(|e| (e.frame as f64, e.success_rate)).collect())).collect())
        .collect();
    let png = out.join("success_curves.png");
    let grid = if plots.is_empty() {
        None
    } else {
        let panels: Vec<(&Plot, &[Series])> = plots.iter().zip(&series).map(|(p, s)| (p, s.as_slice())).collect();
        grid_plot(&png, 3, &panels)?;
        Some(png)
    };
    let md_path = out.join("results.md");
    let text = markdown(runs, out, grid.as_ref().map(|_| "success_curves.png"));
    write_atomic(&md_path, text.as_bytes())?;
    Ok((md_path, text, grid))
}
