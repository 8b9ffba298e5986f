//! `train-rl`, `eval` and `pipeline` on real MuJoCo with tiny configs:
//! the phase reward on an expert rollout, a whole pipeline, resuming after
//! a kill, same seed same result, and clear errors for bad input.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::rc::Rc;
use std::sync::OnceLock;

mod common;
use common::{fails, genflow, ok, scratch, tensors};

use genflow::config::Config;
use genflow::diffusion::FlowGenerator;
use genflow::nn::{device, ComputeDevice};
use genflow::rl::{ActionSpace, DemoCurriculum, FlowClock, FlowEnv, FlowSource, Obs, ObsKind, RewardKind, RlConfig};
use genflow::robots::RobotKind;
use genflow::tasks::ExpertNoise;




/// The quickstart config shrunk to seconds: 64 px, an 8 x 8 grid, 4 flow
/// frames, a tiny flow model and a tiny DrQ-v2 on the sphere.
fn tiny() -> Config {
    let mut c = Config::quickstart();
    c.collect.episodes_per_task = 4;
    c.collect.robots = vec![RobotKind::Sphere];
    c.collect.size = 64;
    c.collect.t = 4;
    c.collect.grid_h = 8;
    c.collect.grid_w = 8;
    let f = &mut c.flow;
    f.model.autoencoder.levels = 2;
    f.model.unet.channels = 16;
    f.model.conditioning.dim = 16;
    f.model.conditioning.keypoint_stride = 2;
    f.model.ddim_steps = 2;
    f.holdout_every = 4;
    f.val_every = 2;
    f.checkpoint_every = 2;
    for s in [&mut f.vae, &mut f.decoder, &mut f.spatial, &mut f.motion, &mut f.joint] {
        s.steps = 2;
        s.batch = 2;
    }
    let r = &mut c.rl;
    r.robot = RobotKind::Sphere;
    r.frames = 160;
    r.action_repeat = 2;
    r.episode_steps = 40;
    r.seed_frames = 60;
    r.exploration_steps = 10;
    r.batch = 16;
    r.hidden_dim = 32;
    r.feature_dim = 16;
    r.eval_every = 80;
    r.eval_episodes = 1;
    r.checkpoint_every = 40;
    r.train_starts = 2;
    r.ddim_steps = 2;
    r.replay_capacity = 10_000;
    // No expert episodes in the replay (the quickstart's 50); the tests that need them set their own.
    r.demo_episodes = 0;
    c.pipeline.eval_episodes = 2;
    c
}

/// YAML is a superset of JSON, so a config is written as JSON.
fn write_config(dir: &Path, c: &Config) -> PathBuf {
    let p = dir.join("config.yaml");
    std::fs::write(&p, serde_json::to_string_pretty(c).unwrap()).unwrap();
    p
}

/// A tiny trained flow model, made once for the tests that need one.
fn flow_model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let dir = scratch("flow");
        let cfg = write_config(&dir, &tiny());
        let (c, d, run) = (cfg.to_str().unwrap(), dir.join("data"), dir.join("flow"));
        ok(&["collect", "--config", c, "--out", d.to_str().unwrap()]);
        ok(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap(), "--stage", "joint"]);
        run
    })
}

/// pick-n-place with the task-dense reward (no flow model), the full action
/// and no action repeat, for the scripted expert to drive the RL env.
fn task_dense_config(robot: RobotKind) -> RlConfig {
    let mut c = tiny().rl;
    c.robot = robot;
    c.reward = RewardKind::TaskDense;
    c.obs = ObsKind::State;
    c.action_space = ActionSpace::Full;
    c.action_repeat = 1;
    c.episode_steps = 100;
    c
}

#[test]
fn the_phase_reward_follows_an_expert_through_its_phases() {
    // task-dense needs no flow model; the expert's actions drive the RL env.
    let mut c = task_dense_config(RobotKind::Ur5);
    let mut env = FlowEnv::new(&c, None).unwrap();
    env.reset(3, 0).unwrap();
    let mut expert = env.env.expert(ExpertNoise::default(), 3);
    let (mut reach, mut grasp, mut success, mut first_success_step) = (Vec::new(), 0, 0, None);
    for step in 0..100 {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        let out = env.step(&a).unwrap();
        let t = out.terms;
        assert!((t.total - (t.reach + t.subgoal + t.flow + t.success)).abs() < 1e-12);
        assert_eq!(t.flow, 0.0, "task-dense has no flow term");
        if t.reach > 0.0 {
            reach.push(t.reach);
        }
        if t.subgoal > 0.0 {
            assert_eq!(t.subgoal, 0.25, "alpha while the mug is grasped");
            grasp += 1;
        }
        if out.success {
            assert_eq!(t.total, c.reward_params.success, "the success reward of the config");
            success += 1;
            first_success_step.get_or_insert(step);
        }
        if out.done {
            break;
        }
    }
    assert!(grasp >= 5, "the expert holds the mug for {grasp} steps");
    assert!(success >= 1, "the expert succeeds and the success reward is paid");
    // Approaching, the reaching term grows toward alpha.
    assert!(reach.iter().all(|&r| r > 0.0 && r <= 0.25));
    assert!(reach[reach.len() / 2] > reach[0], "reaching reward rises as the gripper nears the mug");
    // Sparse pays nothing before success.
    c.reward = RewardKind::Sparse;
    let mut env = FlowEnv::new(&c, None).unwrap();
    env.reset(3, 0).unwrap();
    let mut expert = env.env.expert(ExpertNoise::default(), 3);
    for step in 0..first_success_step.unwrap() {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        assert_eq!(env.step(&a).unwrap().terms.total, 0.0, "sparse reward at step {step}");
    }
}

#[test]
fn a_height_target_moves_the_tool_to_the_named_height_and_holds_it() {
    // rl.height_target: the policy's third number names a tool height; a
    // decision moves the tool toward it at the robot's speed, then holds.
    let mut c = task_dense_config(RobotKind::Ur5);
    c.action_space = ActionSpace::Position;
    c.action_repeat = 3;
    c.height_target = Some([0.05, 0.20]);
    let mut env = FlowEnv::new(&c, None).unwrap();
    env.reset(3, 0).unwrap();
    let tool = |env: &FlowEnv| -> [f64; 3] { env.env.robot().ee_pose(env.env.world()).position.into() };
    let start = tool(&env);
    // 0.5 names 0.05 + 0.75 * 0.15 = 0.1625 m.
    for (a, height) in [(0.5f32, 0.1625), (-1.0, 0.05), (1.0, 0.20), (1.0, 0.20)] {
        let mut reached = false;
        for _ in 0..4 {
            env.step(&[0.0, 0.0, a, -1.0]).unwrap();
            reached |= (tool(&env)[2] - height).abs() < 0.005;
        }
        let now = tool(&env);
        assert!(reached && (now[2] - height).abs() < 0.005, "a = {a}: the tool at z = {:.4}, the named height {height}", now[2]);
        assert!((now[0] - start[0]).hypot(now[1] - start[1]) < 0.01, "no horizontal drift: {now:?} from {start:?}");
    }
    // Without it, the same number is a displacement: -1 keeps going down.
    c.height_target = None;
    let mut env = FlowEnv::new(&c, None).unwrap();
    env.reset(3, 0).unwrap();
    let z0 = tool(&env)[2];
    env.step(&[0.0, 0.0, -1.0, -1.0]).unwrap();
    assert!(z0 - tool(&env)[2] > 0.05, "a displacement of -1 for 3 steps moves the tool down about 9 cm");
}

