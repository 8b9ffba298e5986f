//! The RL environment: a task on a robot with DrQ-v2's action repeat, the
//! generated flow of each episode's first frame, the tracked keypoints,
//! the phase reward and the policy's observation.
//!
//! At every reset the first frame is rendered, the flow model generates
//! its flow (made once per fixed training start or evaluation start, and kept), the filters keep
//! up to `keypoints` points, and the tracker starts on their first-frame
//! pixels. Every environment step the tracker reads where the points are
//! (the oracle projects them without rendering, since the reward does not
//! need their visibility), the observed delta-flow is compared with the
//! generated one at the matching flow frame, and the phase reward is summed
//! over the action repeat. Episodes run to `episode_steps` (time limit
//! only): success is reported, and rewarded, in every step it holds.

use anyhow::{bail, Context, Result};
use image::{Rgb, RgbImage};
use std::collections::HashMap;
use std::rc::Rc;

use super::config::{ActionSpace, FlowClock, FlowSource, ObsKind, RewardKind, RlConfig};
use super::noise::perturb;
use super::replay::Obs;
use super::reward::{r_delta, reward, DeltaFlow, RewardTerms};
use crate::diffusion::FlowGenerator;
use crate::env::Env;
use crate::flow::positions;
use crate::robots::EeCommand;
use crate::sim::{Camera, Renderer};
use crate::tasks::{ExpertNoise, Phase};
use crate::tracker::{LearnedTracker, Observation, OracleTracker, PointTracker, TrackerKind};

/// Called after every environment step with the env, the full robot action
/// applied and the step's info.
pub type AfterStep<'a> = dyn FnMut(&mut Env, &[f64], &crate::env::StepInfo) -> Result<()> + 'a;

/// A start's first frame, as the oracle tracker and the flow used it.
#[derive(Clone)]
struct StartRecord {
    flow: Option<Rc<EpisodeFlow>>,
    queries: Vec<[f32; 2]>,
    tracker: OracleTracker,
}

/// One initial condition's generated flow, reduced to the kept points.
#[derive(Clone, Debug)]
pub struct EpisodeFlow {
    /// [T][K] pixel positions of the kept points.
    pub tracks: Vec<Vec<[f64; 2]>>,
    /// First-frame pixels the tracker starts from (the grid keypoints).
    pub queries: Vec<[f32; 2]>,
}

impl EpisodeFlow {
    pub fn frames(&self) -> usize {
        self.tracks.len()
    }
    pub fn delta(&self, k: usize, size: f64) -> DeltaFlow {
        DeltaFlow::of(&self.tracks[0], &self.tracks[k.min(self.frames() - 1)], size)
    }
    pub fn centroid(&self, k: usize) -> [f64; 2] {
        crate::flow::centroid(&self.tracks[k.min(self.frames() - 1)])
    }

    /// The last frame before the centroid first moves more than
    /// `ONSET_WIDTHS` image widths from where it starts (the last frame if it never does).
    pub fn last_still_frame(&self, size: f64) -> usize {
        let c0 = self.centroid(0);
        (1..self.frames())
            .find(|&k| {
                let c = self.centroid(k);
                (c[0] - c0[0]).hypot(c[1] - c0[1]) > ONSET_WIDTHS * size
            })
            .map(|k| k - 1)
            .unwrap_or(self.frames() - 1)
    }
}

/// How far (image widths) the generated centroid moves before the flow
/// counts as started, for `flow_clock: subgoal` (2.6 px at 128 px; a carry
/// is 0.3 to 0.5 widths).
pub const ONSET_WIDTHS: f64 = 0.02;

/// What one agent step reports.
#[derive(Clone, Debug)]
pub struct StepOut {
    pub obs: Obs,
    /// Summed over the action repeat.
    pub terms: RewardTerms,
    pub success: bool,
    /// The episode is over: the time limit, or `terminal`.
    pub done: bool,
    /// The episode ended because the task failed (`rl.end_on_failure`): no
    /// reward follows, so the learner does not bootstrap past it.
    pub terminal: bool,
    /// Environment steps taken (the action repeat, fewer at the time limit).
    pub env_steps: usize,
}

