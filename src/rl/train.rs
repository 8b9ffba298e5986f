//! `genflow train-rl`: DrQ-v2 on one task with the chosen reward and
//! observation. A run folder holds `config.json` (the resolved `rl`
//! section and seed), `train.csv` (one row per episode), `eval.csv`,
//! `success.png` and `rewards.png`, the networks (SafeTensors), the replay
//! buffer (`replay.npz`), Adam's moments (`*_optim.bpk`) and `state.json`.
//! A killed run, started again with the same config, resumes from its last
//! checkpoint and ends as an uninterrupted run does: every random stream is
//! drawn afresh per episode from (seed, episode), and checkpoints fall at
//! episode ends. A NaN loss stops training with a message and keeps the
//! last good checkpoint.

use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::agent::{Agent, AgentConfig, LearnerKind, PendingUpdate, UpdateMetrics};
use super::seeds::{train_seed, EVAL_SEED_BASE, FRESH_SEED_BASE, SELECT_SEED_BASE};
use super::config::{ObsNormKind, RlConfig};
use super::obs_norm::ObsNorm;
use super::curriculum::draw_share;
use super::evaluation::{evaluate, evaluate_split};
use super::make_env::make_env;
use super::side_env::SideEnv;
use super::flow_env::{FlowEnv, StepOut};
use super::loop_times::{LoopTimes, StepTimes};
use super::replay::{Batch, Episode, Replay};
use super::reward::RewardTerms;
use crate::io::{line_plot, read_csv, write_atomic, write_csv, write_state, Plot, Report, RunDir, Series};
use crate::nn::{device, ComputeDevice};

/// The flow-noise seed of training episode 0 (`rl.noise`), and of the
/// first demonstration (`rl.demo_episodes`), far from each other.
const TRAIN_NOISE_SEED_BASE: u64 = 7_000_000;
const DEMO_NOISE_SEED_BASE: u64 = 8_000_000;

/// Which starts `eval` runs a policy from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum EvalStarts {
    /// Starts no training episode saw (reset seeds from `EVAL_SEED_BASE`).
    #[default]
    HeldOut,
    /// The run's own training starts (`train_start_base` on, `train_starts`
    /// of them; with fresh starts, the first training episodes' ones).
    Training,
}

impl EvalStarts {
    /// The reset seed of the first evaluation episode.
    pub fn seed_base(self, cfg: &RlConfig) -> u64 {
        match self {
            EvalStarts::HeldOut => EVAL_SEED_BASE,
            EvalStarts::Training if cfg.train_starts > 0 => cfg.train_start_base,
            EvalStarts::Training => FRESH_SEED_BASE,
        }
    }
}

/// The evaluation during training that chose the `best` policy
/// (`best/best.json` beside its networks).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestPolicy {
    pub frame: usize,
    pub success_rate: f64,
    pub mean_return: f64,
    /// Whether the observation normaliser was frozen when these networks
    /// were kept. It freezes before the first update, so networks kept
    /// earlier are untrained and act on raw observations (records from before
    /// this field: assumed frozen, so a missing `obs_norm.json` is refused).
    #[serde(default = "frozen")]
    pub normalised: bool,
}

fn frozen() -> bool {
    true
}

impl BestPolicy {
    /// Whether an evaluation with these figures beats this one (ties go to the later).
    pub fn beaten_by(&self, success_rate: f64, mean_return: f64) -> bool {
        (success_rate, mean_return) >= (self.success_rate, self.mean_return)
    }