#[test]
fn the_experts_decisions_replay_as_policy_actions() {
    // rl.demo_episodes: the expert acts at every step of a decision and the
    // decision is stored as one policy action (its mean translation, its
    // last gripper command). Played back through the policy's own path,
    // those actions must do what the expert did: complete the task.
    let mut c = task_dense_config(RobotKind::Ur5);
    c.action_space = ActionSpace::Position;
    c.action_repeat = 3;
    c.episode_steps = 99;
    let mut env = FlowEnv::new(&c, None).unwrap();
    let (mut labels, mut rewards, mut expert_success) = (Vec::new(), Vec::new(), false);
    env.reset(3, 0).unwrap();
    let mut expert = env.expert(3);
    loop {
        let (a, out) = env.expert_decision(expert.as_mut()).unwrap();
        assert_eq!(a.len(), 4);
        assert!(a[..3].iter().all(|v| (-1.0..=1.0).contains(v)) && a[3].abs() == 1.0, "{a:?}");
        expert_success |= out.success;
        labels.push(a);
        rewards.push(out.terms.total);
        if out.done {
            break;
        }
    }
    assert!(expert_success, "the expert completes pick-n-place from start 3");
    assert_eq!(labels.len(), 33, "99 environment steps in decisions of 3");
    assert!(labels.iter().any(|a| a[3] > 0.0) && labels.iter().any(|a| a[3] < 0.0), "the gripper opens and closes");
    env.reset(3, 0).unwrap();
    let mut replayed_success = false;
    let mut replayed_return = 0.0;
    for a in &labels {
        let out = env.step(a).unwrap();
        replayed_success |= out.success;
        replayed_return += out.terms.total;
    }
    let expert_return: f64 = rewards.iter().sum();
    assert!(replayed_success, "the stored actions complete the task too");
    assert!(replayed_return > 0.8 * expert_return, "the stored actions earn about the expert's return: {replayed_return:.1} of {expert_return:.1}");
}

/// The decision at which the scripted expert first completes pick-n-place
/// on the sphere (task-dense, no flow), and whether the mug was out of the
/// hand then.
fn first_success(require_release: bool) -> (usize, bool) {
    let mut c = task_dense_config(RobotKind::Sphere);
    c.require_release = require_release;
    let mut env = FlowEnv::new(&c, None).unwrap();
    env.reset(3, 0).unwrap();
    let mut expert = env.env.expert(ExpertNoise::NONE, 3);
    for step in 0..100 {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        let out = env.step(&a).unwrap();
        if out.success {
            assert_eq!(out.terms.success, c.reward_params.success, "the success term is paid at step {step}");
            assert!(env.phase().success);
            return (step, env.env.released());
        }
        assert!(!env.phase().success && out.terms.success == 0.0);
    }
    panic!("the expert never completed the task (require_release {require_release})");
}

#[test]
fn the_mug_set_down_on_the_plate_completes_the_task_and_the_release_is_optional() {
    // The task's own test (TASKS.md's, Im2Flow2Act's) looks at the mug: set
    // down on the plate, still in the hand, it is complete.
    let (held, released) = first_success(false);
    assert!(!released, "complete at step {held} with the mug still held");
    // rl.require_release waits for the expert to let go, a few steps later.
    let (let_go, released) = first_success(true);
    assert!(released && let_go > held, "complete at step {let_go} (held: {held}), released {released}");
}