pub struct FlowEnv {
    pub env: Env,
    cfg: RlConfig,
    generator: Option<Rc<FlowGenerator>>,
    renderer: Renderer,
    pixels: Option<Renderer>,
    camera: Camera,
    cache: HashMap<u64, Rc<EpisodeFlow>>,
    /// What a start's first frame gave the oracle (its flow, its query
    /// points bound to bodies), for the starts that come back: an initial
    /// condition renders the same frame every time, so it is rendered once.
    starts: HashMap<u64, StartRecord>,
    flow: Option<EpisodeFlow>,
    tracker: OracleTracker,
    /// The learned tracker, when `rl.tracker: learned`: it sees one rendered
    /// frame per agent step (the oracle still lifts the first frame's
    /// points to 3-D for the observation's initial centroid).
    learned: Option<LearnedTracker>,
    first: Vec<[f64; 2]>,
    now: Vec<[f64; 2]>,
    centroid_3d: [f64; 3],
    steps: usize,
    /// Environment steps on the flow's clock (`flow_clock`): the steps
    /// taken, or fewer while it waits for the sub-goal.
    clock: usize,
    /// The step the clock waits at until the sub-goal first holds (`subgoal` clock).
    wait_at: usize,
    subgoal_seen: bool,
    /// Environment steps the sub-goal has held without a break, and whether
    /// it has held `reward_params.latch_after` of them (the reward's latch).
    subgoal_run: usize,
    latched: bool,
    /// The task's first object's height at the reset (`reward_params.subgoal_lift`).
    object_start_z: f64,
    action_dim: usize,
    /// A second environment for the `expert` flow source's rollouts and
    /// for the expert's episode lengths of `demo_resets`.
    expert_env: Option<Env>,
    /// Environment steps the scripted expert (without noise) takes to
    /// complete the task from each start seen by `reset_on_demo`.
    demo_steps: HashMap<u64, usize>,
    /// The gripper command of the last action (1 close, -1 open; -1 at a
    /// reset): the measured opening alone cannot tell a gripper that is
    /// closing from one that is opening, nor a closed empty gripper from
    /// one closing on the mug.
    grip_command: f32,
}

/// The tool height (m) that the policy's vertical number `a` in [-1, 1]
/// names with `rl.height_target: [low, high]`.
fn target_height([low, high]: [f64; 2], a: f64) -> f64 {
    low + (a.clamp(-1.0, 1.0) + 1.0) / 2.0 * (high - low)
}

/// The task's env, rendering and projecting through `rl.camera` when set.
fn task_env(cfg: &RlConfig) -> Result<Env> {
    let mut env = Env::new(&cfg.task, cfg.robot)?;
    if let Some(name) = &cfg.camera {
        env.use_camera(name).with_context(|| format!("rl.camera: {name}"))?;
    }
    Ok(env)
}

impl FlowEnv {
    pub fn new(cfg: &RlConfig, generator: Option<Rc<FlowGenerator>>) -> Result<Self> {
        let needs_flow = cfg.reward == RewardKind::Genflow || matches!(cfg.obs, ObsKind::Flow | ObsKind::Keypoints);
        if needs_flow && generator.is_none() {
            bail!("rl.flow_checkpoint: reward '{}' with observation '{}' needs a trained flow model", cfg.reward.name(), cfg.obs.name());
        }
        let env = task_env(cfg)?;
        let size = generator.as_ref().map(|g| g.image_size()).unwrap_or(cfg.image_size);
        let renderer = env.renderer(size)?;
        let pixels = if cfg.obs == ObsKind::Pixels { Some(env.renderer(cfg.pixels_size)?) } else { None };
        let camera = env.camera(size, size);
        let full = env.robot().action_dim();
        let action_dim = match (cfg.action_space, full) {
            (ActionSpace::Position, 7) => 4,
            _ => full,
        };
        let learned = match (cfg.tracker, &cfg.tracker_checkpoint) {
            (TrackerKind::Oracle, _) => None,
            (TrackerKind::Learned, None) => bail!("rl.tracker: 'learned' needs rl.tracker_checkpoint (a train-tracker run)"),
            (TrackerKind::Learned, Some(dir)) => {
                let t = LearnedTracker::open(dir, &crate::nn::device(crate::nn::ComputeDevice::Flex, 0)?)?;
                if t.size() != size {
                    bail!("rl.tracker_checkpoint {}: trained on {} px frames, but the reward renders {size} px", dir.display(), t.size());
                }
                Some(t)
            }
        };
        let mut cfg = cfg.clone();
        cfg.image_size = size;
        if cfg.flow_horizon == 0 {
            cfg.flow_horizon = env.max_steps();
        }
        Ok(Self {
            env,
            cfg,
            generator,
            renderer,
            pixels,
            camera,
            cache: HashMap::new(),
            starts: HashMap::new(),
            flow: None,
            tracker: OracleTracker::new(),
            learned,
            first: Vec::new(),
            now: Vec::new(),
            centroid_3d: [0.0; 3],
            steps: 0,
            clock: 0,
            wait_at: 0,
            subgoal_seen: false,
            subgoal_run: 0,
            latched: false,
            object_start_z: 0.0,
            action_dim,
            expert_env: None,
            demo_steps: HashMap::new(),
            grip_command: -1.0,
        })
    }

