//! `genflow train-rl`, `genflow eval` (of a policy) and `genflow bench rl`.

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::emit;
use crate::io::write_gif;
use crate::nn::ComputeDevice;
use crate::rl::{self, Agent, NoiseConfig, ObsKind, RewardKind, RlConfig};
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
    let mut trace_rows: Vec<rl::TraceRow> = Vec::new();
    let mut settings: Vec<(String, f64, f64)> = vec![];
    if sweep {
        settings.push(("none".into(), 0.0, 0.0));
        settings.extend(rl::PAPER_SETTINGS.iter().map(|&(n, g, d)| (n.to_string(), g, d)));
    } else {
        let (g, d) = noise.unwrap_or((0.0, 0.0));
        settings.push((if noise.is_some() { "noise".into() } else { "as trained".into() }, g, d));
    }
    let mut rows = Vec::new();
    let mut gif = None;
    let mut policy = None;
    let trained = read_run_config(dir)?.rl;
    if starts == rl::EvalStarts::Training && trained.train_starts > 0 && episodes > trained.train_starts {
        bail!("--episodes {episodes}: {} has only {} training starts (rl.train_starts)", dir.display(), trained.train_starts);
    }
    let base = trained.noise;
    for (i, (name, g, d)) in settings.iter().enumerate() {
        let n = if name == "as trained" { base } else { NoiseConfig { gauss: *g, drift: *d, base_px_480: base.base_px_480 } };
        let mut p = load_policy(dir, kind, Some(n))?;
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let record = i == 0;
        policy = Some(p.chosen.clone());
        let seed_base = starts.seed_base(&p.cfg.rl);
        let (rate, ret, outcomes) = rl::evaluate(&p.agent, &mut p.env, episodes, seed_base, |env, ep, decision| {
            if record && ep == 0 {
                frames.push(env.overlay_frame()?);
            }
            if record && trace.is_some() {
                trace_rows.push(rl::TraceRow::of(env, ep, decision));
            }
            Ok(())
        })?;
        if record && !frames.is_empty() {
            let path = dir.join("eval.gif");
            let s = p.env.image_size();
            write_gif(&path, &frames, s, s, 10.0)?;
            gif = Some(path.display().to_string());
        }
        rows.push(rl::NoiseEvalRow { setting: name.clone(), gauss: n.gauss, drift: n.drift, success_rate: rate, mean_return: ret, outcomes: rl::OutcomeCounts::of(&outcomes) });
    }
    let policy = policy.expect("at least one setting");
    if let Some(t) = trace {
        crate::io::write_csv(t, &trace_rows)?;
    }
    // The run's own record of its held-out success (for `genflow report`),
    // unless the flow was perturbed in a way the run was not trained with.
    if starts == rl::EvalStarts::HeldOut && noise.is_none() {
        rl::HeldOut { episodes, policy_frame: policy.best.as_ref().map(|b| b.frame), rows: rows.clone() }.write(dir)?;
    }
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

#[derive(Serialize)]
struct BenchRow {
    what: String,
    per_s: f64,
    unit: &'static str,
}