    /// The best policy saved in run folder `dir`, if any.
    pub fn read(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join("best").join("best.json");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        Ok(Some(serde_json::from_str(&text).with_context(|| format!("{}: not a best-policy record", path.display()))?))
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RlState {
    pub frames: usize,
    pub agent_steps: usize,
    pub episodes: usize,
    pub finished: bool,
    pub seconds: f64,
    /// The last update's critic loss (the next episode's row reports it until an update).
    #[serde(default)]
    pub critic_loss: Option<f64>,
    /// Environment steps of the expert's episodes in the replay (`rl.demo_episodes`; not in `frames`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub demo_frames: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// One training episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    pub frame: usize,
    pub episode: usize,
    pub episode_return: f64,
    pub success: bool,
    pub reach: f64,
    pub subgoal: f64,
    pub flow: f64,
    pub success_reward: f64,
    pub critic_loss: Option<f64>,
    pub frames_per_s: f64,
    /// Environment steps the scripted expert took before the policy (`rl.demo_resets`; 0: from the start).
    #[serde(default)]
    pub demo_steps: usize,
    /// The share of the expert's steps drawn for a demo reset (none: a plain reset).
    #[serde(default)]
    pub demo_share: Option<f64>,
}

/// One evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    pub frame: usize,
    pub success_rate: f64,
    pub mean_return: f64,
}

/// The saved config of a run: what it was trained with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub seed: u64,
    pub rl: RlConfig,
}

/// The learner's sizes and rates for `env`, computed on `kind` (the dense learner on the CPU).
pub fn agent_config(cfg: &RlConfig, env: &FlowEnv, seed: u64, kind: ComputeDevice) -> AgentConfig {
    let (obs_dim, pixels) = env.obs_spec();
    AgentConfig {
        obs_dim,
        pixels,
        action_dim: env.action_dim(),
        feature_dim: cfg.feature_dim,
        hidden_dim: cfg.hidden_dim,
        lr: cfg.lr,
        critic_tau: cfg.critic_tau,
        std_clip: cfg.std_clip,
        shift_pad: cfg.shift_pad,
        seed,
        learner: super::agent::LearnerKind::for_device(kind),
    }
}

pub struct TrainOutcome {
    pub state: RlState,
    pub evals: Vec<EvalRow>,
    pub dir: PathBuf,
    /// Where this process's share of the run spent its time.
    pub times: LoopTimes,
}