    /// Size of the policy's action.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Size of the observation (bytes for pixels), and (channels, size) for pixels.
    pub fn obs_spec(&self) -> (usize, Option<(usize, usize)>) {
        let robot = self.env.robot().proprio(self.env.world()).len();
        match self.cfg.obs {
            ObsKind::Flow => (robot + 15 + if self.cfg.tool_offset { 3 } else { 0 }, None),
            ObsKind::Keypoints => (robot + 3 * self.cfg.keypoints + 1, None),
            ObsKind::Pixels => (3 * self.cfg.pixels_size * self.cfg.pixels_size, Some((3, self.cfg.pixels_size))),
            ObsKind::State => match self.env.state_obs() {
                Some(v) => (v.len() + 1, None),
                None => (robot + 7 * self.env.task().object_bodies().len() + 1, None),
            },
        }
    }

    pub fn image_size(&self) -> usize {
        self.cfg.image_size
    }

    pub fn flow(&self) -> Option<&EpisodeFlow> {
        self.flow.as_ref()
    }

    /// Whether start `seed` is met again, so that what it gave is worth
    /// keeping: the fixed training starts and the evaluation starts (with
    /// fresh starts every episode, a training start is never seen twice).
    fn comes_back(&self, seed: u64) -> bool {
        self.cfg.train_starts > 0 || seed >= super::seeds::EVAL_SEED_BASE
    }

    /// The task's scripted expert (without noise) for the start `seed`.
    pub fn expert(&self, seed: u64) -> Box<dyn crate::tasks::Expert> {
        self.env.expert(ExpertNoise::NONE, seed)
    }

    /// Whether a reset to `seed` would make a generated flow: a start that
    /// comes back and has none yet.
    pub fn lacks_flow(&self, seed: u64) -> bool {
        self.generator.is_some() && self.comes_back(seed) && !self.cache.contains_key(&seed)
    }

    /// The generated flow of start `seed` (made by a reset when there is
    /// none yet), for another environment of the same config to adopt;
    /// `None` without a flow model or for a start that does not come back.
    pub fn made_flow(&mut self, seed: u64) -> Result<Option<EpisodeFlow>> {
        if self.lacks_flow(seed) {
            self.reset(seed, seed)?;
        }
        Ok(self.cache.get(&seed).map(|f| (**f).clone()))
    }

    /// A flow `made_flow` gave on another environment of this config: the
    /// flow a reset to `seed` here would make.
    pub fn adopt_flow(&mut self, seed: u64, flow: EpisodeFlow) {
        if self.comes_back(seed) {
            self.cache.insert(seed, Rc::new(flow));
        }
    }