#[test]
fn pipeline_runs_end_to_end_and_writes_a_report() {
    let dir = scratch("pipeline");
    let cfg = write_config(&dir, &tiny());
    let out = dir.join("run");
    let stdout = ok(&["pipeline", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(stdout.contains("pipeline done"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("Success rate:") && report.contains("over 2 evaluation episodes"), "{report}");
    assert!(report.contains("How the episodes ended: ") && report.contains("complete at the end"), "{report}");
    // The report says plainly what the config changed from the paper's method.
    let mut c = tiny();
    c.rl.demo_episodes = 3;
    let departures = c.rl.departures();
    assert!(departures.len() == 1 && departures[0].contains("rl.demo_episodes: 3"), "{departures:?}");
    match [tiny().flow.model.departures(), tiny().rl.departures()].concat().as_slice() {
        [] => assert!(report.contains("no option away from its method"), "{report}"),
        some => assert!(report.contains("Departures from the paper") && some.iter().all(|d| report.contains(d.as_str())), "{report}"),
    }
    for f in ["dataset/manifest.json", "flow-model/denoiser.safetensors", "rl/actor.safetensors", "rl/replay.npz", "rl/success.png", "rl/rewards.png", "rl/eval.gif", "rl/train.csv", "rl/eval.csv"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Every reward term of the genflow reward is logged per episode.
    let csv = std::fs::read_to_string(out.join("rl/train.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for k in ["episode_return", "reach", "subgoal", "flow", "success_reward", "frame"] {
        assert!(header.split(',').any(|h| h == k), "{k} not in {header}");
    }
    assert!(csv.lines().count() >= 4);
    // The trained policy can act in `collect` in place of the expert.
    let pol = dir.join("policy-data");
    let c = cfg.to_str().unwrap();
    ok(&["collect", "--config", c, "--episodes-per-task", "1", "--policy", "checkpoint", "--policy-checkpoint", out.join("rl").to_str().unwrap(), "--keep", "all", "--out", pol.to_str().unwrap()]);
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(pol.join("manifest.json")).unwrap()).unwrap();
    let counts = &manifest["counts"]["pick-n-place/sphere"];
    assert_eq!(counts[0].as_u64().unwrap() + counts[1].as_u64().unwrap(), 1, "one episode, kept or dropped: {counts}");
    // (A policy this small rarely moves the object, so the moving filter may drop it.)
    let record = std::fs::read_to_string(pol.join("episodes/pick-n-place_sphere_00000.json")).unwrap();
    assert!(record.contains("\"length\": 40"), "the policy's episodes run to rl.episode_steps: {record}");
    let err = genflow(&["collect", "--config", c, "--tasks", "opening", "--policy", "checkpoint", "--policy-checkpoint", out.join("rl").to_str().unwrap(), "--out", dir.join("x").to_str().unwrap()]);
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("trained on pick-n-place"));
}

fn train_args<'a>(cfg: &'a str, flow: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["train-rl", "--config", cfg, "--flow-checkpoint", flow, "--out", out]
}

/// train.csv without the throughput column (the only thing that may differ).
fn rows_without_speed(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let skip = header.iter().position(|&h| h == "frames_per_s").unwrap();
    text.lines().map(|l| l.split(',').enumerate().filter(|(i, _)| *i != skip).map(|(_, v)| v).collect::<Vec<_>>().join(",")).collect()
}

/// Two runs of `cfg` from scratch (into `dir/a` and `dir/b`) give the same
/// episodes; returns the first run's folder.
fn trains_the_same_twice(cfg: &str, flow: &str, dir: &Path) -> PathBuf {
    let (a, b) = (dir.join("a"), dir.join("b"));
    ok(&train_args(cfg, flow, a.to_str().unwrap()));
    ok(&train_args(cfg, flow, b.to_str().unwrap()));
    assert_eq!(rows_without_speed(&a.join("train.csv")), rows_without_speed(&b.join("train.csv")));
    same_checkpoint(&a, &b);
    a
}

/// Every checkpoint file that two runs of one config write (networks,
/// Adam's moments, replay, evaluations, the best policy) has the same bytes.
fn same_checkpoint(a: &Path, b: &Path) {
    for f in CHECKPOINT_FILES {
        let (x, y) = (a.join(f), b.join(f));
        if !x.exists() && !y.exists() {
            continue;
        }
        let (x, y) = (std::fs::read(&x).unwrap_or_else(|e| panic!("{}: {e}", x.display())), std::fs::read(&y).unwrap_or_else(|e| panic!("{}: {e}", y.display())));
        assert!(x == y, "{f} differs between {} and {}", a.display(), b.display());
    }
}

const CHECKPOINT_FILES: [&str; 9] = [
    "actor.safetensors",
    "critic.safetensors",
    "critic_target.safetensors",
    // Adam's moments of the CPU's dense learner (burn's learner writes *_optim.bpk).
    "optim.safetensors",
    "replay.npz",
    "eval.csv",
    "best/best.json",
    "best/actor.safetensors",
    "obs_norm.json",
];

#[test]
fn train_rl_is_deterministic_and_resumes_after_a_kill() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("resume");
    let mut c = tiny();
    c.rl.frames = 400;
    let cfg = write_config(&dir, &c);
    let cfg = cfg.to_str().unwrap();
    trains_the_same_twice(cfg, &flow, &dir);
    // A run killed after its first checkpoint goes on from there.
    let k = dir.join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_genflow")).args(train_args(cfg, &flow, k.to_str().unwrap())).stderr(std::process::Stdio::null()).spawn().unwrap();
    let t0 = std::time::Instant::now();
    // Past the seed frames, so that Adam's moments are part of what resumes.
    let frames_in = |p: &Path| std::fs::read_to_string(p.join("state.json")).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()).and_then(|v| v["frames"].as_u64());
    while frames_in(&k).is_none_or(|f| f < 160) && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // Killed at a moment that varies from run to run: inside a later
    // checkpoint or between two, the resumed run must end the same.
    std::thread::sleep(std::time::Duration::from_millis(std::process::id() as u64 % 97));
    child.kill().unwrap();
    child.wait().unwrap();
    let state: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(k.join("state.json")).unwrap()).unwrap();
    let frames = state["frames"].as_u64().unwrap();
    if state["finished"].as_bool() == Some(true) {
        eprintln!("the run finished before it could be killed; resuming is checked on a finished run only");
    }
    let out = genflow(&train_args(cfg, &flow, k.to_str().unwrap()));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    if state["finished"].as_bool() != Some(true) {
        // (From `frames`, or a later checkpoint that the kill interrupted after its commit.)
        assert!(stderr.contains(&format!("resuming {} from frame", k.display())), "{stderr}");
        let _ = frames;
    }
    let done: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(k.join("state.json")).unwrap()).unwrap();
    assert!(done["frames"].as_u64().unwrap() >= 400 && done["finished"].as_bool() == Some(true));
    // ... and ends where the uninterrupted run ended: the same episodes,
    // evaluations, networks, moments and replay, byte for byte.
    let a = dir.join("a");
    assert_eq!(rows_without_speed(&k.join("train.csv")), rows_without_speed(&a.join("train.csv")));
    same_checkpoint(&a, &k);
    // Episodes are numbered on without gaps or repeats.
    let csv = std::fs::read_to_string(k.join("train.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let e = header.iter().position(|&h| h == "episode").unwrap();
    let episodes: Vec<usize> = csv.lines().skip(1).map(|l| l.split(',').nth(e).unwrap().parse().unwrap()).collect();
    assert_eq!(episodes, (0..episodes.len()).collect::<Vec<_>>());
    // The policy evaluates, with noise on the generated flow too.
    let ev = ok(&["eval", "--checkpoint", k.to_str().unwrap(), "--episodes", "1", "--noise", "gauss=2,drift=1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(ev.trim()).unwrap();
    assert_eq!(v["rows"][0]["gauss"].as_f64(), Some(2.0));
    assert!(k.join("eval.gif").is_file());
    // The same folder with another config is refused, and nothing in it changes.
    let before = std::fs::read(k.join("actor.safetensors")).unwrap();
    let out = genflow(&["train-rl", "--config", cfg, "--flow-checkpoint", &flow, "--out", k.to_str().unwrap(), "--frames", "999"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another config"));
    assert_eq!(before, std::fs::read(k.join("actor.safetensors")).unwrap());
}

#[test]
fn frontier_demo_resets_log_their_shares_and_repeat() {
    // rl.demo_curriculum: frontier draws each demo reset's share from the
    // episodes before it; train.csv keeps the share, and the same seed gives
    // the same episodes.
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("frontier");
    let mut c = tiny();
    c.rl.demo_resets = 1.0;
    c.rl.demo_curriculum = DemoCurriculum::Frontier;
    c.rl.flow_source = FlowSource::Expert;
    let cfg = write_config(&dir, &c);
    let a = trains_the_same_twice(cfg.to_str().unwrap(), &flow, &dir);
    let rows = rows_without_speed(&a.join("train.csv"));
    let header: Vec<&str> = rows[0].split(',').collect();
    let (share, steps) = (header.iter().position(|&h| h == "demo_share").unwrap(), header.iter().position(|&h| h == "demo_steps").unwrap());
    assert!(rows.len() > 2, "{} episodes", rows.len() - 1);
    for r in &rows[1..] {
        let v: Vec<&str> = r.split(',').collect();
        let s: f64 = v[share].parse().unwrap_or_else(|_| panic!("every episode is a demo reset: {r}"));
        assert!((0.0..1.0).contains(&s), "share {s}");
        let n: usize = v[steps].parse().unwrap();
        assert!(n < 100 && (s > 0.2) <= (n > 0), "share {s} gave {n} expert steps");
    }
}

#[test]
fn expert_episodes_in_the_replay_are_kept_and_repeat() {
    // rl.demo_episodes: the expert's episodes go into the replay before
    // training, are saved with it, and the same seed gives the same run.
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("demo-replay");
    let mut c = tiny();
    c.rl.demo_episodes = 2;
    c.rl.demo_batch = 0.25;
    let cfg = write_config(&dir, &c);
    let a = trains_the_same_twice(cfg.to_str().unwrap(), &flow, &dir);
    // An .npz is a zip archive, whose headers name each array in plain bytes.
    let npz = std::fs::read(a.join("replay.npz")).unwrap();
    for name in ["demo_steps.npy", "demo_actions.npy", "demo_obs.npy"] {
        assert!(npz.windows(name.len()).any(|w| w == name.as_bytes()), "replay.npz holds {name}");
    }
    let state: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("state.json")).unwrap()).unwrap();
    assert_eq!(state["demo_frames"].as_u64(), Some(80), "two expert episodes of 40 environment steps");
}

#[test]
fn the_best_policy_is_kept_and_eval_uses_it() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("best");
    let mut c = tiny();
    c.rl.frames = 400;
    c.rl.select = genflow::rl::PolicySelect::Best;
    let cfg = write_config(&dir, &c);
    let run = dir.join("run");
    ok(&train_args(cfg.to_str().unwrap(), &flow, run.to_str().unwrap()));
    // best.json names the evaluation with the highest success rate, then mean return, then frame.
    let text = std::fs::read_to_string(run.join("eval.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |k: &str| header.iter().position(|&h| h == k).unwrap();
    let (rate, ret, frame) = (col("success_rate"), col("mean_return"), col("frame"));
    let evals: Vec<(f64, f64, u64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[rate].parse().unwrap(), v[ret].parse().unwrap(), v[frame].parse().unwrap())
        })
        .collect();
    assert!(evals.len() >= 4, "{evals:?}");
    let top = evals.iter().cloned().fold(evals[0], |a, b| if (b.0, b.1) >= (a.0, a.1) { b } else { a });
    let best: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("best/best.json")).unwrap()).unwrap();
    assert_eq!(best["frame"].as_u64(), Some(top.2), "{best} vs {evals:?}");
    assert_eq!(best["mean_return"].as_f64(), Some(top.1));
    assert!(run.join("best/actor.safetensors").is_file() && run.join("best/critic.safetensors").is_file());
    // eval takes the best networks and says so.
    let ev = ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(ev.trim()).unwrap();
    assert_eq!(v["policy"]["select"].as_str(), Some("best"), "{v}");
    assert_eq!(v["policy"]["best"]["frame"].as_u64(), Some(top.2));
    // With `select: last` the same run is evaluated with its last networks.
    let mut cfg_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    cfg_json["rl"]["select"] = "last".into();
    std::fs::write(run.join("config.json"), serde_json::to_string_pretty(&cfg_json).unwrap()).unwrap();
    let ev = ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(ev.trim()).unwrap();
    assert_eq!(v["policy"]["select"].as_str(), Some("last"), "{v}");
    assert_eq!(v["starts"].as_str(), Some("held-out"));
    // --starts training replays the run's own training starts (a fixed set of 2 here).
    let ev = ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "2", "--starts", "training", "--json"]);
    let v: serde_json::Value = serde_json::from_str(ev.trim()).unwrap();
    assert_eq!(v["starts"].as_str(), Some("training"), "{v}");
    let err = genflow(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "3", "--starts", "training"]);
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("only 2 training starts"), "{}", String::from_utf8_lossy(&err.stderr));
    // --trace writes one row per decision (and one per reset) of every episode.
    let trace = dir.join("trace.csv");
    let traced = ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "2", "--trace", trace.to_str().unwrap(), "--json"]);
    let text = std::fs::read_to_string(&trace).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |k: &str| header.iter().position(|&h| h == k).unwrap_or_else(|| panic!("no column {k} in {header:?}"));
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let decisions = c.rl.episode_steps.div_ceil(c.rl.action_repeat);
    let mut returns = Vec::new();
    for ep in 0..2 {
        let mine: Vec<&Vec<&str>> = rows.iter().filter(|r| r[col("episode")] == ep.to_string()).collect();
        assert_eq!(mine.len(), 1 + decisions, "episode {ep}: a reset row and one per decision");
        assert!(mine[0][col("act_x")].is_empty() && !mine[1][col("act_x")].is_empty(), "no action at the reset, one after it");
        // The decisions' reward terms add up to the episode's return.
        let paid: f64 = mine[1..].iter().map(|r| ["reward_reach", "reward_subgoal", "reward_flow", "reward_success"].iter().map(|k| r[col(k)].parse::<f64>().unwrap()).sum::<f64>()).sum();
        assert!(paid > 0.0, "episode {ep}: the approach term pays something");
        returns.push(paid);
        assert_eq!(mine.last().unwrap()[col("env_step")], c.rl.episode_steps.to_string());
        for r in &mine {
            let f = |k: &str| r[col(k)].parse::<f64>().unwrap();
            let q = [f("object_qw"), f("object_qx"), f("object_qy"), f("object_qz")];
            assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-6, "a unit quaternion: {q:?}");
            assert!(f("tool_z") > 0.0 && (-1.0..=1.0).contains(&f("object_upright")) && (0.0..=1.0).contains(&f("opening")), "{r:?}");
            // Pick-n-place's goal: the plate, inside its sampling range and on the table.
            assert!((0.42..0.65).contains(&f("goal_x")) && (0.24..0.32).contains(&f("goal_y")) && (0.0..0.05).contains(&f("goal_z")), "{r:?}");
        }
    }
    let summary = ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(summary.trim()).unwrap();
    let mean = v["rows"][0]["mean_return"].as_f64().unwrap();
    assert!((mean - returns.iter().sum::<f64>() / 2.0).abs() < 1e-6 * mean.abs().max(1.0), "the trace's terms give the mean return {mean}: {returns:?}");
    // Without a trace the second episode is played on a second environment
    // (rl.overlap); with one both are played in turn: the same figures.
    let traced: serde_json::Value = serde_json::from_str(traced.trim()).unwrap();
    assert_eq!(traced["rows"], v["rows"], "the split evaluation differs from one in turn");
    // A trace into a folder that does not exist fails before the evaluation runs.
    let bad = dir.join("no-such-folder").join("trace.csv");
    let err = genflow(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1", "--trace", bad.to_str().unwrap()]);
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("--trace"), "{}", String::from_utf8_lossy(&err.stderr));
    assert!(!bad.parent().unwrap().exists());
}