pub fn train(cfg: &RlConfig, seed: u64, dir: &Path, kind: ComputeDevice, report: &dyn Report) -> Result<TrainOutcome> {
    cfg.validate()?;
    let run_cfg = RunConfig { seed, rl: cfg.clone() };
    // `overlap` changes where an update runs, not what it computes.
    let identity = |c: &RunConfig| RunConfig { seed: c.seed, rl: RlConfig { overlap: true, ..c.rl.clone() } };
    let run = RunDir::open(dir, "train-rl", &run_cfg, |a, b| identity(a) == identity(b))?;
    let mut state: RlState = run.state()?.unwrap_or_default();
    // The flow model and the task are checked before anything is written.
    let mut env = make_env(cfg, kind, seed)?;
    run.create(&run_cfg)?;
    let agent_cfg = agent_config(cfg, &env, seed, kind);
    // The second environment, where the policy can act on another thread
    // (the dense learner's; none for a finished run): built before the
    // reseed below, so that the learner's weights are drawn as without it.
    let side = (cfg.overlap && !state.finished && agent_cfg.pixels.is_none() && agent_cfg.learner == LearnerKind::Dense)
        .then(|| -> Result<SideEnv> { SideEnv::spawn(cfg.clone(), device(kind, seed)?) })
        .transpose()?;
    let dev = device(kind, seed)?;
    let mut agent = Agent::new(agent_cfg, &dev);
    let (obs_dim, pixels) = env.obs_spec();
    let mut replay = Replay::new(obs_dim, pixels.is_some(), env.action_dim(), cfg.replay_capacity).with_demo_batch(cfg.demo_batch);
    let mut rows: Vec<EpisodeRow> = read_csv(&dir.join("train.csv"))?;
    let mut evals: Vec<EvalRow> = read_csv(&dir.join("eval.csv"))?;
    if state.frames > 0 {
        agent.load(dir).context("the checkpoint to resume from")?;
        agent.load_optimizers(dir).context("the checkpoint to resume from")?;
        replay.load(&dir.join("replay.npz")).context("the replay buffer to resume from")?;
        rows.retain(|r| r.frame <= state.frames);
        if !state.finished {
            eprintln!("train-rl: resuming {} from frame {} (episode {})", dir.display(), state.frames, state.episodes);
        }
        evals.retain(|r| r.frame <= state.frames);
    }
    if state.finished {
        return Ok(TrainOutcome { state, evals, dir: dir.to_path_buf(), times: LoopTimes::default() });
    }

    let bar = report.bar(cfg.frames as u64, "train-rl");
    if cfg.demo_episodes > 0 && state.frames == 0 {
        let (successes, frames) = record_demos(cfg, seed, &mut env, &mut replay)?;
        state.demo_frames = frames;
        report.line(&bar, &format!("train-rl: {} episodes of the scripted expert in the replay ({successes} complete, {frames} environment steps, not counted in the frames), {:.0}% of each batch", cfg.demo_episodes, 100.0 * cfg.demo_batch));
    }
    bar.set_position(state.frames as u64);
    let t0 = Instant::now();
    let seconds0 = state.seconds;
    let frames0 = state.frames;
    let seed_steps = cfg.seed_frames / cfg.action_repeat;
    let mut next_eval = (state.frames / cfg.eval_every + 1) * cfg.eval_every;
    let mut next_ckpt = (state.frames / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
    let mut last_loss = state.critic_loss;
    let mut best = BestPolicy::read(dir)?.filter(|b| b.frame <= state.frames);
    let mut times = LoopTimes::default();
    // The update in flight beside the environment steps (`rl.spread_update`).
    let mut pending: Option<PendingUpdate> = None;
    while state.frames < cfg.frames {
        // The seed frames are over: measure and freeze the observation
        // statistics before the first update (at an episode boundary, so
        // that every stored episode of the seed frames is in the measure).
        if cfg.obs_norm == ObsNormKind::SeedFrames && pixels.is_none() && agent.obs_norm().is_none() && state.agent_steps >= seed_steps && !replay.is_empty() {
            agent.set_obs_norm(ObsNorm::fit(replay.vector_obs(), obs_dim)?)?;
        }
        let e = state.episodes;
        let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(e as u64));
        let start = train_seed(cfg, seed, e);
        let noise_seed = TRAIN_NOISE_SEED_BASE + e as u64;
        // Drawn only with demo resets on, so that runs without them keep their random streams.
        let mut demo_share = None;
        let watch = Instant::now();
        // A start without its flow yet: the second environment makes the
        // next new start's flow meanwhile (the flow a reset here would make).
        let prefetch = match &side {
            Some(side) if env.lacks_flow(start) => next_new_start(cfg, seed, e, start, &env).map(|s| side.start_flow(s).map(|()| s)).transpose()?,
            _ => None,
        };
        let reset = if cfg.demo_resets > 0.0 && rng.random::<f64>() < cfg.demo_resets {
            let history = rows.iter().filter_map(|r| r.demo_share.map(|s| (s, r.success)));
            let share = draw_share(cfg.demo_curriculum, history, &mut rng);
            demo_share = Some(share);
            env.reset_on_demo(start, noise_seed, share)
        } else {
            env.reset(start, noise_seed).map(|obs| (obs, 0))
        };
        // Taken even when the reset failed, so that the second environment is idle after.
        if let (Some(side), Some(s)) = (&side, prefetch) {
            if let Some(flow) = side.finish_flow()? {
                env.adopt_flow(s, flow);
            }
        }
        let (mut obs, demo_steps) = reset?;
        times.resets_s += watch.elapsed().as_secs_f64();
        times.episodes += 1;
        let mut episode = Episode::new(&obs);
        let mut terms = RewardTerms::default();
        let mut success = false;
        loop {
            let step = state.agent_steps;
            let watch = Instant::now();
            let action = if step < seed_steps.max(cfg.exploration_steps) { agent.random_action(&mut rng) } else { agent.act(&obs, cfg.stddev(step), &mut rng) };
            times.acting_s += watch.elapsed().as_secs_f64();
            let normalised = cfg.obs_norm == ObsNormKind::None || pixels.is_some() || agent.obs_norm().is_some();
            // This step's update learns from the replay, which holds finished
            // episodes only, so it does not depend on this step's transition:
            // it runs beside the environment step, on the other core, and the
            // result is the same as one after the other (the environment draws
            // no numbers from `rng`). `rl.overlap: false` runs them in turn.
            let watch = Instant::now();
            let batch = (step >= seed_steps && step % cfg.update_every == 0 && replay.len() >= cfg.batch && normalised)
                .then(|| replay.sample(cfg.batch, cfg.nstep, cfg.discount, &mut rng));
            times.sampling_s += watch.elapsed().as_secs_f64();
            let watch = Instant::now();
            let (out, metrics, step_times) = if cfg.spread_update {
                if let Some(b) = batch {
                    pending = Some(agent.begin_update(b, cfg.stddev(step), &mut rng, cfg.overlap));
                }
                let last_before_next = (step + 1) % cfg.update_every == 0;
                step_beside_pending(&mut env, &action, &mut agent, &mut pending, last_before_next)
            } else {
                step_and_update(&mut env, &action, &mut agent, batch.as_ref(), cfg.stddev(step), &mut rng, cfg.overlap)
            };
            times.add_step(step_times, watch.elapsed().as_secs_f64(), metrics.is_some());
            let out = out?;
            episode.push(&action, out.terms.total as f32, &out.obs);
            terms.add(&out.terms);
            success |= out.success;
            obs = out.obs;
            state.agent_steps += 1;
            state.frames += out.env_steps;
            if let Some(m) = metrics {
                if !m.critic_loss.is_finite() || !m.actor_loss.is_finite() {
                    let (what, loss) = if m.critic_loss.is_finite() { ("the actor loss", m.actor_loss) } else { ("the critic loss", m.critic_loss) };
                    return Err(run.non_finite(&format!("{what} became {loss}"), &format!("frame {}", state.frames)));
                }
                last_loss = Some(m.critic_loss);
            }
            if out.done {
                if out.terminal {
                    episode.end_in_terminal();
                }
                break;
            }
        }
        let watch = Instant::now();
        replay.add(episode);
        state.episodes += 1;
        let elapsed = t0.elapsed().as_secs_f64();
        let fps = (state.frames - frames0) as f64 / elapsed.max(1e-9);
        rows.push(EpisodeRow {
            frame: state.frames,
            episode: e,
            episode_return: terms.total,
            success,
            reach: terms.reach,
            subgoal: terms.subgoal,
            flow: terms.flow,
            success_reward: terms.success,
            critic_loss: last_loss,
            frames_per_s: fps,
            demo_steps,
            demo_share,
        });
        let recent = &rows[rows.len().saturating_sub(20)..];
        let rate = recent.iter().filter(|r| r.success).count() as f64 / recent.len() as f64;
        bar.set_position(state.frames.min(cfg.frames) as u64);
        bar.set_message(format!("{fps:.0} f/s R {:.1} succ {:.0}%", terms.total, 100.0 * rate));
        let last = state.frames >= cfg.frames;
        let mut new_best = false;
        times.bookkeeping_s += watch.elapsed().as_secs_f64();
        if state.frames >= next_eval || last {
            let watch = Instant::now();
            let (rate, ret, _) = match (&side, agent.mean_policy()) {
                (Some(side), Some(policy)) if cfg.eval_episodes > 1 => evaluate_split(&policy, &mut env, side, cfg.eval_episodes, SELECT_SEED_BASE, |_, _, _| Ok(()))?,
                _ => evaluate(&agent, &mut env, cfg.eval_episodes, SELECT_SEED_BASE, |_, _, _| Ok(()))?,
            };
            times.evaluations_s += watch.elapsed().as_secs_f64();
            times.evaluations += 1;
            evals.push(EvalRow { frame: state.frames, success_rate: rate, mean_return: ret });
            if best.as_ref().is_none_or(|b| b.beaten_by(rate, ret)) {
                best = Some(BestPolicy { frame: state.frames, success_rate: rate, mean_return: ret, normalised: agent.obs_norm().is_some() });
                new_best = true;
            }
            next_eval = (state.frames / cfg.eval_every + 1) * cfg.eval_every;
            report.line(&bar, &format!("frame {:>7}: eval success {:.0}% over {} episodes, mean return {:.2} ({:.0} frames/s)", state.frames, 100.0 * rate, cfg.eval_episodes, ret, fps));
        }
        // A new best policy is written with a checkpoint of its own, so that
        // what is on disk always belongs to one moment of the run.
        if state.frames >= next_ckpt || last || new_best {
            let watch = Instant::now();
            state.finished = last;
            state.seconds = seconds0 + t0.elapsed().as_secs_f64();
            state.critic_loss = last_loss;
            checkpoint(&run, &agent, &replay, &state, &rows, &evals, best.as_ref().filter(|_| new_best))?;
            next_ckpt = (state.frames / cfg.checkpoint_every + 1) * cfg.checkpoint_every;
            times.checkpoints_s += watch.elapsed().as_secs_f64();
        }
    }
    bar.finish_and_clear();
    times.total_s = t0.elapsed().as_secs_f64();
    Ok(TrainOutcome { state, evals, dir: dir.to_path_buf(), times })
}