    /// The generated flow of the initial condition of `seed` (made once).
    fn episode_flow(&mut self, seed: u64, frame: &crate::sim::Frame, seg: &crate::sim::Segmentation) -> Result<Option<Rc<EpisodeFlow>>> {
        let Some(generator) = self.generator.clone() else { return Ok(None) };
        if let Some(f) = self.cache.get(&seed) {
            return Ok(Some(f.clone()));
        }
        let g = match self.cfg.flow_source {
            FlowSource::Model => generator.from_frame(&self.env, frame, seg, seed)?,
            FlowSource::Expert => {
                generator.expert_flow(self.expert_env()?, seed)?
            }
        };
        let mut points = g.points.clone();
        points.truncate(self.cfg.keypoints);
        if points.is_empty() {
            bail!("the generated flow of seed {seed} has no point on the task's object");
        }
        let tracks = (0..g.flow.t).map(|k| positions(&g.flow, &points, k)).collect();
        let queries = points.iter().map(|&p| g.condition.keypoints[p]).collect();
        let f = Rc::new(EpisodeFlow { tracks, queries });
        if self.comes_back(seed) {
            self.cache.insert(seed, f.clone());
        }
        Ok(Some(f))
    }

    fn expert_env(&mut self) -> Result<&mut Env> {
        if self.expert_env.is_none() {
            self.expert_env = Some(task_env(&self.cfg)?);
        }
        Ok(self.expert_env.as_mut().expect("made above"))
    }

    /// Environment steps the scripted expert (without noise) takes from the
    /// start of `seed` to the first step at which the task is complete (its
    /// whole episode if it never completes it).
    fn expert_steps_to_success(&mut self, seed: u64) -> Result<usize> {
        if let Some(&n) = self.demo_steps.get(&seed) {
            return Ok(n);
        }
        let env = self.expert_env()?;
        env.reset(seed)?;
        let mut expert = env.expert(ExpertNoise::NONE, seed);
        let mut n = 0;
        loop {
            let action = env.expert_action(expert.as_mut());
            let info = env.step(&action)?;
            n += 1;
            if info.phase.success || info.done {
                break;
            }
        }
        self.demo_steps.insert(seed, n);
        Ok(n)
    }

    /// `reset(seed, noise_seed)`, then the scripted expert (without noise)
    /// acts for `share` (in [0, 1)) of the steps it needs to complete the
    /// task from that start, before it would complete it; the flow's clock,
    /// the tracked keypoints and the step count go on as if the policy had
    /// taken those steps (`rl.demo_resets`). Returns the observation and
    /// the expert's steps.
    pub fn reset_on_demo(&mut self, seed: u64, noise_seed: u64, share: f64) -> Result<(Obs, usize)> {
        if self.learned.is_some() {
            bail!("rl.demo_resets: the expert's steps are tracked by the oracle only, not the learned tracker");
        }
        let total = self.expert_steps_to_success(seed)?;
        let steps = ((share.clamp(0.0, 1.0) * total as f64) as usize).min(total.saturating_sub(1)).min(self.cfg.episode_steps.saturating_sub(1));
        self.reset(seed, noise_seed)?;
        let mut expert = self.expert(seed);
        for _ in 0..steps {
            let action = self.env.expert_action(expert.as_mut());
            self.note_grip(&action);
            let info = self.env.step(&action)?;
            self.steps += 1;
            self.tick(self.subgoal_for_reward(info.phase.subgoal));
            self.now = self.tracked(Some(&self.now));
        }
        Ok((self.observe()?, steps))
    }

    /// Keeps the gripper command of a robot action (its last number).
    fn note_grip(&mut self, action: &[f64]) {
        if let Some(&g) = action.last() {
            self.grip_command = if g > 0.0 { 1.0 } else { -1.0 };
        }
    }

    /// The task's first object's height now (0 for a task without objects).
    fn object_z(&self) -> f64 {
        self.env.task().object_bodies().first().map_or(0.0, |&b| self.env.world().body_pos(b)[2])
    }

    /// Whether the sub-goal holds for the reward: the task's test, and with
    /// `reward_params.subgoal_lift` the object that far above its start.
    fn subgoal_for_reward(&self, task_subgoal: bool) -> bool {
        let lift = self.cfg.reward_params.subgoal_lift;
        task_subgoal && (lift == 0.0 || self.object_z() - self.object_start_z >= lift)
    }

