//! An environment: one task on one robot, seen from the task's camera.
//! `reset` draws an initial condition from a seed; `step` applies one
//! action for one control period and reports the phase signals.

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::robots::{Robot, RobotKind, Sawyer, Sphere, Ur5};
use crate::sim::{Camera, Frame, Renderer, Segmentation, World};
use crate::tasks::{self, Expert, ExpertNoise, Init, Phase, Task, TaskSpec};

mod check;
mod expert_video;
mod rollout;
pub use check::{check, ActingPolicy, CheckSummary};
pub use expert_video::{expert_video, ExpertVideo};
pub use rollout::{rollout, RolloutSummary, Start};

/// Which action dimensions the policy drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// Every dimension of the robot's action (UR5: 6-D end-effector displacement + gripper).
    Full,
    /// Translation and gripper only; rotations held at zero (4-D, like Meta-World's).
    Position,
}

impl ActionSpace {
    /// Whether dimension `i` of a robot action of `dim` numbers is driven
    /// by a policy in this space (every robot's action starts with xyz and
    /// ends with the gripper).
    pub fn drives(self, i: usize, dim: usize) -> bool {
        match self {
            ActionSpace::Full => true,
            ActionSpace::Position => i < 3 || i + 1 == dim,
        }
    }
}

/// What one step reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    pub phase: Phase,
    /// The episode is over: success or the step limit.
    pub done: bool,
    /// Physics that went wrong in this step (contact failures a learner
    /// cannot be blamed for).
    pub mishap: Mishap,
    /// The task can no longer succeed (`Task::failed`: the mug knocked
    /// over). The episode goes on unless `rl.end_on_failure` ends it.
    pub failed: bool,
}

/// Signs that contact physics broke in a step: an object pressed into
/// what it rests on, or thrown faster than the robot can move it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Mishap {
    /// An object geom penetrates a geom of the scene (not of the robot) by
    /// more than `SUNK_DEPTH`: pushed into the table, a wall or another object.
    pub sunk: bool,
    /// An object body moved faster than `LAUNCH_SPEED` over the step.
    pub launched: bool,
}

impl Mishap {
    pub fn any(self) -> bool {
        self.sunk || self.launched
    }
}

/// Penetration (metres) past which a contact counts as going through:
/// MuJoCo's soft contacts settle at a few millimetres under heavy load.
pub const SUNK_DEPTH: f64 = 0.01;
/// Object speed (m/s, averaged over one control period) that counts as a
/// launch: twice the fastest the UR5's tool moves (3 cm per 0.1 s) and
/// far above what any expert produces when carrying (measured in
/// docs/design/ur5-arm.md).
pub const LAUNCH_SPEED: f64 = 0.6;

pub struct Env {
    world: World,
    robot: Box<dyn Robot>,
    task: Box<dyn Task>,
    camera: usize,
    steps: usize,
    init: Init,
    /// The previous step's state (Meta-World's frame stack), for tasks with one.
    prev_state: Option<[f64; 18]>,
    /// Object body positions after the last step (for `Mishap::launched`).
    object_pos: Vec<[f64; 3]>,
}

impl Env {
    pub fn new(task: &str, robot: RobotKind) -> Result<Self> {
        let spec = find_task(task)?;
        if !spec.robots.contains(&robot) {
            let names: Vec<_> = spec.robots.iter().map(|r| r.name()).collect();
            bail!("task '{task}' has no '{robot}' version (it runs on: {})", names.join(", "));
        }
        let mut world = World::from_file((spec.scene)(robot))?;
        let task = (spec.build)(&world, robot)?;
        let robot: Box<dyn Robot> = match robot {
            RobotKind::Sphere => Box::new(Sphere::new(&world)?),
            RobotKind::Ur5 => Box::new(Ur5::new(&world)?),
            RobotKind::Sawyer => Box::new(Sawyer::new(&mut world, task.sawyer_limits().unwrap_or_default())?),
        };
        let camera = world.camera_id(task.camera())?;
        Ok(Self { world, robot, task, camera, steps: 0, init: Init::default(), prev_state: None, object_pos: Vec::new() })
    }