/// Runs the scripted expert (without noise) for `rl.demo_episodes` episodes
/// from the first training episodes' starts and keeps them in `replay` as
/// demonstrations. Returns how many completed the task and their
/// environment steps.
fn record_demos(cfg: &RlConfig, seed: u64, env: &mut FlowEnv, replay: &mut Replay) -> Result<(usize, usize)> {
    let (mut successes, mut frames) = (0, 0);
    for k in 0..cfg.demo_episodes {
        let start = train_seed(cfg, seed, k);
        let obs = env.reset(start, DEMO_NOISE_SEED_BASE + k as u64)?;
        let mut expert = env.expert(start);
        let mut episode = Episode::new(&obs);
        let mut success = false;
        loop {
            let (action, out) = env.expert_decision(expert.as_mut())?;
            episode.push(&action, out.terms.total as f32, &out.obs);
            success |= out.success;
            frames += out.env_steps;
            if out.done {
                if out.terminal {
                    episode.end_in_terminal();
                }
                break;
            }
        }
        successes += success as usize;
        replay.add_demo(episode);
    }
    Ok((successes, frames))
}

/// The start of the first episode after `episode` whose start has no flow
/// in `env` yet (other than `now`), looking a few thousand episodes ahead.
fn next_new_start(cfg: &RlConfig, seed: u64, episode: usize, now: u64, env: &FlowEnv) -> Option<u64> {
    (episode + 1..episode + 4096).map(|k| train_seed(cfg, seed, k)).find(|&s| s != now && env.lacks_flow(s))
}