    /// Moves the flow's clock and the sub-goal's latch on by one environment step (see `FlowClock`).
    fn tick(&mut self, subgoal: bool) {
        self.subgoal_seen |= subgoal;
        self.subgoal_run = if subgoal { self.subgoal_run + 1 } else { 0 };
        self.latched |= self.subgoal_run >= self.cfg.reward_params.latch_after;
        if self.cfg.flow_clock == FlowClock::Episode || self.subgoal_seen || self.clock < self.wait_at {
            self.clock += 1;
        }
    }

    /// Starts an episode from the initial condition drawn with `seed`;
    /// `noise_seed` draws the noise on the generated flow (when configured).
    pub fn reset(&mut self, seed: u64, noise_seed: u64) -> Result<Obs> {
        self.env.reset(seed)?;
        self.object_start_z = self.object_z();
        self.steps = 0;
        self.clock = 0;
        self.subgoal_seen = false;
        self.subgoal_run = 0;
        self.latched = false;
        self.grip_command = -1.0;
        // The learned tracker sees the first frame itself, so it is rendered every time then.
        let known = self.starts.get(&seed).filter(|_| self.learned.is_none()).cloned();
        let (flow, queries) = match known {
            Some(start) => {
                self.tracker = start.tracker;
                (start.flow, start.queries)
            }
            None => {
                let frame = self.env.render(&mut self.renderer, true)?;
                let seg = self.env.segment(&mut self.renderer)?;
                let flow = self.episode_flow(seed, &frame, &seg)?;
                let queries: Vec<[f32; 2]> = match &flow {
                    Some(f) => f.queries.clone(),
                    None => {
                        // No flow model: track points on the object's pixels.
                        let bodies = self.env.task().object_bodies().to_vec();
                        let mask = seg.mask_of(&bodies);
                        let on: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
                        let step = (on.len() / self.cfg.keypoints.max(1)).max(1);
                        on.iter().step_by(step).take(self.cfg.keypoints).map(|&i| [(i % frame.width) as f32 + 0.5, (i / frame.width) as f32 + 0.5]).collect()
                    }
                };
                let obs = Observation { frame: &frame, segmentation: Some(&seg), camera: &self.camera, world: self.env.world() };
                self.tracker.start(&obs, &queries)?;
                if let Some(l) = self.learned.as_mut() {
                    l.start(&obs, &queries)?;
                } else if self.comes_back(seed) {
                    self.starts.insert(seed, StartRecord { flow: flow.clone(), queries: queries.clone(), tracker: self.tracker.clone() });
                }
                (flow, queries)
            }
        };
        self.first = match self.learned {
            Some(_) => queries.iter().map(|q| [q[0] as f64, q[1] as f64]).collect(),
            None => self.tracked(None),
        };
        self.now = self.first.clone();
        let n = queries.len().max(1) as f64;
        self.centroid_3d = (0..queries.len()).fold([0.0; 3], |c, i| {
            let p = self.tracker.world_point(self.env.world(), i);
            [c[0] + p[0] / n, c[1] + p[1] / n, c[2] + p[2] / n]
        });
        self.flow = flow.map(|f| {
            let mut f = (*f).clone();
            perturb(&mut f.tracks, &self.cfg.noise, self.cfg.image_size, noise_seed);
            f
        });
        self.wait_at = match &self.flow {
            // The largest step that still maps onto the last still frame.
            Some(f) if f.frames() > 1 => ((f.last_still_frame(self.cfg.image_size as f64) as f64 + 0.5) * self.cfg.flow_horizon as f64 / (f.frames() - 1) as f64).ceil() as usize - 1,
            _ => 0,
        };
        self.observe()
    }

    /// Where the tracked points are now (the last known place for a point behind the camera).
    fn tracked(&self, last: Option<&[[f64; 2]]>) -> Vec<[f64; 2]> {
        self.tracker
            .project(self.env.world(), &self.camera)
            .into_iter()
            .enumerate()
            .map(|(i, p)| p.unwrap_or_else(|| last.map(|l| l[i]).unwrap_or([0.0, 0.0])))
            .collect()
    }

