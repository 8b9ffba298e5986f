//! Reinforcement learning with the flow-shaped reward: DrQ-v2 (networks,
//! learner, replay), the phase reward with the delta-flow term, the noise
//! model on generated flows, the RL environment (action repeat, generated
//! flow, tracking, observations), training and evaluation.

mod agent;
mod config;
mod curriculum;
mod dense_learner;
mod eval;
mod evaluation;
mod flow_env;
mod loop_times;
mod make_env;
mod networks;
mod noise;
mod obs_norm;
mod outcome;
mod policy;
mod replay;
pub mod results;
mod reward;
mod seeds;
mod side_env;
mod trace;
mod train;

pub use agent::{random_shift, Agent, AgentConfig, LearnerKind, UpdateMetrics};
pub use curriculum::DemoCurriculum;
pub use eval::{evaluate_run, EvalRequest, EvalRun};
pub use config::{ActionSpace, KEYPOINT_CHOICES, FlowClock, FlowSource, NoiseConfig, ObsKind, ObsNormKind, PolicySelect, RewardConfig, RewardKind, RlConfig};
pub use flow_env::{EpisodeFlow, FlowEnv, StepOut};
pub use loop_times::LoopTimes;
pub use noise::{perturb, PAPER_SETTINGS};
pub use obs_norm::ObsNorm;
pub use outcome::{EpisodeEnd, EpisodeOutcome, OutcomeCounts};
pub use replay::{Batch, Episode, Obs, Replay};
pub use reward::{r_delta, reward, DeltaFlow, RewardTerms};
pub use results::{HeldOut, NoiseEvalRow, RunResult, HELDOUT_FILE, PAPER_TASKS};
pub use policy::{chosen_policy, load_policy, read_run_config, ChosenPolicy, Policy};
pub use trace::TraceRow;
pub use seeds::{train_seed, EVAL_SEED_BASE, SELECT_SEED_BASE};
pub use evaluation::evaluate;
pub use make_env::make_env;
pub use train::{agent_config, step_and_update, train, EpisodeRow, EvalRow, RlState, RunConfig, TrainOutcome, BestPolicy, EvalStarts};
