//! `genflow bench rl`: DrQ-v2 updates/s at the quickstart's and the paper's
//! sizes, and an agent step part by part.

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

use crate::nn::ComputeDevice;
use crate::rl::{self, Agent, RewardKind, RlConfig};

/// One measured figure.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub what: String,
    pub per_s: f64,
    pub unit: &'static str,
}

/// Updates/s at the quickstart and the paper network sizes, and env steps/s
/// with the reward (only when `cfg` can make its reward: a flow model, or a
/// reward without flow). `on_row` sees each row as it is measured.
pub fn run(cfg: &RlConfig, paper: &RlConfig, seconds: f64, kind: ComputeDevice, on_row: &mut dyn FnMut(&BenchRow)) -> Result<Vec<BenchRow>> {
    let dev = crate::nn::device(kind, 0)?;
    let mut rows = Vec::new();
    let mut record = |row: BenchRow| {
        on_row(&row);
        rows.push(row);
    };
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
            record(BenchRow { what: format!("{name} update ({what}, hidden {}, batch {})", c.hidden_dim, c.batch), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "updates/s" });
        }
    }
    // Environment steps with tracking and the reward (flow made once; the reset cost is separate).
    if cfg.flow_checkpoint.is_some() || cfg.reward != RewardKind::Genflow {
        let mut env = rl::make_env(cfg, kind, 0)?;
        let t0 = Instant::now();
        env.reset(0, 0)?;
        record(BenchRow { what: "reset with flow generation".into(), per_s: 1.0 / t0.elapsed().as_secs_f64(), unit: "resets/s" });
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
        record(BenchRow { what: format!("env steps with tracking and reward ({} on {})", cfg.task, cfg.robot), per_s: steps as f64 / t0.elapsed().as_secs_f64(), unit: "env steps/s" });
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
        record(BenchRow { what: format!("  of which the robot, its IK and the physics ({} on {})", cfg.task, cfg.robot), per_s: steps as f64 / t0.elapsed().as_secs_f64(), unit: "env steps/s" });
        let agent = Agent::new(rl::agent_config(cfg, &env, 0, kind), &dev);
        let obs = env.reset(0, 0)?;
        let (t0, mut n) = (Instant::now(), 0usize);
        while t0.elapsed().as_secs_f64() < seconds.min(1.0) || n < 2 {
            std::hint::black_box(agent.act(&obs, 0.2, &mut rng));
            n += 1;
        }
        record(BenchRow { what: "act: one observation through the actor".into(), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "actions/s" });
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
        record(BenchRow { what: format!("replay sample (batch {}, {}-step)", cfg.batch, cfg.nstep), per_s: n as f64 / t0.elapsed().as_secs_f64(), unit: "batches/s" });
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
            record(BenchRow { what: format!("agent steps: act, env step and update {how} ({by}, hidden {})", cfg.hidden_dim), per_s: frames as f64 / total, unit: "frames/s" });
            if !overlap {
                let per_step = |s: f64| 1e3 * s / agent_steps as f64;
                for (part, secs) in [("the env step", in_env), ("the update", in_update), ("acting, sampling and resets", total - in_env - in_update)] {
                    record(BenchRow { what: format!("  of which {part}"), per_s: per_step(secs), unit: "ms per agent step" });
                }
            }
        }
    }
    Ok(rows)
}