    /// The learned tracker's points in a freshly rendered frame (the last
    /// known place where it gives none).
    fn track_learned(&mut self) -> Result<Vec<[f64; 2]>> {
        let frame = self.env.render(&mut self.renderer, false)?;
        let obs = Observation { frame: &frame, segmentation: None, camera: &self.camera, world: self.env.world() };
        let l = self.learned.as_mut().expect("called with a learned tracker");
        let pts = l.step(&obs)?;
        Ok(pts.iter().zip(&self.now).map(|(p, last)| if p.u.is_finite() && p.v.is_finite() { [p.u as f64, p.v as f64] } else { *last }).collect())
    }

    /// The flow's clock now, in environment steps (see `FlowClock`).
    pub fn clock(&self) -> usize {
        self.clock
    }

    /// The flow frame matching step `s` of the flow's clock.
    pub fn flow_frame(&self, s: usize) -> usize {
        let t = self.flow.as_ref().map(|f| f.frames()).unwrap_or(1);
        ((s as f64 * (t - 1) as f64 / self.cfg.flow_horizon as f64).round() as usize).min(t - 1)
    }

    /// Whether the sub-goal has held at any environment step of this episode.
    pub fn subgoal_seen(&self) -> bool {
        self.subgoal_seen
    }

    /// The task's phase now as the reward reads it: complete only once
    /// released with `rl.require_release`, and the sub-goal only once
    /// lifted with `reward_params.subgoal_lift` (so eval's "held it to the
    /// end" means what the reward paid).
    pub fn phase(&self) -> Phase {
        self.as_paid(self.env.phase())
    }

    /// The task's `phase` (read now) with the release test and the lift of `phase` applied.
    fn as_paid(&self, mut phase: Phase) -> Phase {
        phase.success &= !self.cfg.require_release || self.env.released();
        phase.subgoal = self.subgoal_for_reward(phase.subgoal);
        phase
    }

