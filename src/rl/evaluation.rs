//! Evaluation episodes: the policy's mean action from fixed starts, played
//! in turn on one environment, or shared with a second environment on a
//! thread of its own (`SideEnv`, with `rl.overlap`) so that both cores
//! play. An episode's result depends only on the policy and its start (a
//! reset restores the whole state; a start's generated flow is the same on
//! any environment), so the split gives the numbers one environment gives.

use anyhow::{anyhow, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::agent::{Agent, MeanPolicy};
use super::flow_env::FlowEnv;
use super::side_env::SideEnv;
use super::outcome::{EpisodeEnd, EpisodeOutcome};
use super::replay::Obs;
use super::reward::RewardTerms;

/// One evaluation episode: every decision's total reward in order, and how it ended.
pub struct PlayedEpisode {
    pub rewards: Vec<f64>,
    pub end: EpisodeEnd,
}

/// Plays the episode of start `seed` with `act`. `on_step` sees the env
/// after the reset (no decision) and after each decision (the action taken
/// and what it was paid).
pub fn play_episode(mut act: impl FnMut(&Obs) -> Vec<f32>, env: &mut FlowEnv, seed: u64, mut on_step: impl FnMut(&mut FlowEnv, Option<(&[f32], &RewardTerms)>) -> Result<()>) -> Result<PlayedEpisode> {
    let mut obs = env.reset(seed, seed)?;
    on_step(env, None)?;
    let (mut success, mut rewards) = (false, Vec::new());
    loop {
        let a = act(&obs);
        let out = env.step(&a)?;
        on_step(env, Some((&a, &out.terms)))?;
        rewards.push(out.terms.total);
        success |= out.success;
        obs = out.obs;
        if out.done {
            break;
        }
    }
    let outcome = EpisodeOutcome::of(success, env.subgoal_seen(), &env.phase());
    let unmet = if outcome == EpisodeOutcome::Complete { Vec::new() } else { env.unmet() };
    let end = EpisodeEnd { outcome, unmet, released: env.env.released(), gap_to_flow_end: env.gap_to_flow_end() };
    Ok(PlayedEpisode { rewards, end })
}

/// (success rate, mean return, how each episode ended) of episodes in start
/// order; the return is summed decision by decision in that order, so a
/// split evaluation's figure has the bits of one played in turn.
fn summarise(played: Vec<PlayedEpisode>) -> (f64, f64, Vec<EpisodeEnd>) {
    let n = played.len().max(1) as f64;
    let mut ret = 0.0;
    for r in played.iter().flat_map(|p| &p.rewards) {
        ret += r;
    }
    let ends: Vec<EpisodeEnd> = played.into_iter().map(|p| p.end).collect();
    (ends.iter().filter(|e| e.outcome.is_success()).count() as f64 / n, ret / n, ends)
}

/// Runs `episodes` evaluation episodes with the mean action, from the
/// starts `seed_base`, `seed_base + 1`, ..., in turn on `env`; (success
/// rate, mean return, how each episode ended). `on_step` gets the episode's
/// index besides what `play_episode` gives it.
pub fn evaluate(agent: &Agent, env: &mut FlowEnv, episodes: usize, seed_base: u64, mut on_step: impl FnMut(&mut FlowEnv, usize, Option<(&[f32], &RewardTerms)>) -> Result<()>) -> Result<(f64, f64, Vec<EpisodeEnd>)> {
    // With std = 0 acting draws nothing; the stream is only the argument `act` takes.
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let played = (0..episodes)
        .map(|j| play_episode(|obs| agent.act(obs, 0.0, &mut rng), env, seed_base + j as u64, |env, d| on_step(env, j, d)))
        .collect::<Result<Vec<_>>>()?;
    Ok(summarise(played))
}

/// `evaluate` with the odd-numbered episodes played by `side` beside the
/// even-numbered ones on `env`; `on_step` sees `env`'s episodes only. Each
/// environment keeps the flows of the starts it plays, so every start's
/// flow is made once.
pub fn evaluate_split(policy: &MeanPolicy, env: &mut FlowEnv, side: &SideEnv, episodes: usize, seed_base: u64, mut on_step: impl FnMut(&mut FlowEnv, usize, Option<(&[f32], &RewardTerms)>) -> Result<()>) -> Result<(f64, f64, Vec<EpisodeEnd>)> {
    let seed = |j: usize| seed_base + j as u64;
    side.start_play(policy.clone(), (1..episodes).step_by(2).map(seed).collect())?;
    let mine: Result<Vec<PlayedEpisode>> = (0..episodes).step_by(2).map(|j| play_episode(|obs| policy.act(obs), env, seed(j), |env, d| on_step(env, j, d))).collect();
    // The side's answer is taken even when this side failed, so that it is idle after.
    let theirs = side.finish_play();
    let (mine, theirs) = (mine?, theirs?);
    let mut played = Vec::with_capacity(episodes);
    let (mut mine, mut theirs) = (mine.into_iter(), theirs.into_iter());
    for j in 0..episodes {
        let next = if j % 2 == 0 { mine.next() } else { theirs.next() };
        played.push(next.ok_or_else(|| anyhow!("the evaluation thread returned too few episodes"))?);
    }
    Ok(summarise(played))
}
