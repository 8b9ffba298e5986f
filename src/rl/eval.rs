//! The evaluation of a train-rl run (`genflow eval`): its policy on
//! held-out or training starts, as trained, with a noise setting or over the
//! paper's four, with a GIF of the first episode and an optional per-decision
//! trace.

use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

use super::evaluation::evaluate_split;
use super::side_env::SideEnv;
use super::{evaluate, load_policy, FlowEnv, RewardTerms, read_run_config, ChosenPolicy, EvalStarts, HeldOut, NoiseConfig, NoiseEvalRow, OutcomeCounts, TraceRow, PAPER_SETTINGS};
use crate::io::write_gif;
use crate::nn::ComputeDevice;

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalRequest {
    pub episodes: usize,
    /// Flow noise (gauss, drift) instead of the run's own; `None`: as trained.
    pub noise: Option<(f64, f64)>,
    /// No noise, then the paper's four settings (overrides `noise`).
    pub sweep: bool,
    pub starts: EvalStarts,
    /// A CSV file for one row per decision of the first setting.
    pub trace: Option<PathBuf>,
}

/// What the evaluation found: a row per setting, the GIF of the first
/// setting's first episode, and which networks acted.
pub struct EvalRun {
    pub rows: Vec<NoiseEvalRow>,
    pub gif: Option<PathBuf>,
    pub policy: ChosenPolicy,
}

/// Evaluates the run in `dir`. On held-out starts as trained, the result is
/// also the run's own record (`heldout.json`, read by `genflow report`).
pub fn evaluate_run(dir: &Path, req: &EvalRequest, kind: ComputeDevice) -> Result<EvalRun> {
    let mut trace_rows: Vec<TraceRow> = Vec::new();
    let mut settings: Vec<(String, f64, f64)> = vec![];
    if req.sweep {
        settings.push(("none".into(), 0.0, 0.0));
        settings.extend(PAPER_SETTINGS.iter().map(|&(n, g, d)| (n.to_string(), g, d)));
    } else {
        let (g, d) = req.noise.unwrap_or((0.0, 0.0));
        settings.push((if req.noise.is_some() { "noise".into() } else { "as trained".into() }, g, d));
    }
    let mut rows = Vec::new();
    let mut gif = None;
    let mut policy = None;
    let trained = read_run_config(dir)?.rl;
    if req.starts == EvalStarts::Training && trained.train_starts > 0 && req.episodes > trained.train_starts {
        bail!("--episodes {}: {} has only {} training starts (rl.train_starts)", req.episodes, dir.display(), trained.train_starts);
    }
    let base = trained.noise;
    for (i, (name, g, d)) in settings.iter().enumerate() {
        let n = if name == "as trained" { base } else { NoiseConfig { gauss: *g, drift: *d, base_px_480: base.base_px_480 } };
        let mut p = load_policy(dir, kind, Some(n))?;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let record = i == 0;
        policy = Some(p.chosen.clone());
        let seed_base = req.starts.seed_base(&p.cfg.rl);
        let trace = record && req.trace.is_some();
        let on_step = |env: &mut FlowEnv, ep: usize, decision: Option<(&[f32], &RewardTerms)>| {
            if record && ep == 0 {
                frames.push(env.overlay_frame()?);
            }
            if trace {
                trace_rows.push(TraceRow::of(env, ep, decision));
            }
            Ok(())
        };
        // Both cores play unless the trace must watch every episode on one
        // environment (the same figures either way: `rl.overlap`).
        let (rate, ret, outcomes) = match p.agent.mean_policy().filter(|_| !trace && p.cfg.rl.overlap && req.episodes > 1) {
            Some(mean) => {
                let side = SideEnv::spawn(p.cfg.rl.clone(), crate::nn::device(kind, p.cfg.seed)?)?;
                evaluate_split(&mean, &mut p.env, &side, req.episodes, seed_base, on_step)?
            }
            None => evaluate(&p.agent, &mut p.env, req.episodes, seed_base, on_step)?,
        };
        if record && !frames.is_empty() {
            let path = dir.join("eval.gif");
            let s = p.env.image_size();
            write_gif(&path, &frames, s, s, 10.0)?;
            gif = Some(path);
        }
        rows.push(NoiseEvalRow { setting: name.clone(), gauss: n.gauss, drift: n.drift, success_rate: rate, mean_return: ret, outcomes: OutcomeCounts::of(&outcomes) });
    }
    let policy = policy.expect("at least one setting");
    if let Some(t) = &req.trace {
        crate::io::write_csv(t, &trace_rows)?;
    }
    // The run's own record of its held-out success (for `genflow report`),
    // unless the flow was perturbed in a way the run was not trained with.
    if req.starts == EvalStarts::HeldOut && req.noise.is_none() {
        HeldOut { episodes: req.episodes, policy_frame: policy.best.as_ref().map(|b| b.frame), rows: rows.clone() }.write(dir)?;
    }
    Ok(EvalRun { rows, gif, policy })
}