/// The tiny RL env with the expert's own flow as the target, one env step per action.
fn expert_flow_env(clock: FlowClock) -> FlowEnv {
    expert_flow_env_with(|c| c.flow_clock = clock)
}

/// `expert_flow_env` with `edit` applied to its config.
fn expert_flow_env_with(edit: impl FnOnce(&mut RlConfig)) -> FlowEnv {
    let mut c = tiny().rl;
    c.flow_source = FlowSource::Expert;
    c.flow_checkpoint = Some(flow_model().to_path_buf());
    c.action_space = ActionSpace::Full;
    c.action_repeat = 1;
    c.episode_steps = 100;
    edit(&mut c);
    let generator = Rc::new(FlowGenerator::open(flow_model(), device(ComputeDevice::Flex, 0).unwrap()).unwrap());
    FlowEnv::new(&c, Some(generator)).unwrap()
}

/// Resets to start `seed` and replays the scripted expert (no noise) up to
/// its first success or the time limit; the env steps taken.
fn replay_expert(env: &mut FlowEnv, seed: u64) -> usize {
    env.reset(seed, 0).unwrap();
    let mut expert = env.env.expert(ExpertNoise::NONE, seed);
    let mut steps = 0;
    loop {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        let out = env.step(&a).unwrap();
        steps += 1;
        if out.success || out.done {
            return steps;
        }
    }
}

#[test]
fn the_expert_flow_source_is_the_experts_own_rollout() {
    // The target flow of `--flow-source expert` comes from the scripted
    // expert (no noise) from the same start: replaying that expert in the
    // RL env ends exactly where the target flow ends.
    let mut env = expert_flow_env(FlowClock::Episode);
    replay_expert(&mut env, 7);
    let flow = env.flow().unwrap();
    let size = env.image_size() as f64;
    let target = flow.delta(flow.frames() - 1, size);
    let moved = target.translation[0].hypot(target.translation[1]);
    assert!(moved > 0.05, "the expert's flow carries the mug {moved} image widths");
    let gap = env.observed_delta().squared_distance(&target).sqrt();
    assert!(gap < 1e-3, "the replayed expert ends {gap} image widths from its own flow's end");
}