/// Updates/s at the quickstart and the paper network sizes, and env steps/s with the reward.
pub fn bench_rl(cfg: &RlConfig, paper: &RlConfig, seconds: f64, kind: ComputeDevice, json: bool) -> Result<()> {
    let dev = crate::nn::device(kind, 0)?;
    let mut rows = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for (name, c) in [("quickstart", cfg), ("paper", paper)] {
        // The CPU's dense learner and burn's graph on the same shapes (pixels: burn only).
        let learners = [(false, rl::LearnerKind::for_device(kind)), (false, rl::LearnerKind::Burn), (true, rl::LearnerKind::Burn)];
        for (i, (pixels, learner)) in learners.into_iter().enumerate() {
            if i == 1 && learner == learners[0].1 {
                continue;
            }
            let (obs_dim, px) = if pixels { (3 * c.pixels_size * c.pixels_size, Some((3, c.pixels_size))) } else { (40, None) };
            let ac = rl::AgentConfig { obs_dim, pixels: px, action_dim: 7, feature_dim: c.feature_dim, hidden_dim: c.hidden_dim, lr: c.lr, critic_tau: c.critic_tau, std_clip: c.std_clip, shift_pad: c.shift_pad, seed: 0, learner };
            let mut agent = Agent::new(ac, &dev);
            let mut replay = rl::Replay::new(obs_dim, pixels, 7, 10_000);
            let obs = || if pixels { rl::Obs::Pixels(vec![128; obs_dim]) } else { rl::Obs::Vector(vec![0.1; obs_dim]) };
            let mut e = rl::Episode::new(&obs());
            for _ in 0..c.batch.max(50) {
                e.push(&[0.0; 7], 0.5, &obs());
            }
            replay.add(e);
            let t0 = Instant::now();
            let mut n = 0;
            while t0.elapsed().as_secs_f64() < seconds || n < 2 {
                let b = replay.sample(c.batch, c.nstep, c.discount, &mut rng);
                agent.update(&b, 0.2, &mut rng);
                n += 1;
            }
            let what = match (pixels, learner) {
                (true, _) => "pixels 84 px, burn",
                (false, rl::LearnerKind::Dense) => "vector obs, dense",
                (false, rl::LearnerKind::Burn) => "vector obs, burn graph",
            };
            rows.push(BenchRow { what: format!("{name} update ({what}, hidden {}, batch {})", c.hidden_dim, c.batch), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "updates/s" });
            show(rows.last(), json);
        }
    }
    // Environment steps with tracking and the reward (flow made once; the reset cost is separate).
    if cfg.flow_checkpoint.is_some() || cfg.reward != RewardKind::Genflow {
        let mut env = rl::make_env(cfg, kind, 0)?;
        let t0 = Instant::now();
        env.reset(0, 0)?;
        rows.push(BenchRow { what: "reset with flow generation".into(), per_s: 1.0 / t0.elapsed().as_secs_f64(), unit: "resets/s" });
        show(rows.last(), json);
        let t0 = Instant::now();
        let mut steps = 0;
        let a = vec![0.1f32; env.action_dim()];
        while t0.elapsed().as_secs_f64() < seconds {
            let out = env.step(&a)?;
            steps += cfg.action_repeat;
            if out.done {
                env.reset(0, 0)?;
            }
        }
        rows.push(BenchRow { what: format!("env steps with tracking and reward ({} on {})", cfg.task, cfg.robot), per_s: steps as f64 / t0.elapsed().as_secs_f64(), unit: "env steps/s" });
        show(rows.last(), json);
        // The parts of an agent step, each alone: the robot's IK and the
        // physics without the flow env around them, acting, and sampling.
        let mut bare = crate::env::Env::new(&cfg.task, cfg.robot)?;
        bare.reset(0)?;
        let full = vec![0.1f64; bare.robot().action_dim()];
        let (t0, mut steps) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < seconds {
            bare.step(&full)?;
            steps += 1;
            if steps % cfg.episode_steps == 0 {
                bare.reset(0)?;
            }
        }
        rows.push(BenchRow { what: format!("  of which the robot, its IK and the physics ({} on {})", cfg.task, cfg.robot), per_s: steps as f64 / t0.elapsed().as_secs_f64(), unit: "env steps/s" });
        show(rows.last(), json);
        let agent = Agent::new(rl::agent_config(cfg, &env, 0, kind), &dev);
        let obs = env.reset(0, 0)?;
        let (t0, mut n) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < seconds.min(1.0) || n < 2 {
            std::hint::black_box(agent.act(&obs, 0.2, &mut rng));
            n += 1;
        }
        rows.push(BenchRow { what: "act: one observation through the actor".into(), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "actions/s" });
        show(rows.last(), json);
        let (obs_dim, px) = env.obs_spec();
        let mut replay = rl::Replay::new(obs_dim, px.is_some(), env.action_dim(), 100_000);
        for _ in 0..20 {
            let mut e = rl::Episode::new(&obs);
            for _ in 0..cfg.episode_steps / cfg.action_repeat {
                e.push(&a, 0.1, &obs);
            }
            replay.add(e);
        }
        let (t0, mut n) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < seconds.min(1.0) || n < 2 {
            std::hint::black_box(replay.sample(cfg.batch, cfg.nstep, cfg.discount, &mut rng));
            n += 1;
        }
        rows.push(BenchRow { what: format!("replay sample (batch {}, {}-step)", cfg.batch, cfg.nstep), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "batches/s" });
        show(rows.last(), json);
        // Whole agent steps as train-rl takes them: act, then the environment
        // step and one update, in turn or side by side (`rl.overlap`).
        let mut loops = vec![(rl::LearnerKind::for_device(kind), false), (rl::LearnerKind::for_device(kind), true)];
        if loops[0].0 != rl::LearnerKind::Burn {
            loops.push((rl::LearnerKind::Burn, true));
        }
        for (learner, overlap) in loops {
            let mut agent = Agent::new(rl::AgentConfig { learner, ..rl::agent_config(cfg, &env, 0, kind) }, &dev);
            let (obs_dim, px) = env.obs_spec();
            let mut replay = rl::Replay::new(obs_dim, px.is_some(), env.action_dim(), 10_000);
            let mut obs = env.reset(0, 0)?;
            let mut e = rl::Episode::new(&obs);
            for _ in 0..cfg.batch.max(50) {
                let out = env.step(&a)?;
                e.push(&a, 0.0, &out.obs);
                if out.done {
                    env.reset(0, 0)?;
                }
            }
            replay.add(e);
            let t0 = Instant::now();
            let (mut frames, mut agent_steps) = (0, 0);
            // In turn, each part's share of the loop's time: the env step, the update, the rest.
            let (mut in_env, mut in_update) = (0.0, 0.0);
            while t0.elapsed().as_secs_f64() < seconds || frames == 0 {
                let action = agent.act(&obs, 0.2, &mut rng);
                let batch = replay.sample(cfg.batch, cfg.nstep, cfg.discount, &mut rng);
                let (out, _, parts) = rl::step_and_update(&mut env, &action, &mut agent, Some(&batch), 0.2, &mut rng, overlap);
                let out = out?;
                in_env += parts.env.as_secs_f64();
                in_update += parts.update.as_secs_f64();
                frames += out.env_steps;
                agent_steps += 1;
                obs = if out.done { env.reset(0, 0)? } else { out.obs };
            }
            let total = t0.elapsed().as_secs_f64();
            let how = if overlap { "side by side" } else { "in turn" };
            let by = if learner == rl::LearnerKind::Burn { "burn graph" } else { "dense" };
            rows.push(BenchRow { what: format!("agent steps: act, env step and update {how} ({by}, hidden {})", cfg.hidden_dim), per_s: frames as f64 / total, unit: "frames/s" });
            show(rows.last(), json);
            if !overlap {
                let per_step = |s: f64| 1e3 * s / agent_steps as f64;
                for (part, secs) in [("the env step", in_env), ("the update", in_update), ("acting, sampling and resets", total - in_env - in_update)] {
                    rows.push(BenchRow { what: format!("  of which {part}"), per_s: per_step(secs), unit: "ms per agent step" });
                    show(rows.last(), json);
                }
            }
        }
    } else {
        eprintln!("env steps with the reward: skipped (give --flow-checkpoint or set rl.flow_checkpoint)");
    }
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    }
    Ok(())
}

fn show(row: Option<&BenchRow>, json: bool) {
    if let (Some(r), false) = (row, json) {
        println!("{:<72} {:>10.1} {}", r.what, r.per_s, r.unit);
    }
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
