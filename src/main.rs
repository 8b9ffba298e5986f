//! The `genflow` command line: parse, load the config, call the library.

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use genflow::commands::{self, envs::ActingPolicy};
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
    /// Override one config key, e.g. `--set rl.frames=20000` or
    /// `--set collect.robots=[sphere,ur5]` (repeatable; applied to the
    /// config file in order, before the command's own flags).
    #[arg(long = "set", global = true, value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl Common {
    /// The config file (or the embedded quickstart one) with the `--set` overrides.
    fn load(&self) -> Result<Config> {
        Config::load_with(self.config.as_deref(), &self.sets)
    }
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
    /// Roll out scripted experts and write an object-flow dataset.
    Collect {
        /// Tasks, comma-separated, or "all" (default from the config).
        #[arg(long, value_delimiter = ',')]
        tasks: Option<Vec<String>>,
        /// Robots, comma-separated (default: every robot each task has).
        #[arg(long, value_delimiter = ',', value_enum)]
        robots: Option<Vec<RobotKind>>,
        /// Rollouts per task and robot.
        #[arg(long)]
        episodes_per_task: Option<usize>,
        /// Image size (square), pixels.
        #[arg(long)]
        size: Option<usize>,
        #[arg(long)]
        workers: Option<usize>,
        /// Output folder (resumes when it holds an unfinished run of the same command).
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        seed: Option<u64>,
        /// Keep only successful episodes (default) or all of them.
        #[arg(long, value_enum)]
        keep: Option<genflow::collect::Keep>,
        #[arg(long, value_enum)]
        tracker: Option<genflow::tracker::TrackerKind>,
        /// Checkpoint of a learned tracker (with --tracker learned).
        #[arg(long)]
        tracker_checkpoint: Option<PathBuf>,
        /// Who acts: the scripted expert, or a trained policy (with --policy-checkpoint).
        #[arg(long, value_enum)]
        policy: Option<genflow::collect::CollectPolicy>,
        /// A train-rl run (with --policy checkpoint).
        #[arg(long)]
        policy_checkpoint: Option<PathBuf>,
        /// Collect only part I of N of the plan (0 <= I < N), e.g. one task of
        /// a job array; `genflow data merge` joins the N folders.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
        #[command(flatten)]
        common: Common,
    },
    /// Work on datasets.
    Data {
        #[command(subcommand)]
        command: DataCommand,
        #[command(flatten)]
        common: Common,
    },
    /// Train the flow model (autoencoder, then UNet with motion modules and LoRA).
    TrainFlow {
        /// Dataset written by `collect`.
        #[arg(long)]
        dataset: PathBuf,
        /// Run folder (resumes when it holds an unfinished run).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "all")]
        stage: genflow::diffusion::Stage,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[arg(long)]
        seed: Option<u64>,
        #[command(flatten)]
        common: Common,
    },
    /// Generate a flow with a trained flow model.
    Generate {
        /// A train-flow run folder.
        #[arg(long)]
        checkpoint: PathBuf,
        #[command(flatten)]
        env: EnvArgs,
        /// Condition from files instead of a seeded reset: the first frame (PNG)...
        #[arg(long, requires = "text")]
        image: Option<PathBuf>,
        /// ...its text description...
        #[arg(long, requires = "image")]
        text: Option<String>,
        /// ...and the grid keypoints (.npy, [H*W, 2] pixels; default: a grid over the whole image).
        #[arg(long, requires = "image")]
        keypoints: Option<PathBuf>,
        /// Output .npz (a .png and a .gif of the tracks go beside it).
        #[arg(long, default_value = "flow.npz")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// Train a DrQ-v2 policy with the flow-shaped (or another) reward.
    TrainRl {
        #[command(flatten)]
        rl: RlArgs,
        /// Run folder (resumes when it holds an unfinished run of the same config).
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        seed: Option<u64>,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// Train the CoTracker-style point tracker on a dataset's videos and oracle tracks.
    TrainTracker {
        /// Dataset written by `collect` (with frames and tracks stored).
        #[arg(long)]
        dataset: PathBuf,
        /// Run folder (resumes when it holds an unfinished run of the same config).
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        seed: Option<u64>,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// Track query points through a video with a trained tracker.
    Track {
        /// A train-tracker run folder.
        #[arg(long)]
        checkpoint: PathBuf,
        /// A folder of PNG frames or a GIF.
        #[arg(long)]
        video: PathBuf,
        /// CSV of `frame,x,y` rows (pixels of the video).
        #[arg(long)]
        queries: PathBuf,
        /// Output: .csv (point, frame, x, y, visible) or .gif (the tracks drawn).
        #[arg(long, default_value = "tracks.csv")]
        out: PathBuf,
        /// Causal sliding windows (each frame sees only the past).
        #[arg(long)]
        online: bool,
        /// Frames between windows (default: the model's; 1: no online lag).
        #[arg(long)]
        stride: Option<usize>,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// collect -> train-flow -> train-rl -> eval for the config's task, with a report.
    Pipeline {
        /// Folder of every artefact (default: runs/quickstart).
        #[arg(long, default_value = "runs/quickstart")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// The paper's main table from train-rl run folders: held-out success by
    /// task and reward (with the paper's figures), the noise study, every
    /// run's frames and time, and one PNG of the training evaluations.
    Report {
        /// A folder with train-rl runs below it (pipeline runs included).
        #[arg(long)]
        runs: PathBuf,
        /// Where `results.md` and `success_curves.png` go (default: the --runs folder).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Evaluate a trained policy (`eval --checkpoint runs/NAME`), a flow model (`eval flow`) or a tracker (`eval tracker`).
    #[command(args_conflicts_with_subcommands = true)]
    Eval {
        #[command(subcommand)]
        command: Option<EvalCommand>,
        /// A train-rl run folder.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Noise on the generated flow: gauss=G,drift=D (multipliers of the base deviation).
        #[arg(long, conflicts_with = "sweep")]
        noise: Option<String>,
        /// `--sweep noise`: no noise and the paper's four settings.
        #[arg(long, value_parser = ["noise"])]
        sweep: Option<String>,
        /// Which starts: `held-out` (reset seeds from 1,000,000) or `training`
        /// (the run's own training starts, to see how much it overfits them).
        #[arg(long, value_enum, default_value = "held-out")]
        starts: genflow::rl::EvalStarts,
        /// Also write every decision of every episode (the action and its
        /// reward terms, the tool, the gripper, the object's pose, the
        /// phase) to this CSV file (with `--sweep`, of the first setting).
        #[arg(long)]
        trace: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
        #[command(flatten)]
        common: Common,
    },
    /// Render one expert episode as a GIF, or a dataset episode's flow.
    Render {
        #[command(flatten)]
        env: EnvArgs,
        /// Draw episode K of this dataset instead of running an expert.
        #[arg(long)]
        dataset: Option<PathBuf>,
        #[arg(long, requires = "dataset")]
        episode: Option<usize>,
        /// Output GIF (or, with --dataset, a .png of the tracks or a .gif of the frames).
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

/// Overrides of the config's `rl` section.
#[derive(Args, Clone)]
struct RlArgs {
    #[arg(long)]
    task: Option<String>,
    #[arg(long, value_enum)]
    robot: Option<RobotKind>,
    #[arg(long, value_enum)]
    reward: Option<genflow::rl::RewardKind>,
    #[arg(long, value_enum)]
    obs: Option<genflow::rl::ObsKind>,
    /// Environment steps of training.
    #[arg(long)]
    frames: Option<usize>,
    /// Keypoints tracked and observed: 32, 64 or 128.
    #[arg(long)]
    keypoints: Option<usize>,
    /// The flow model (a train-flow run folder).
    #[arg(long)]
    flow_checkpoint: Option<PathBuf>,
    /// Where each episode's target flow comes from: the flow model, or the
    /// scripted expert's own rollout from the same start (an upper bound).
    #[arg(long, value_enum)]
    flow_source: Option<genflow::rl::FlowSource>,
    /// Which tracker follows the keypoints: oracle or learned.
    #[arg(long, value_enum)]
    tracker: Option<genflow::tracker::TrackerKind>,
    /// A train-tracker run folder (with --tracker learned).
    #[arg(long)]
    tracker_checkpoint: Option<PathBuf>,
}

impl RlArgs {
    fn overrides(&self) -> commands::rl::RlOverrides {
        commands::rl::RlOverrides {
            task: self.task.clone(),
            robot: self.robot,
            reward: self.reward,
            obs: self.obs,
            frames: self.frames,
            keypoints: self.keypoints,
            flow_checkpoint: self.flow_checkpoint.clone(),
            flow_source: self.flow_source,
            tracker: self.tracker,
            tracker_checkpoint: self.tracker_checkpoint.clone(),
        }
    }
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
        policy: ActingPolicy,
        /// Gaussian noise added to every action, std in units of the action bound (0.3 = 30% of it).
        #[arg(long, default_value_t = 0.0)]
        action_noise: f64,
        /// Which action dimensions get the noise: those train-rl's action space drives
        /// (position: translation and gripper, train-rl's default; full: every dimension).
        #[arg(long, value_enum, default_value = "position")]
        noise_dims: genflow::rl::ActionSpace,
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
enum EvalCommand {
    /// TAP-Vid metrics of a trained tracker on held-out episodes (or another dataset), beside zero motion.
    Tracker {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        dataset: PathBuf,
        /// Track every k-th frame (RL tracks every action-repeat).
        #[arg(long, default_value_t = 1)]
        frame_step: usize,
        /// Causal sliding windows, reading each frame's estimate when it arrives.
        #[arg(long)]
        online: bool,
        /// Frames between windows (default: the model's; 1: no online lag).
        #[arg(long)]
        stride: Option<usize>,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
    },
    /// Generated versus true flows on the run's held-out episodes, with each
    /// condition left out in turn, beside the floors.
    Flow {
        #[arg(long)]
        checkpoint: PathBuf,
        #[arg(long)]
        dataset: PathBuf,
        /// Sampling seed of the first held-out episode (the j-th uses seed + j).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Flows drawn and averaged per generated flow (default: the run's flow.model.samples).
        #[arg(long)]
        samples: Option<usize>,
        /// Classifier-free guidance scale (default: the run's flow.model.guidance; 1: no guidance).
        #[arg(long)]
        guidance: Option<f32>,
        /// DDIM steps (default: the run's flow.model.ddim_steps; train-rl's flows use rl.ddim_steps).
        #[arg(long)]
        ddim_steps: Option<usize>,
        /// Skip the rows with a condition left out (each costs as much as the model's row).
        #[arg(long)]
        no_ablations: bool,
        #[arg(long, value_enum, default_value = "flex")]
        device: genflow::nn::ComputeDevice,
    },
}

#[derive(Subcommand)]
enum DataCommand {
    /// Join the folders of `collect --shard I/N` runs into one dataset, the
    /// same as an unsharded collect.
    Merge {
        /// The shard folders (all N of them).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// The merged dataset (a new folder).
        #[arg(long)]
        out: PathBuf,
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
    /// Training steps/s per stage and seconds per generated flow.
    Flow {
        /// Steps timed per stage.
        #[arg(long, default_value_t = 3)]
        steps: usize,
        /// Also time the paper-sized model (slow on a CPU).
        #[arg(long)]
        paper: bool,
        /// Time only these parts (repeatable; default: all), e.g. to profile one.
        #[arg(long, value_enum)]
        stage: Vec<genflow::bench::flow::FlowBenchStage>,
    },
    /// DrQ-v2 updates/s at the quickstart and paper sizes, env steps/s with the reward.
    Rl {
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// The flow model for the env-steps measurement (default: the config's rl.flow_checkpoint).
        #[arg(long)]
        flow_checkpoint: Option<PathBuf>,
    },
    /// Tracker frames/s online and offline at 128 and 256 px for 128 points, and a training step part by part.
    Tracker {
        /// Frames per measurement.
        #[arg(long, default_value_t = 32)]
        frames: usize,
        /// Time the paper-sized tracker instead of the config's.
        #[arg(long)]
        paper: bool,
        /// Training steps timed part by part (on a synthetic clip source at 128 px).
        #[arg(long, default_value_t = 10)]
        train_steps: usize,
    },
    /// Episodes/s and frames/s of `collect` with 1 and 2 workers.
    Collect {
        /// Rollouts per (task, robot) of the config's collect section.
        #[arg(long, default_value_t = 4)]
        episodes: usize,
        /// Image sizes to measure.
        #[arg(long, value_delimiter = ',', default_value = "128,480")]
        sizes: Vec<usize>,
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
            let cfg = common.load()?;
            match command {
                EnvsCommand::List => commands::envs::list(common.json),
                EnvsCommand::Inspect { mjcf } => commands::envs::inspect(&mjcf, common.json),
                EnvsCommand::Check { env, episodes, policy, action_noise, noise_dims } => {
                    let r = resolve(&cfg, &env);
                    let n = episodes.unwrap_or(cfg.envs.episodes);
                    commands::envs::check(&r.task, r.robot, n, r.seed, policy, noise(&cfg), action_noise, noise_dims, common.json).map(|_| ())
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
        Command::Collect { tasks, robots, episodes_per_task, size, workers, out, seed, keep, tracker, tracker_checkpoint, policy, policy_checkpoint, shard, common } => {
            let shard = shard.as_deref().map(genflow::collect::Shard::parse).transpose()?.unwrap_or(genflow::collect::Shard::ALL);
            let mut cfg = common.load()?;
            let c = &mut cfg.collect;
            if let Some(t) = tasks {
                c.tasks = t;
            }
            if let Some(r) = robots {
                c.robots = r;
            }
            if let Some(n) = episodes_per_task {
                c.episodes_per_task = n;
            }
            if let Some(s) = size {
                c.size = s;
            }
            if let Some(w) = workers {
                if w == 0 {
                    anyhow::bail!("--workers: expected at least 1 worker, got 0");
                }
                c.workers = w;
            }
            if let Some(k) = keep {
                c.keep = k;
            }
            if let Some(t) = tracker {
                c.tracker = t;
            }
            if tracker_checkpoint.is_some() && c.tracker != genflow::tracker::TrackerKind::Learned {
                anyhow::bail!("--tracker-checkpoint goes with --tracker learned");
            }
            if tracker_checkpoint.is_some() {
                c.tracker_checkpoint = tracker_checkpoint;
            }
            if let Some(p) = policy {
                c.policy = p;
            }
            if policy_checkpoint.is_some() && c.policy != genflow::collect::CollectPolicy::Checkpoint {
                anyhow::bail!("--policy-checkpoint goes with --policy checkpoint");
            }
            if policy_checkpoint.is_some() {
                c.policy_checkpoint = policy_checkpoint;
            }
            cfg.validate_collect()?;
            commands::collect::run(&cfg.collect, seed.unwrap_or(cfg.seed), noise(&cfg), &out, shard, common.json).map(|_| ())
        }
        Command::TrainFlow { dataset, out, stage, device, seed, common } => {
            let cfg = common.load()?;
            let rows = genflow::diffusion::train(&cfg.flow, &dataset, &out, stage, device, seed.unwrap_or(cfg.seed), commands::report_for(common.json))?;
            commands::train::summarise(&rows, &out, common.json)
        }
        Command::Generate { checkpoint, env, image, text, keypoints, out, device, common } => {
            let cfg = common.load()?;
            let r = resolve(&cfg, &env);
            let source = match (&image, &text) {
                (Some(image), Some(text)) => commands::flow::Source::Files { image, text, keypoints: keypoints.as_deref() },
                _ => commands::flow::Source::Reset { task: &r.task, robot: r.robot, seed: r.seed },
            };
            commands::flow::generate(&checkpoint, source, r.seed, &out, device, common.json)
        }
        Command::TrainTracker { dataset, out, seed, device, common } => {
            let cfg = common.load()?;
            commands::tracker::train_tracker(&cfg.tracker, &dataset, &out, device, seed.unwrap_or(cfg.seed), common.json)
        }
        Command::Track { checkpoint, video, queries, out, online, stride, device, common } => {
            commands::tracker::track(&checkpoint, &video, &queries, &out, online, stride, device, common.json)
        }
        Command::Eval { command: Some(EvalCommand::Tracker { checkpoint, dataset, frame_step, online, stride, device }), common, .. } => {
            commands::tracker::eval_tracker(&checkpoint, &dataset, frame_step, online, stride, device, common.json)
        }
        Command::Eval { command: Some(EvalCommand::Flow { checkpoint, dataset, seed, samples, guidance, ddim_steps, no_ablations, device }), common, .. } => {
            let opts = genflow::diffusion::EvalOptions { ablations: !no_ablations, samples, guidance, ddim_steps };
            commands::flow::eval(&checkpoint, &dataset, seed, opts, device, common.json).map(|_| ())
        }
        Command::Eval { command: None, checkpoint, episodes, noise, sweep, starts, trace, device, common } => {
            let Some(checkpoint) = checkpoint else { anyhow::bail!("eval: give --checkpoint runs/NAME (a train-rl run), or use `eval flow` / `eval tracker`") };
            let noise = noise.as_deref().map(commands::rl::parse_noise).transpose()?;
            commands::rl::eval_policy(&checkpoint, episodes, noise, sweep.is_some(), starts, trace.as_deref(), device, common.json).map(|_| ())
        }
        Command::TrainRl { rl, out, seed, device, common } => {
            let cfg = common.load()?;
            let mut r = cfg.rl.clone();
            rl.overrides().apply(&mut r)?;
            commands::rl::train_rl(&r, seed.unwrap_or(cfg.seed), &out, device, common.json).map(|_| ())
        }
        Command::Report { runs, out, common } => commands::rl::report(&runs, out.as_deref().unwrap_or(&runs), common.json),
        Command::Pipeline { out, device, common } => {
            let cfg = common.load()?;
            commands::pipeline::run(&cfg, common.config.as_deref(), &out, device, common.json)
        }
        Command::Render { dataset: Some(dataset), episode, out, common, .. } => {
            commands::render::dataset_episode(&dataset, episode.unwrap_or(0), &out, common.json)
        }
        Command::Render { env, out, size, common, .. } => {
            let cfg = common.load()?;
            let r = resolve(&cfg, &env);
            commands::render::render(&r.task, r.robot, r.seed, size.unwrap_or(cfg.envs.size), noise(&cfg), &out, common.json)
        }
        Command::Data { command, common } => match command {
            DataCommand::Merge { shards, out } => commands::collect::merge(&shards, &out, common.json).map(|_| ()),
        },
        Command::Bench { command, common } => {
            let cfg = common.load()?;
            match command {
                BenchCommand::Sim { env, seconds } => {
                    let r = resolve(&cfg, &env);
                    commands::bench::sim(&r.task, r.robot, seconds, cfg.collect.render, common.json).map(|_| ())
                }
                BenchCommand::Flow { steps, paper, stage } => {
                    let label = if common.config.is_some() || !common.sets.is_empty() { "config" } else { "quickstart" };
                    commands::bench::flow(&cfg, label, steps, paper, &stage, common.json).map(|_| ())
                }
                BenchCommand::Rl { seconds, flow_checkpoint } => {
                    let mut r = cfg.rl.clone();
                    if flow_checkpoint.is_some() {
                        r.flow_checkpoint = flow_checkpoint;
                    }
                    commands::rl::bench_rl(&r, &Config::paper().rl, seconds, genflow::nn::ComputeDevice::Flex, common.json)
                }
                BenchCommand::Tracker { frames, paper, train_steps } => {
                    let t = if paper { Config::paper().tracker } else { cfg.tracker.clone() };
                    commands::tracker::bench(&t, frames, train_steps, common.json)
                }
                BenchCommand::Collect { episodes, sizes } => commands::bench::collect(&cfg, episodes, &sizes, common.json).map(|_| ()),
            }
        }
    }
}

/// glibc hands freed blocks above its mmap threshold and the heap's free
/// top back to the kernel; a training step that frees and reallocates its
/// activations then faults every page in again, zeroed (page faults and
/// memset were 10% of a flow-model step in perf). Serving every block from
/// the heap and never trimming it keeps freed memory for the next step, at
/// the cost of holding the peak one step reaches (about 120 MB for the
/// flow model's; measured with and without: the same within 5%).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: mallopt only changes allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}

fn main() -> ExitCode {
    keep_freed_memory();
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