#[test]
fn the_top_camera_sees_the_table_from_above() {
    // `rl.camera: top` looks straight down with world +y to the image's
    // right and world +x down the image: the expert's flow of the carry has
    // the signs of the mug's motion in y and x.
    let mut env = expert_flow_env_with(|c| c.camera = Some("top".into()));
    env.reset(7, 0).unwrap();
    let mug = env.env.task().object_bodies()[0];
    let start = env.env.world().body_pos(mug);
    replay_expert(&mut env, 7);
    let end = env.env.world().body_pos(mug);
    let (dx, dy) = (end[0] - start[0], end[1] - start[1]);
    let flow = env.flow().unwrap();
    let t = flow.delta(flow.frames() - 1, env.image_size() as f64).translation;
    assert!(dx.abs() > 0.02 && dy.abs() > 0.02, "start 7 carries the mug in x and y: {dx}, {dy}");
    assert!(t[0].signum() == dy.signum() && t[1].signum() == dx.signum(), "image motion {t:?} for world motion ({dx}, {dy})");
    // From above, x and y are scaled alike; the default view foreshortens x.
    let world = dx.abs() / dy.abs();
    let top = t[1].abs() / t[0].abs();
    assert!((top / world - 1.0).abs() < 0.1, "from above the image's aspect of the carry is {top}, the world's {world}");
    let mut tilted = expert_flow_env_with(|_| {});
    replay_expert(&mut tilted, 7);
    let f = tilted.flow().unwrap();
    let o = f.delta(f.frames() - 1, tilted.image_size() as f64).translation;
    assert!(o[1].abs() / o[0].abs() < 0.85 * world, "the task's own camera foreshortens x: {o:?} against {world}");
    let gap = env.observed_delta().squared_distance(&flow.delta(flow.frames() - 1, env.image_size() as f64)).sqrt();
    assert!(gap < 1e-3, "the replayed expert ends {gap} image widths from its own flow's end");
}

#[test]
fn the_subgoal_clock_waits_at_the_flows_onset_until_the_grasp() {
    let mut env = expert_flow_env(FlowClock::Subgoal);
    // A robot that stays put never takes the mug: the clock stops where the flow starts to move.
    env.reset(7, 0).unwrap();
    let size = env.image_size() as f64;
    let still = env.flow().unwrap().last_still_frame(size);
    assert!(still + 1 < env.flow().unwrap().frames(), "the expert's flow moves (last still frame {still})");
    let zero = vec![0.0f32; env.action_dim()];
    for _ in 0..60 {
        env.step(&zero).unwrap();
    }
    assert!(env.clock() < 60, "the clock waits: {}", env.clock());
    assert_eq!(env.flow_frame(env.clock()), still);
    assert_eq!(env.flow_frame(env.clock() + 1), still + 1, "it waits at the last step of the still frame");
    // The expert takes the mug before its own flow moves, so its clock never waits.
    let steps = replay_expert(&mut env, 7);
    assert_eq!(env.clock(), steps);
}

#[test]
fn a_demo_reset_starts_where_the_expert_is_after_that_share_of_its_steps() {
    // rl.demo_resets: the expert (no noise) acts for a share of the steps it
    // needs to complete the task, and the episode goes on from there as if
    // the policy had taken those steps: same state, clock and observation.
    let mut env = expert_flow_env(FlowClock::Episode);
    let total = replay_expert(&mut env, 7);
    assert!(total > 10, "the expert needs {total} steps");
    let (obs, none) = env.reset_on_demo(7, 0, 0.0).unwrap();
    assert_eq!((none, env.clock()), (0, 0));
    assert_eq!(obs, env.reset(7, 0).unwrap(), "a share of 0 is a plain reset");

    let (demo, half) = env.reset_on_demo(7, 0, 0.5).unwrap();
    assert_eq!(half, total / 2);
    assert_eq!(env.clock(), half);
    let demo_delta = env.observed_delta();
    // The same steps taken through the env's own step.
    let mut stepped = env.reset(7, 0).unwrap();
    let mut expert = env.env.expert(ExpertNoise::NONE, 7);
    for _ in 0..half {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        stepped = env.step(&a).unwrap().obs;
    }
    // (The policy's actions are f32, the expert's f64: equal to rounding.)
    let (Obs::Vector(a), Obs::Vector(b)) = (&demo, &stepped) else { panic!("vector observations") };
    let gap = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(a.len() == b.len() && gap < 1e-3, "the observation after a demo reset of {half} steps differs by {gap}");
    assert!(env.observed_delta().squared_distance(&demo_delta).sqrt() < 1e-3);

    // Near the whole share, it still stops one step before the task is complete.
    let (_, last) = env.reset_on_demo(7, 0, 0.999_999).unwrap();
    assert_eq!(last, total - 1);
    assert!(!env.env.phase().success, "a demo reset never starts in success");
}

#[test]
fn the_tool_offset_is_the_tool_from_the_first_frames_object_centroid() {
    // rl.tool_offset: the flow observation gains (tool - first-frame 3-D
    // keypoint centroid) in decimetres, just before the gripper command and
    // the progress input.
    let plain = expert_flow_env(FlowClock::Episode);
    let mut env = expert_flow_env_with(|c| c.tool_offset = true);
    assert_eq!(env.obs_spec().0, plain.obs_spec().0 + 3);
    let offset = |obs: &Obs| {
        let Obs::Vector(v) = obs else { panic!("vector observations") };
        let n = v.len();
        [v[n - 5], v[n - 4], v[n - 3]]
    };
    let first = env.reset(7, 0).unwrap();
    let Obs::Vector(v) = &first else { panic!("vector observations") };
    assert_eq!(v.len(), env.obs_spec().0);
    let start = offset(&first);
    let norm = |o: [f32; 3]| o.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!(norm(start) > 1.5, "the tool starts {} dm from the mug", norm(start));
    // At the expert's grasp (the sphere presses on the mug's top) the tool is near the keypoints' centroid.
    let mut expert = env.env.expert(ExpertNoise::NONE, 7);
    let mut at_grasp = None;
    for _ in 0..100 {
        let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
        let out = env.step(&a).unwrap();
        if env.env.phase().subgoal {
            at_grasp = Some(offset(&out.obs));
            break;
        }
    }
    let at_grasp = at_grasp.expect("the expert takes the mug");
    assert!(norm(at_grasp) < 1.0, "at the grasp the tool is {} dm from the centroid", norm(at_grasp));
    let tool = env.env.robot().ee_pose(env.env.world()).position;
    let moved = (0..3).map(|i| (at_grasp[i] - start[i]) as f64 / 10.0).collect::<Vec<_>>();
    let before = env.reset(7, 0).unwrap();
    let tool0 = env.env.robot().ee_pose(env.env.world()).position;
    assert_eq!(offset(&before), start, "the same start gives the same offset");
    for i in 0..3 {
        assert!((moved[i] - (tool[i] - tool0[i])).abs() < 1e-4, "axis {i}: the offset moves with the tool");
    }
}

#[test]
fn the_action_scale_shrinks_the_policys_translation() {
    // rl.action_scale multiplies the translation before the robot: a
    // saturated step moves the UR5's tool by the scale times its full move.
    let moved = |scale: f64| {
        let mut c = tiny().rl;
        c.robot = RobotKind::Ur5;
        c.reward = RewardKind::Sparse;
        c.obs = ObsKind::State;
        c.action_repeat = 1;
        c.action_scale = scale;
        let mut env = FlowEnv::new(&c, None).unwrap();
        env.reset(3, 0).unwrap();
        let before = env.env.robot().ee_pose(env.env.world()).position;
        env.step(&[0.0, 1.0, 0.0, -1.0]).unwrap();
        (env.env.robot().ee_pose(env.env.world()).position - before).norm()
    };
    let (full, half) = (moved(1.0), moved(0.5));
    assert!(full > 0.02, "a saturated step moves the tool {full} m");
    assert!((half / full - 0.5).abs() < 0.05, "scale 0.5 moved {half} m against {full} m");
}

