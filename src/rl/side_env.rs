//! train-rl's second environment: a thread that builds its own `FlowEnv` of
//! the run's config (its own flow model, renderer and caches; none of them
//! leave their thread) and does the work of the training thread's pauses
//! beside it, where one core would idle: half of each evaluation's
//! episodes, and the flow of the next new training start while the
//! training thread makes the flow of the one it resets to. What it sends
//! back (episode results, flows) is the same as the training thread's own
//! environment would make, so a run with it is a run without it.

use anyhow::{anyhow, bail, Result};
use burn::tensor::Device;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::thread::JoinHandle;

use super::agent::MeanPolicy;
use super::config::RlConfig;
use super::evaluation::{play_episode, PlayedEpisode};
use super::flow_env::EpisodeFlow;

enum Job {
    Play(Box<MeanPolicy>, Vec<u64>),
    Flow(u64),
}

enum Done {
    Ready,
    Played(Vec<PlayedEpisode>),
    Flow(Option<EpisodeFlow>),
}

pub struct SideEnv {
    jobs: Option<Sender<Job>>,
    done: Receiver<Result<Done>>,
    thread: Option<JoinHandle<()>>,
}

impl SideEnv {
    /// Starts the thread and waits until its environment for `cfg` is built
    /// with the flow model on `device` (not reseeded: call it before the
    /// learner draws its weights, so that what the model's loading draws
    /// from burn's generator is drawn before the reseed that precedes them).
    pub fn spawn(cfg: RlConfig, device: Device) -> Result<Self> {
        let (jobs, job_rx) = channel::<Job>();
        let (done_tx, done) = channel();
        let thread = std::thread::Builder::new().name("side-env".into()).spawn(move || {
            let mut env = match super::make_env::make_env_on(&cfg, device) {
                Ok(env) => env,
                Err(e) => {
                    let _ = done_tx.send(Err(e.context("train-rl's second environment")));
                    return;
                }
            };
            if done_tx.send(Ok(Done::Ready)).is_err() {
                return;
            }
            for job in job_rx {
                let done = match job {
                    Job::Play(policy, seeds) => seeds.iter().map(|&s| play_episode(|obs| policy.act(obs), &mut env, s, |_, _| Ok(()))).collect::<Result<_>>().map(Done::Played),
                    Job::Flow(seed) => env.made_flow(seed).map(Done::Flow),
                };
                if done_tx.send(done).is_err() {
                    return;
                }
            }
        })?;
        let side = Self { jobs: Some(jobs), done, thread: Some(thread) };
        match side.recv()? {
            Done::Ready => Ok(side),
            _ => bail!("train-rl's second environment answered before it was ready"),
        }
    }

    fn send(&self, job: Job) -> Result<()> {
        let jobs = self.jobs.as_ref().expect("the job queue lives as long as the thread");
        jobs.send(job).map_err(|_| anyhow!("train-rl's second environment has stopped"))
    }

    fn recv(&self) -> Result<Done> {
        self.done.recv().map_err(|_| anyhow!("train-rl's second environment has stopped"))?
    }

    /// Starts playing the episodes of `seeds` with `policy`; `finish_play` takes them.
    pub fn start_play(&self, policy: MeanPolicy, seeds: Vec<u64>) -> Result<()> {
        self.send(Job::Play(Box::new(policy), seeds))
    }

    pub fn finish_play(&self) -> Result<Vec<PlayedEpisode>> {
        match self.recv()? {
            Done::Played(p) => Ok(p),
            _ => bail!("train-rl's second environment answered another job"),
        }
    }

    /// Starts making the generated flow of start `seed`; `finish_flow` takes it.
    pub fn start_flow(&self, seed: u64) -> Result<()> {
        self.send(Job::Flow(seed))
    }

    pub fn finish_flow(&self) -> Result<Option<EpisodeFlow>> {
        match self.recv()? {
            Done::Flow(f) => Ok(f),
            _ => bail!("train-rl's second environment answered another job"),
        }
    }
}

impl Drop for SideEnv {
    fn drop(&mut self) {
        // Closing the queue ends the thread's loop.
        self.jobs.take();
        if let Some(t) = self.thread.take()
            && let Err(panic) = t.join()
            && !std::thread::panicking()
        {
            std::panic::resume_unwind(panic);
        }
    }
}