/// One environment step with `action` and, given a batch, one update of
/// `agent`: side by side on two threads with `overlap`, else in turn. Both
/// give the same result, since the update reads only the batch and `rng`
/// and the environment neither. Each half is timed on the thread it ran on.
pub fn step_and_update(env: &mut FlowEnv, action: &[f32], agent: &mut Agent, batch: Option<&Batch>, std: f64, rng: &mut ChaCha8Rng, overlap: bool) -> (Result<StepOut>, Option<UpdateMetrics>, StepTimes) {
    let mut times = StepTimes::default();
    if !overlap {
        let t = Instant::now();
        let out = env.step(action);
        times.env = t.elapsed();
        let t = Instant::now();
        let metrics = batch.map(|b| agent.update(b, std, rng));
        if metrics.is_some() {
            times.update = t.elapsed();
        }
        return (out, metrics, times);
    }
    std::thread::scope(|scope| {
        let update = batch.map(|b| scope.spawn(|| { let t = Instant::now(); let m = agent.update(b, std, rng); (m, t.elapsed()) }));
        let t = Instant::now();
        let out = env.step(action);
        times.env = t.elapsed();
        let metrics = update.map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).map(|(m, d)| { times.update = d; m });
        (out, metrics, times)
    })
}

/// One environment step beside the update in flight (`rl.spread_update`),
/// which is applied after it when the next step starts a new update
/// (`last_before_next`) or the episode ends: the replay, the evaluations and
/// the checkpoints then see the agent whole.
fn step_beside_pending(env: &mut FlowEnv, action: &[f32], agent: &mut Agent, pending: &mut Option<PendingUpdate>, last_before_next: bool) -> (Result<StepOut>, Option<UpdateMetrics>, StepTimes) {
    let mut times = StepTimes::default();
    let t = Instant::now();
    let out = env.step(action);
    times.env = t.elapsed();
    let finish = last_before_next || out.as_ref().map_or(true, |o| o.done);
    let metrics = match pending.take() {
        Some(p) if finish => {
            let (m, d) = agent.finish_update(p);
            times.update = d;
            Some(m)
        }
        p => {
            *pending = p;
            None
        }
    };
    (out, metrics, times)
}