    /// The parts of the success test that fail now (`Task::unmet`, and
    /// "released" with `rl.require_release`).
    pub fn unmet(&self) -> Vec<&'static str> {
        let mut unmet = self.env.task().unmet(self.env.world(), self.env.robot());
        if self.cfg.require_release && !self.env.released() {
            unmet.push("released");
        }
        unmet
    }

    /// How far (pixels) the tracked centroid has moved from where the
    /// generated flow's last frame takes it: at an episode's end, whether a
    /// failed policy did not follow the flow or the flow led it astray.
    pub fn gap_to_flow_end(&self) -> Option<f64> {
        let f = self.flow.as_ref()?;
        let size = self.cfg.image_size as f64;
        let (now, end) = (self.observed_delta(), f.delta(f.frames() - 1, size));
        Some(size * (now.translation[0] - end.translation[0]).hypot(now.translation[1] - end.translation[1]))
    }

    /// The observed delta-flow now.
    pub fn observed_delta(&self) -> DeltaFlow {
        DeltaFlow::of(&self.first, &self.now, self.cfg.image_size as f64)
    }

    fn full_action(&self, action: &[f32]) -> Vec<f64> {
        let mut a: Vec<f64> = action.iter().map(|&v| v as f64).collect();
        // Every robot's action starts with the translation (dx, dy, dz).
        let scaled = if self.cfg.height_target.is_some() { 2 } else { 3 };
        for v in a.iter_mut().take(scaled) {
            *v *= self.cfg.action_scale;
        }
        let full = self.env.robot().action_dim();
        if a.len() == 4 && full == 7 {
            vec![a[0], a[1], a[2], 0.0, 0.0, 0.0, a[3]]
        } else {
            a
        }
    }

    /// The robot's vertical action that moves the tool toward `height` (m)
    /// in this environment step, as far as one step's bound allows.
    fn toward_height(&self, height: f64) -> f64 {
        let robot = self.env.robot();
        let dz = height - robot.ee_pose(self.env.world()).position[2];
        robot.action_for(&EeCommand { translation: [0.0, 0.0, dz], rotation: [0.0; 3], close: false })[2]
    }

    /// Applies `action` for `action_repeat` environment steps.
    pub fn step(&mut self, action: &[f32]) -> Result<StepOut> {
        self.step_with(action, &mut |_, _, _| Ok(()))
    }

    /// `step`, calling `after` after every environment step with the env,
    /// the full action applied and the step's info (`collect --policy
    /// checkpoint` records the episode there).
    pub fn step_with(&mut self, action: &[f32], after: &mut AfterStep) -> Result<StepOut> {
        if action.len() != self.action_dim {
            bail!("an action of {} numbers, the policy's action has {}", action.len(), self.action_dim);
        }
        let mut full = self.full_action(action);
        let height = self.cfg.height_target.map(|range| target_height(range, action[2] as f64));
        self.decide(&mut |me: &FlowEnv| {
            // The height is the decision's; the step toward it is each step's.
            if let Some(height) = height {
                full[2] = me.toward_height(height);
            }
            full.clone()
        }, after)
    }

    /// One decision of the scripted expert `expert` (`rl.demo_episodes`):
    /// it acts at every environment step of the action repeat, as it does
    /// alone, and the decision is recorded as the policy's action whose
    /// repeat moves the tool as far (the mean of its translations, its last
    /// gripper command; the translation clipped to the policy's bound). With
    /// `action_space: position` the expert's rotation is not stored, as the
    /// policy's action holds it (pick-n-place's expert only holds its first orientation).
    pub fn expert_decision(&mut self, expert: &mut dyn crate::tasks::Expert) -> Result<(Vec<f32>, StepOut)> {
        if self.cfg.height_target.is_some() {
            bail!("rl.demo_episodes: the expert's decisions have no policy action under rl.height_target");
        }
        let mut applied: Vec<Vec<f64>> = Vec::new();
        let out = self.decide(&mut |me: &FlowEnv| {
            let a = me.env.expert_action(expert);
            applied.push(a.clone());
            a
        }, &mut |_, _, _| Ok(()))?;
        let full = self.env.robot().action_dim();
        let n = applied.len().max(1) as f64;
        let mean = |i: usize| applied.iter().map(|a| a[i]).sum::<f64>() / n;
        let last_grip = applied.last().map_or(-1.0, |a| a[full - 1]);
        let scale = self.cfg.action_scale;
        let mut action: Vec<f32> = (0..self.action_dim - 1).map(|i| (mean(i) / if i < 3 { scale } else { 1.0 }).clamp(-1.0, 1.0) as f32).collect();
        action.push(if last_grip > 0.0 { 1.0 } else { -1.0 });
        Ok((action, out))
    }

    /// Runs one decision: `action_repeat` environment steps (fewer at the
    /// time limit or a terminal state), each with the full robot action
    /// `next` gives for the state then, the reward summed over them.
    fn decide(&mut self, next: &mut dyn FnMut(&FlowEnv) -> Vec<f64>, after: &mut AfterStep) -> Result<StepOut> {
        let mut terms = RewardTerms::default();
        let mut success = false;
        let mut terminal = false;
        let size = self.cfg.image_size as f64;
        let start = self.steps;
        for k in 0..self.cfg.action_repeat {
            if self.steps >= self.cfg.episode_steps {
                break;
            }
            let full = next(self);
            self.note_grip(&full);
            let info = self.env.step(&full)?;
            after(&mut self.env, &full, &info)?;
            self.steps += 1;
            let mut phase = self.as_paid(info.phase);
            self.tick(phase.subgoal);
            let last_inner = k + 1 == self.cfg.action_repeat || self.steps >= self.cfg.episode_steps;
            if self.learned.is_none() {
                self.now = self.tracked(Some(&self.now));
            } else if last_inner {
                self.now = self.track_learned()?;
            }
            let match_ = match &self.flow {
                Some(f) if self.cfg.reward == RewardKind::Genflow => r_delta(&self.observed_delta(), &f.delta(self.flow_frame(self.clock), size), self.cfg.reward_params.c),
                _ => 0.0,
            };
            // The opening only matters to the reaching term with `reach_open`.
            let opening = if self.cfg.reward_params.reach_open { self.env.robot().gripper_opening(self.env.world()) } else { 1.0 };
            success |= phase.success;
            phase.subgoal |= self.cfg.reward_params.latch_subgoal && self.latched;
            terms.add(&reward(self.cfg.reward, &self.cfg.reward_params, &phase, match_, opening));
            if self.cfg.end_on_failure && info.failed && !phase.success {
                terminal = true;
                break;
            }
        }
        let done = terminal || self.steps >= self.cfg.episode_steps;
        Ok(StepOut { obs: self.observe()?, terms, success, done, terminal, env_steps: self.steps - start })
    }

    fn normalised(&self, p: [f64; 2]) -> [f32; 2] {
        let s = self.cfg.image_size as f64;
        [(p[0] / s * 2.0 - 1.0) as f32, (p[1] / s * 2.0 - 1.0) as f32]
    }

    /// The policy's observation now.
    pub fn observe(&mut self) -> Result<Obs> {
        let progress = self.steps as f32 / self.cfg.episode_steps as f32;
        let robot: Vec<f32> = self.env.robot().proprio(self.env.world()).into_iter().map(|v| v as f32).collect();
        let size = self.cfg.image_size as f64;
        Ok(match self.cfg.obs {
            ObsKind::Flow => {
                let mut o = robot;
                o.extend(self.normalised(crate::flow::centroid(&self.now)));
                o.extend(self.observed_delta().to_vec().map(|v| v as f32));
                let ahead = self.flow_frame(self.clock + self.cfg.lookahead * self.cfg.action_repeat);
                match &self.flow {
                    Some(f) => {
                        o.extend(self.normalised(f.centroid(ahead)));
                        o.extend(f.delta(ahead, size).to_vec().map(|v| v as f32));
                    }
                    None => o.extend([0.0; 5]),
                }
                o.extend(self.centroid_3d.map(|v| v as f32));
                if self.cfg.tool_offset {
                    let tool = self.env.robot().ee_pose(self.env.world()).position;
                    o.extend((0..3).map(|i| ((tool[i] - self.centroid_3d[i]) * 10.0) as f32));
                }
                o.push(self.grip_command);
                o.push(progress);
                Obs::Vector(o)
            }
            ObsKind::Keypoints => {
                let mut o = Vec::with_capacity(3 * self.cfg.keypoints + robot.len() + 1);
                for i in 0..self.cfg.keypoints {
                    match self.now.get(i) {
                        Some(&p) => {
                            let inside = p[0] >= 0.0 && p[1] >= 0.0 && p[0] < size && p[1] < size;
                            o.extend(self.normalised(p));
                            o.push(inside as u8 as f32);
                        }
                        None => o.extend([0.0; 3]),
                    }
                }
                o.extend(robot);
                o.push(progress);
                Obs::Vector(o)
            }
            ObsKind::Pixels => {
                let r = self.pixels.as_mut().expect("a pixel renderer for pixel observations");
                let frame = self.env.render(r, false)?;
                let plane = frame.width * frame.height;
                let mut chw = vec![0u8; 3 * plane];
                for (i, px) in frame.rgb.chunks(3).enumerate() {
                    for c in 0..3 {
                        chw[c * plane + i] = px[c];
                    }
                }
                Obs::Pixels(chw)
            }
            ObsKind::State => {
                let mut o = robot;
                match self.env.state_obs() {
                    // Meta-World's own 39-D observation.
                    Some(v) => o = v.into_iter().map(|x| x as f32).collect(),
                    None => {
                        for pose in self.env.task().object_poses(self.env.world()) {
                            o.extend(pose.map(|v| v as f32));
                        }
                    }
                }
                o.push(progress);
                Obs::Vector(o)
            }
        })
    }

    /// The current frame with the generated keypoints at the matching flow
    /// frame (yellow) and the tracked keypoints (cyan) drawn on it.
    pub fn overlay_frame(&mut self) -> Result<Vec<u8>> {
        let frame = self.env.render(&mut self.renderer, false)?;
        let s = self.cfg.image_size as u32;
        let mut img = RgbImage::from_raw(s, s, frame.rgb).expect("S x S x 3");
        let r = (s as i32 / 128).max(1);
        if let Some(f) = &self.flow {
            for p in &f.tracks[self.flow_frame(self.clock)] {
                imageproc::drawing::draw_filled_circle_mut(&mut img, (p[0] as i32, p[1] as i32), r, Rgb([255, 220, 0]));
            }
        }
        for p in &self.now {
            imageproc::drawing::draw_filled_circle_mut(&mut img, (p[0] as i32, p[1] as i32), r, Rgb([0, 230, 255]));
        }
        Ok(img.into_raw())
    }
}
