//! The `genflow` command line: parse, load the config, call the library.

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use genflow::commands::{self, envs::Policy};
use genflow::config::Config;
use genflow::robots::RobotKind;
use genflow::tasks::ExpertNoise;

#[derive(Parser)]
#[command(name = "genflow", version, about = "GenFlowRL: visual RL with rewards shaped by generated object-centric flow")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Options every command shares.
#[derive(Args, Clone)]
struct Common {
    /// YAML config (default: the embedded configs/quickstart.yaml).
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long, global = true)]
    json: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect and exercise the environments.
    Envs {
        #[command(subcommand)]
        command: EnvsCommand,
        #[command(flatten)]
        common: Common,
    },
    /// Render one expert episode as a GIF.
    Render {
        #[command(flatten)]
        env: EnvArgs,
        /// Output GIF.
        #[arg(long, default_value = "episode.gif")]
        out: PathBuf,
        /// Image size in pixels (square; default from the config).
        #[arg(long)]
        size: Option<usize>,
        #[command(flatten)]
        common: Common,
    },
    /// Measure throughput.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(Args, Clone)]
struct EnvArgs {
    /// Task name (see `genflow envs list`).
    #[arg(long)]
    task: Option<String>,
    /// Robot: sphere, ur5 or sawyer.
    #[arg(long, value_enum)]
    robot: Option<RobotKind>,
    /// Seed of the reset distribution and of the policy.
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(Subcommand)]
enum EnvsCommand {
    /// Table of task, robot, domain and description.
    List,
    /// Success rate, episode length and speed of a policy.
    Check {
        #[command(flatten)]
        env: EnvArgs,
        #[arg(long)]
        episodes: Option<usize>,
        #[arg(long, value_enum, default_value = "expert")]
        policy: Policy,
    },
    /// Load an MJCF file and summarise it.
    Inspect {
        /// The MJCF file.
        mjcf: PathBuf,
    },
    /// Replay an action sequence and dump every step's state.
    Rollout {
        #[command(flatten)]
        env: EnvArgs,
        /// Explicit initial condition (YAML: positions: {name: [x, y, z]}), instead of --seed.
        #[arg(long, conflicts_with = "seed")]
        init: Option<PathBuf>,
        /// Actions, a .npy array of shape [T, action_dim].
        #[arg(long)]
        actions: PathBuf,
        /// Output .npz with robot state, object poses and success per step.
        #[arg(long)]
        dump: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Physics steps/s, env steps/s, render frames/s at 128 and 480 px.
    Sim {
        #[command(flatten)]
        env: EnvArgs,
        /// Seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

struct Resolved {
    task: String,
    robot: RobotKind,
    seed: u64,
}

fn resolve(cfg: &Config, env: &EnvArgs) -> Resolved {
    Resolved {
        task: env.task.clone().unwrap_or_else(|| cfg.envs.task.clone()),
        robot: env.robot.unwrap_or(cfg.envs.robot),
        seed: env.seed.unwrap_or(cfg.seed),
    }
}

fn noise(cfg: &Config) -> ExpertNoise {
    ExpertNoise { std: cfg.envs.expert_noise_std, offset: cfg.envs.expert_noise_offset }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Envs { command, common } => {
            let cfg = Config::load(common.config.as_deref())?;
            match command {
                EnvsCommand::List => commands::envs::list(common.json),
                EnvsCommand::Inspect { mjcf } => commands::envs::inspect(&mjcf, common.json),
                EnvsCommand::Check { env, episodes, policy } => {
                    let r = resolve(&cfg, &env);
                    let n = episodes.unwrap_or(cfg.envs.episodes);
                    commands::envs::check(&r.task, r.robot, n, r.seed, policy, noise(&cfg), common.json).map(|_| ())
                }
                EnvsCommand::Rollout { env, init, actions, dump } => {
                    let r = resolve(&cfg, &env);
                    let start = match &init {
                        Some(p) => commands::envs::Start::InitFile(p),
                        None => commands::envs::Start::Seed(r.seed),
                    };
                    commands::envs::rollout(&r.task, r.robot, start, &actions, &dump, common.json)
                }
            }
        }
        Command::Render { env, out, size, common } => {
            let cfg = Config::load(common.config.as_deref())?;
            let r = resolve(&cfg, &env);
            commands::render::render(&r.task, r.robot, r.seed, size.unwrap_or(cfg.envs.size), noise(&cfg), &out, common.json)
        }
        Command::Bench { command, common } => {
            let cfg = Config::load(common.config.as_deref())?;
            match command {
                BenchCommand::Sim { env, seconds } => {
                    let r = resolve(&cfg, &env);
                    commands::bench::sim(&r.task, r.robot, seconds, common.json).map(|_| ())
                }
            }
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter(
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
    ).init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