/// One checkpoint, committed whole (`io::Commit`): the networks, Adam's
/// moments, the replay, the tables and the state, and, given `best`, the
/// networks into `best/` with the record of the evaluation that chose them.
/// A non-finite weight fails it before anything is written.
fn checkpoint(run: &RunDir, agent: &Agent, replay: &Replay, state: &RlState, rows: &[EpisodeRow], evals: &[EvalRow], best: Option<&BestPolicy>) -> Result<()> {
    if !agent.is_finite() {
        return Err(run.non_finite("a weight became non-finite", &format!("frame {}", state.frames)));
    }
    let commit = run.checkpoint()?;
    let stage = commit.staging();
    agent.save(stage)?;
    agent.save_optimizers(stage)?;
    replay.save(&stage.join("replay.npz"))?;
    write_csv(&stage.join("train.csv"), rows)?;
    write_csv(&stage.join("eval.csv"), evals)?;
    if let Some(b) = best {
        std::fs::create_dir_all(stage.join("best")).with_context(|| format!("cannot create {}", stage.join("best").display()))?;
        agent.save(&stage.join("best"))?;
        write_atomic(stage.join("best").join("best.json"), serde_json::to_string_pretty(b)?.as_bytes())?;
    }
    write_state(stage, state)?;
    commit.finish()?;
    plots(run.path(), rows, evals)
}

/// `success.png`: evaluation success rate and the training episodes'
/// success over the last 20 against frames, y from 0 to 1. `rewards.png`:
/// per-episode sums of the reaching, sub-goal, flow and success terms,
/// smoothed over 10 episodes.
fn plots(dir: &Path, rows: &[EpisodeRow], evals: &[EvalRow]) -> Result<()> {
    let eval: Vec<(f64, f64)> = evals.iter().map(|e| (e.frame as f64, e.success_rate)).collect();
    let smooth = |f: &dyn Fn(&EpisodeRow) -> f64, w: usize| -> Vec<(f64, f64)> {
        (0..rows.len()).map(|i| { let s = &rows[i.saturating_sub(w - 1)..=i]; (rows[i].frame as f64, s.iter().map(f).sum::<f64>() / s.len() as f64) }).collect()
    };
    let success = Plot { title: "train-rl: success", x_label: "environment frames", y_label: "success rate", log_y: false, y_range: Some((0.0, 1.0)) };
    line_plot(&dir.join("success.png"), &success, &[Series::new("evaluation", eval), Series::new("training episodes (last 20)", smooth(&|r| r.success as u8 as f64, 20))])?;
    let rewards = Plot { title: "train-rl: reward terms per episode (mean of 10)", x_label: "environment frames", y_label: "sum over the episode", log_y: false, y_range: None };
    let terms = [("reach", smooth(&|r| r.reach, 10)), ("sub-goal", smooth(&|r| r.subgoal, 10)), ("flow", smooth(&|r| r.flow, 10)), ("success", smooth(&|r| r.success_reward, 10))];
    line_plot(&dir.join("rewards.png"), &rewards, &terms.map(|(n, p)| Series::new(n, p)))
}