#[test]
fn sparse_reward_on_state_observations_needs_no_flow_model() {
    let dir = scratch("sparse");
    let cfg = write_config(&dir, &tiny());
    let out = dir.join("run");
    let s = ok(&["train-rl", "--config", cfg.to_str().unwrap(), "--reward", "sparse", "--obs", "state", "--out", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(s.trim()).unwrap();
    assert_eq!(v["reward"], "sparse");
    assert!(v["frames"].as_u64().unwrap() >= 160);
}

#[test]
fn bad_rl_input_gets_clear_errors() {
    let dir = scratch("bad");
    let cfg = write_config(&dir, &tiny());
    let c = cfg.to_str().unwrap();
    let o = dir.join("x");
    let nothing = dir.join("nothing");
    let cases: [(&[&str], &str); 4] = [
        (&["train-rl", "--config", c, "--keypoints", "50", "--out", o.to_str().unwrap()], "--keypoints"),
        (&["train-rl", "--config", c, "--out", o.to_str().unwrap()], "rl.flow_checkpoint"),
        (&["eval", "--checkpoint", o.to_str().unwrap(), "--noise", "gauss=x"], "--noise"),
        (&["eval", "--checkpoint", nothing.to_str().unwrap()], "not a train-rl run"),
    ];
    for (args, needle) in cases {
        let out = genflow(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    // A config value out of range names its key.
    let mut t = tiny();
    t.rl.discount = 1.5;
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, serde_json::to_string(&t).unwrap()).unwrap();
    let out = genflow(&["train-rl", "--config", bad.to_str().unwrap(), "--out", o.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("rl.discount"));
    // A camera the scene does not have is named, and nothing is written.
    let flow = flow_model().to_str().unwrap().to_string();
    let cam = dir.join("camera");
    let out = genflow(&["train-rl", "--config", c, "--flow-checkpoint", &flow, "--set", "rl.camera=nowhere", "--out", cam.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("rl.camera") && err.contains("nowhere"), "{err}");
    assert!(!cam.exists(), "a refused run wrote {}", cam.display());
    let mut t = tiny();
    t.rl.demo_resets = 1.5;
    std::fs::write(&bad, serde_json::to_string(&t).unwrap()).unwrap();
    let out = genflow(&["train-rl", "--config", bad.to_str().unwrap(), "--out", o.to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("rl.demo_resets"), "{}", String::from_utf8_lossy(&out.stderr));
    // Expert episodes in the replay: a batch share out of range, or decisions the expert cannot label.
    for (set, needle) in [(&["rl.demo_episodes=2", "rl.demo_batch=1.0"][..], "rl.demo_batch"), (&["rl.demo_episodes=2", "rl.height_target=[0.05,0.2]"][..], "rl.demo_episodes")] {
        let target = dir.join("demo");
        let mut args = vec!["train-rl", "--config", c, "--flow-checkpoint", &flow, "--out", target.to_str().unwrap()];
        for kv in set {
            args.extend(["--set", kv]);
        }
        let out = genflow(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "{set:?}: {err}");
        assert!(!target.exists(), "a refused run wrote {}", target.display());
    }
}

/// `rl.obs_norm: seed-frames` measures the seed frames' observations,
/// saves the statistics beside the networks (also the best ones), and eval
/// refuses networks whose statistics are gone.
#[test]
fn observation_statistics_come_from_the_seed_frames_and_travel_with_the_policy() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("obs-norm");
    let mut c = tiny();
    c.rl.obs_norm = genflow::rl::ObsNormKind::SeedFrames;
    c.rl.frames = 240;
    let cfg = write_config(&dir, &c);
    let run = dir.join("run");
    ok(&train_args(cfg.to_str().unwrap(), &flow, run.to_str().unwrap()));
    let read = |p: &Path| -> genflow::rl::ObsNorm { serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let norm = read(&run.join("obs_norm.json"));
    // The first stored episodes are the seed frames (60 frames, action
    // repeat 2: 30 agent steps, one 20-step episode and part of a second;
    // the statistics are taken at the first episode boundary after them).
    let mut replay = npyz::npz::NpzArchive::open(run.join("replay.npz")).unwrap();
    let steps: Vec<i64> = replay.by_name("steps").unwrap().unwrap().into_vec().unwrap();
    let obs_arr = replay.by_name("obs").unwrap().unwrap();
    let dim = obs_arr.shape()[1] as usize;
    let obs: Vec<f32> = obs_arr.into_vec().unwrap();
    assert_eq!(norm.mean.len(), dim);
    let seed_rows: usize = steps.iter().take(2).map(|&s| s as usize + 1).sum();
    let mean0: f64 = (0..seed_rows).map(|r| obs[r * dim] as f64).sum::<f64>() / seed_rows as f64;
    assert!((mean0 - norm.mean[0] as f64).abs() < 1e-4, "dimension 0: mean {mean0} over the seed episodes, saved {}", norm.mean[0]);
    assert!(norm.std.iter().all(|&s| s.is_finite() && s > 0.0), "{:?}", norm.std);
    if let Ok(text) = std::fs::read_to_string(run.join("best/best.json")) {
        // The record says whether the normaliser was frozen, and then the networks carry it.
        let best: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(best["normalised"].as_bool(), Some(run.join("best/obs_norm.json").exists()), "{text}");
    }
    if run.join("best/best.json").exists() && run.join("best/obs_norm.json").exists() {
        assert_eq!(read(&run.join("best/obs_norm.json")), norm, "the best networks carry the same statistics");
    }
    ok(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1", "--json"]);
    // Without the statistics, eval refuses the networks instead of feeding them raw values.
    let mut cfg_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    cfg_json["rl"]["select"] = "last".into();
    std::fs::write(run.join("config.json"), serde_json::to_string_pretty(&cfg_json).unwrap()).unwrap();
    std::fs::remove_file(run.join("obs_norm.json")).unwrap();
    let err = genflow(&["eval", "--checkpoint", run.to_str().unwrap(), "--episodes", "1"]);
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(!err.status.success() && msg.contains("obs_norm.json is missing"), "{msg}");
}

/// The flow observation carries the last gripper command (1 close, -1
/// open, -1 after a reset), just before the progress input.
#[test]
fn the_flow_observation_carries_the_gripper_command() {
    let mut env = expert_flow_env(FlowClock::Episode);
    let grip = |obs: &Obs| {
        let Obs::Vector(v) = obs else { panic!("vector observations") };
        v[v.len() - 2]
    };
    assert_eq!(grip(&env.reset(7, 0).unwrap()), -1.0);
    let dim = env.action_dim();
    let mut a = vec![0.0f32; dim];
    a[dim - 1] = 0.7;
    assert_eq!(grip(&env.step(&a).unwrap().obs), 1.0);
    a[dim - 1] = -0.2;
    assert_eq!(grip(&env.step(&a).unwrap().obs), -1.0);
    a[dim - 1] = 0.3;
    env.step(&a).unwrap();
    assert_eq!(grip(&env.reset(7, 0).unwrap()), -1.0, "a reset opens the command");
}

/// With `latch_subgoal` the after-sub-goal reward goes on after a release
/// (the paper's phase); without it a released mug pays the reaching term.
/// With `latch_after: N` the latch waits for N steps of unbroken grasp.
#[test]
fn a_latched_subgoal_keeps_paying_after_the_release() {
    // The expert takes the mug and holds it `hold` more steps; then the hand opens.
    let release = |latch: bool, latch_after: usize, hold: usize| {
        let mut env = expert_flow_env_with(|c| {
            c.reward_params.latch_subgoal = latch;
            c.reward_params.latch_after = latch_after;
        });
        env.reset(7, 0).unwrap();
        let mut expert = env.env.expert(ExpertNoise::NONE, 7);
        let mut held = None;
        for _ in 0..100 {
            let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
            env.step(&a).unwrap();
            if env.env.phase().subgoal {
                held = Some(held.map_or(1, |n| n + 1));
            }
            if held == Some(hold + 1) {
                break;
            }
        }
        assert_eq!(held, Some(hold + 1), "the expert takes the mug and holds it {hold} more steps");
        let mut open = vec![0.0f32; env.action_dim()];
        *open.last_mut().unwrap() = -1.0;
        let out = env.step(&open).unwrap();
        assert!(!env.env.phase().subgoal, "opening the hand lets go");
        out.terms
    };
    let latched = release(true, 1, 0);
    let instant = release(false, 1, 0);
    assert!(latched.subgoal > 0.0 && latched.reach == 0.0, "latched: {latched:?}");
    assert!(instant.subgoal == 0.0 && instant.reach > 0.0, "instantaneous: {instant:?}");
    // `latch_after`: a grasp let go before it has held that many steps is not latched;
    // one held for them is.
    let short = release(true, 4, 2);
    let long = release(true, 4, 3);
    assert!(short.subgoal == 0.0 && short.reach > 0.0, "let go after 3 of 4 steps: {short:?}");
    assert!(long.subgoal > 0.0 && long.reach == 0.0, "let go after 4 of 4 steps: {long:?}");
}

/// With `reward_params.subgoal_lift` the sub-goal term waits until the
/// grasped mug is that high above its start; without it, the grasp is paid
/// the step it first holds, the mug still on the table.
#[test]
fn a_subgoal_with_a_lift_is_paid_only_once_the_mug_is_off_the_table() {
    // (the first step the task's grasp holds, the first step the sub-goal is paid, the mug's rise then,
    // and whether `FlowEnv::phase`, which eval's outcomes read, had the sub-goal at each of those two steps)
    let first_paid = |lift: f64| {
        let mut env = expert_flow_env_with(|c| c.reward_params.subgoal_lift = lift);
        env.reset(7, 0).unwrap();
        let mug = env.env.task().object_bodies()[0];
        let start_z = env.env.world().body_pos(mug)[2];
        let mut expert = env.env.expert(ExpertNoise::NONE, 7);
        let mut grasped = None;
        for step in 0..100 {
            let a: Vec<f32> = env.env.expert_action(expert.as_mut()).into_iter().map(|v| v as f32).collect();
            let out = env.step(&a).unwrap();
            if env.env.phase().subgoal && grasped.is_none() {
                grasped = Some((step, env.phase().subgoal));
            }
            if out.terms.subgoal > 0.0 {
                let (grasp, read_at_grasp) = grasped.expect("paid before the grasp");
                return (grasp, step, env.env.world().body_pos(mug)[2] - start_z, read_at_grasp, env.phase().subgoal);
            }
        }
        panic!("the expert's sub-goal was never paid with a lift of {lift} m");
    };
    let (grasp, paid, rise, read_at_grasp, read_when_paid) = first_paid(0.0);
    assert!(grasp == paid && rise < 0.01, "without a lift the grasp is paid at once, on the table: {grasp} {paid} {rise}");
    assert!(read_at_grasp && read_when_paid, "without a lift eval reads the task's grasp");
    let (grasp, paid, rise, read_at_grasp, read_when_paid) = first_paid(0.02);
    assert!(paid > grasp && rise >= 0.02, "with a lift of 2 cm: grasp at {grasp}, paid at {paid}, {rise} m up");
    assert!(!read_at_grasp && read_when_paid, "eval reads the sub-goal as the reward pays it: a mug grasped on the table has not reached it");
}

/// `rl.end_on_failure`: a mug knocked over ends the episode as a terminal
/// state; an upright one, or the option off, goes on.
#[test]
fn a_knocked_over_mug_ends_the_episode_only_with_end_on_failure() {
    let tip_over = |env: &mut FlowEnv| {
        let world = env.env.world_mut();
        let at = world.joint_qpos_addr(world.joint_id("mug_free").unwrap());
        let q = world.data_mut().qpos_mut();
        // On its side: 90 degrees about x, its axis horizontal, resting on the table.
        q[at + 2] = 0.04;
        q[at + 3..at + 7].copy_from_slice(&[std::f64::consts::FRAC_1_SQRT_2, std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0]);
        world.forward();
    };
    for end_on_failure in [true, false] {
        let mut env = expert_flow_env_with(|c| c.end_on_failure = end_on_failure);
        env.reset(7, 0).unwrap();
        let still = vec![0.0f32; env.action_dim()];
        let upright = env.step(&still).unwrap();
        assert!(!upright.terminal && !upright.done, "an upright mug goes on ({end_on_failure})");
        tip_over(&mut env);
        let fallen = env.step(&still).unwrap();
        assert_eq!((fallen.terminal, fallen.done), (end_on_failure, end_on_failure), "a fallen mug ends the episode only with the option");
        assert_eq!(fallen.env_steps, 1);
    }
}

/// `rl.overlap` runs each update beside the environment step and shares
/// the evaluations with a second environment; it gives the same episodes,
/// the same networks and the same evaluations as running them in turn.
#[test]
fn overlapped_updates_give_the_same_run_as_serial_ones() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("overlap");
    let mut c = tiny();
    c.rl.frames = 300;
    // Three episodes: with overlap the evaluation thread plays the middle one.
    c.rl.eval_episodes = 3;
    let runs: Vec<PathBuf> = [true, false]
        .into_iter()
        .map(|overlap| {
            c.rl.overlap = overlap;
            let sub = dir.join(format!("overlap-{overlap}"));
            std::fs::create_dir_all(&sub).unwrap();
            let cfg = write_config(&sub, &c);
            let run = sub.join("run");
            ok(&train_args(cfg.to_str().unwrap(), &flow, run.to_str().unwrap()));
            run
        })
        .collect();
    assert_eq!(rows_without_speed(&runs[0].join("train.csv")), rows_without_speed(&runs[1].join("train.csv")));
    for f in ["actor.safetensors", "critic.safetensors", "critic_target.safetensors"] {
        assert!(tensors(&runs[0].join(f)) == tensors(&runs[1].join(f)), "{f} differs");
    }
    let evals = |r: &PathBuf| std::fs::read_to_string(r.join("eval.csv")).unwrap();
    assert!(evals(&runs[0]).lines().count() >= 4, "the run evaluated its policy after updates");
    assert_eq!(evals(&runs[0]), evals(&runs[1]), "the split evaluation differs from one in turn");
    let csv = std::fs::read_to_string(runs[0].join("train.csv")).unwrap();
    let loss = csv.lines().next().unwrap().split(',').position(|h| h == "critic_loss").unwrap();
    assert!(csv.lines().skip(1).any(|l| !l.split(',').nth(loss).unwrap().is_empty()), "the runs updated their networks");
}

/// `rl.spread_update` draws the update's random numbers when it starts, in
/// the order an update in turn draws them: with an update every step it is
/// the plain run; with one every two steps the update runs beside both and
/// the second acts with the actor from before it, on two threads or one.
#[test]
fn spread_updates_keep_the_streams_and_lag_the_actor_by_one_update() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("spread");
    let run = |name: &str, every: usize, spread: bool, overlap: bool| {
        let mut c = tiny();
        c.rl.frames = 300;
        (c.rl.update_every, c.rl.spread_update, c.rl.overlap) = (every, spread, overlap);
        let sub = dir.join(name);
        std::fs::create_dir_all(&sub).unwrap();
        let cfg = write_config(&sub, &c);
        let run = sub.join("run");
        ok(&train_args(cfg.to_str().unwrap(), &flow, run.to_str().unwrap()));
        run
    };
    let actor = |r: &PathBuf| tensors(&r.join("actor.safetensors"));
    let same_run = |a: &PathBuf, b: &PathBuf| {
        assert_eq!(rows_without_speed(&a.join("train.csv")), rows_without_speed(&b.join("train.csv")), "{} against {}", a.display(), b.display());
        for f in ["actor.safetensors", "critic.safetensors", "critic_target.safetensors"] {
            assert!(tensors(&a.join(f)) == tensors(&b.join(f)), "{f} differs: {} against {}", a.display(), b.display());
        }
    };
    let plain_1 = run("plain-1", 1, false, true);
    let spread_1 = run("spread-1", 1, true, true);
    same_run(&plain_1, &spread_1);
    let spread_2 = run("spread-2", 2, true, true);
    let spread_2_in_turn = run("spread-2-in-turn", 2, true, false);
    same_run(&spread_2, &spread_2_in_turn);
    let plain_2 = run("plain-2", 2, false, true);
    assert!(actor(&plain_2) != actor(&spread_2), "the lagged actions lead to other networks");
    let csv = std::fs::read_to_string(spread_2.join("train.csv")).unwrap();
    let loss = csv.lines().next().unwrap().split(',').position(|h| h == "critic_loss").unwrap();
    assert!(csv.lines().skip(1).any(|l| !l.split(',').nth(loss).unwrap().is_empty()), "the spread run updated its networks");
}

/// `genflow report` builds the paper's table from run folders alone: the
/// held-out success that `eval` recorded in a run, a run not yet evaluated
/// said as such, the paper's row beside, the sweep's noise table, and one
/// PNG of the training evaluations; a folder without runs is refused.
#[test]
fn report_tables_the_runs_from_their_own_records() {
    let flow = flow_model().to_str().unwrap().to_string();
    let dir = scratch("report");
    let runs = dir.join("runs");
    // The table counts runs on the paper's robot for the task (the UR5 here).
    let mut c = tiny();
    c.rl.robot = RobotKind::Ur5;
    let cfg = write_config(&dir, &c);
    let cfg = cfg.to_str().unwrap();
    let shaped = runs.join("pnp-genflow");
    let sparse = runs.join("nested").join("pnp-sparse");
    ok(&train_args(cfg, &flow, shaped.to_str().unwrap()));
    let mut args = train_args(cfg, &flow, sparse.to_str().unwrap());
    args.extend(["--reward", "sparse"]);
    ok(&args);
    // A perturbed evaluation is not the run's record; a sweep is.
    ok(&["eval", "--checkpoint", shaped.to_str().unwrap(), "--episodes", "1", "--noise", "gauss=1,drift=0"]);
    assert!(!shaped.join("heldout.json").exists(), "a perturbed evaluation left a record");
    ok(&["eval", "--checkpoint", shaped.to_str().unwrap(), "--episodes", "2", "--sweep", "noise"]);
    let record: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(shaped.join("heldout.json")).unwrap()).unwrap();
    assert_eq!(record["episodes"], 2);
    assert_eq!(record["rows"].as_array().unwrap().len(), 5, "no noise and the paper's four settings");
    let rate = record["rows"][0]["success_rate"].as_f64().unwrap();
    // Every episode has one ending, and the successes are the complete ones.
    let ends = &record["rows"][0]["outcomes"];
    let count = |k: &str| ends[k].as_u64().unwrap_or_else(|| panic!("no {k} in {ends}"));
    assert_eq!(count("no_subgoal") + count("held_to_end") + count("left_incomplete") + count("complete") + count("complete_undone"), 2, "{ends}");
    assert_eq!((count("complete") + count("complete_undone")) as f64 / 2.0, rate, "{ends}");
    // A tiny policy fails, so pick-n-place names the parts of its test it failed.
    if rate < 1.0 {
        assert!(ends["unmet"].as_object().is_some_and(|m| !m.is_empty()), "{ends}");
    }

    let out = ok(&["report", "--runs", runs.to_str().unwrap()]);
    let md = std::fs::read_to_string(runs.join("results.md")).unwrap();
    assert!(out.contains("| reward | pick-n-place | pouring |"), "{out}");
    let row = |name: &str| md.lines().find(|l| l.starts_with(&format!("| {name} |"))).unwrap_or_else(|| panic!("no {name} row in\n{md}")).to_string();
    let genflow_row = row("genflow");
    assert!(genflow_row.starts_with(&format!("| genflow | {:.0} (1 run) |", 100.0 * rate)), "{genflow_row}");
    assert!(row("sparse").starts_with("| sparse | not evaluated |"), "{md}");
    assert!(row("GenFlowRL (paper)").starts_with("| GenFlowRL (paper) | 100 | 100 | 100 | 95 | 90 |"), "{md}");
    assert!(md.contains("## Noise on the generated flow") && md.contains("| none | "), "{md}");
    assert!(md.contains("`pnp-genflow`") && md.contains("`nested/pnp-sparse`") && md.contains("[eval.gif](pnp-genflow/eval.gif)"), "{md}");
    // The training episodes' count is train.csv's, row for row.
    let csv = std::fs::read_to_string(shaped.join("train.csv")).unwrap();
    let (all, won) = (csv.lines().count() - 1, csv.lines().skip(1).filter(|l| l.split(',').nth(3) == Some("true")).count());
    let run_row = md.lines().find(|l| l.starts_with("| `pnp-genflow` |")).unwrap();
    assert!(run_row.contains(&format!("| {won} / {all}")), "{run_row}\n{csv}");
    let png = image::open(runs.join("success_curves.png")).unwrap().to_rgb8();
    assert!(png.width() >= 720 && png.height() >= 450, "{:?}", png.dimensions());

    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = fails(&["report", "--runs", empty.to_str().unwrap()]);
    assert!(err.contains("no train-rl run folder"), "{err}");
    assert!(!empty.join("results.md").exists());
    let err = fails(&["report", "--runs", dir.join("missing").to_str().unwrap()]);
    assert!(err.contains("not a folder"), "{err}");
}

/// A training start that comes back is not rendered again: the oracle's
/// binding of its points and its flow are kept from the first visit, and
/// the episode from it (observations, rewards) is the one a fresh env gives.
#[test]
fn a_start_that_comes_back_gives_the_episode_a_fresh_env_gives() {
    let vector = |o: &Obs| match o {
        Obs::Vector(v) => v.clone(),
        Obs::Pixels(_) => panic!("a vector observation"),
    };
    let episode = |env: &mut FlowEnv, seed: u64| -> Vec<(Vec<f32>, f64)> {
        let obs = env.reset(seed, 0).unwrap();
        let mut out = vec![(vector(&obs), 0.0)];
        let action: Vec<f32> = (0..env.action_dim()).map(|i| if i % 2 == 0 { 0.6 } else { -0.4 }).collect();
        for _ in 0..6 {
            let s = env.step(&action).unwrap();
            out.push((vector(&s.obs), s.terms.total));
        }
        out
    };
    let mut revisited = expert_flow_env_with(|c| c.train_starts = 4);
    let first = episode(&mut revisited, 3);
    episode(&mut revisited, 2);
    let again = episode(&mut revisited, 3);
    let fresh = episode(&mut expert_flow_env_with(|c| c.train_starts = 4), 3);
    assert_eq!(first, fresh);
    assert_eq!(again, fresh, "the start from its record plays as from a new render");
}