    pub fn spec(&self) -> &'static TaskSpec {
        self.task.spec()
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }
    pub fn robot(&self) -> &dyn Robot {
        self.robot.as_ref()
    }
    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }
    pub fn camera_id(&self) -> usize {
        self.camera
    }
    /// Renders and projects through the scene's camera `name` from now on.
    pub fn use_camera(&mut self, name: &str) -> Result<()> {
        self.camera = self.world.camera_id(name)?;
        Ok(())
    }
    pub fn steps(&self) -> usize {
        self.steps
    }
    pub fn init(&self) -> &Init {
        &self.init
    }
    pub fn max_steps(&self) -> usize {
        self.task.spec().max_steps
    }

    /// Resets to an initial condition drawn with `seed`.
    pub fn reset(&mut self, seed: u64) -> Result<Phase> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let init = self.task.sample_init(&mut rng);
        self.reset_to(&init)
    }

    /// Resets to an explicit initial condition.
    pub fn reset_to(&mut self, init: &Init) -> Result<Phase> {
        self.world.reset();
        self.task.apply_init(&mut self.world, init).context("initial condition")?;
        let start = self.task.ee_start();
        self.robot.reset(&mut self.world, start)?;
        self.task.after_robot_reset(&mut self.world, init).context("initial condition")?;
        self.world.forward();
        self.prev_state = self.current_state();
        self.object_pos = self.object_positions();
        self.steps = 0;
        self.init = init.clone();
        Ok(self.phase())
    }

    pub fn step(&mut self, action: &[f64]) -> Result<StepInfo> {
        let before = self.current_state();
        self.robot.apply_action(&mut self.world, action)?;
        self.prev_state = before;
        self.world.forward();
        self.steps += 1;
        let phase = self.phase();
        let mishap = self.mishap();
        let failed = self.task.failed(&self.world, self.robot.as_ref());
        Ok(StepInfo { phase, done: phase.success || self.steps >= self.max_steps(), mishap, failed })
    }

    fn object_positions(&self) -> Vec<[f64; 3]> {
        self.task.object_bodies().iter().map(|&b| self.world.body_pos(b)).collect()
    }

    /// This step's mishaps; moves the launch reference to the new positions.
    fn mishap(&mut self) -> Mishap {
        let now = self.object_positions();
        let period = self.robot.control_period(&self.world).max(1e-9);
        let speed = now
            .iter()
            .zip(&self.object_pos)
            .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() / period)
            .fold(0.0, f64::max);
        let launched = speed > LAUNCH_SPEED;
        let objects = self.task.object_bodies();
        let robot = self.robot.bodies();
        let body = |g: i32| (g >= 0).then(|| self.world.geom_body(g as usize));
        let is_object = |g: i32| body(g).is_some_and(|b| objects.contains(&b));
        // Only against the scene: a light object pressed into the robot's own
        // hand (the sphere's weld grasp presses on it) is not a sunk object.
        let is_robot = |g: i32| body(g).is_some_and(|b| robot.contains(&b));
        let mut sunk = false;
        for c in self.world.contacts() {
            let (a, b) = (c.geom[0], c.geom[1]);
            if ((is_object(a) && !is_robot(b)) || (is_object(b) && !is_robot(a))) && c.dist < -SUNK_DEPTH {
                sunk = true;
                tracing::debug!(geom1 = c.geom[0], geom2 = c.geom[1], depth = -c.dist, step = self.steps, "object pressed into a surface");
            }
        }
        if launched {
            tracing::debug!(step = self.steps, speed, from = ?self.object_pos, to = ?now, "object launched");
        }
        self.object_pos = now;
        Mishap { sunk, launched }
    }

    fn current_state(&self) -> Option<[f64; 18]> {
        self.task.state_obs(&self.world, self.robot.as_ref()).map(|s| s.current)
    }

    /// Meta-World's 39-D state observation (this step's 18 numbers, the
    /// previous step's 18, the goal), for tasks that have one.
    pub fn state_obs(&self) -> Option<Vec<f64>> {
        let s = self.task.state_obs(&self.world, self.robot.as_ref())?;
        let prev = self.prev_state.unwrap_or(s.current);
        Some(s.current.iter().chain(prev.iter()).chain(s.goal.iter()).copied().collect())
    }

    pub fn phase(&self) -> Phase {
        self.task.phase(&self.world, self.robot.as_ref())
    }

    /// `Task::released` now.
    pub fn released(&self) -> bool {
        self.task.released(&self.world, self.robot.as_ref())
    }

    /// The task's scripted expert for this robot.
    pub fn expert(&self, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        self.task.expert(self.robot.kind(), noise, seed)
    }

    /// The next action of `expert` in the current state.
    pub fn expert_action(&self, expert: &mut dyn Expert) -> Vec<f64> {
        expert.act(&self.world, self.robot.as_ref())
    }

    /// A renderer for this scene at `size` x `size` pixels.
    pub fn renderer(&self, size: usize) -> Result<Renderer> {
        Ok(Renderer::new(&self.world, size, size)?)
    }

    /// A renderer for this scene at `size` x `size` pixels drawing at `quality`.
    pub fn renderer_with(&self, size: usize, quality: crate::sim::RenderQuality) -> Result<Renderer> {
        Ok(Renderer::with_quality(&self.world, size, size, quality)?)
    }

    pub fn render(&mut self, renderer: &mut Renderer, with_depth: bool) -> Result<Frame> {
        Ok(renderer.render(&mut self.world, self.camera, with_depth)?)
    }

    pub fn segment(&mut self, renderer: &mut Renderer) -> Result<Segmentation> {
        Ok(renderer.segment(&mut self.world, self.camera)?)
    }

    /// The task camera's model at a renderer's resolution.
    pub fn camera(&self, width: usize, height: usize) -> Camera {
        Camera::of(&self.world, self.camera, width, height)
    }
}

pub fn find_task(name: &str) -> Result<&'static TaskSpec> {
    tasks::find(name).with_context(|| {
        let names: Vec<_> = tasks::registry().iter().map(|t| t.name).collect();
        format!("unknown task '{name}' (known: {})", names.join(", "))
    })
}
