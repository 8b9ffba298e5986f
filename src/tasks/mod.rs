//! The tasks: scene, reset distribution, success, phase signals for the
//! reward, text description and a scripted expert. One file per task;
//! `registry()` lists them all.

mod expert;
mod metaworld;
pub mod opening;
mod pick_n_place;
pub mod pouring;
pub mod folding;
pub mod pivoting;

pub use expert::{Expert, ExpertNoise, Waypoint};

use crate::robots::{Robot, RobotKind};
use crate::sim::{SimError, World};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Domain {
    Im2Flow2Act,
    MetaWorld,
    Genflow,
}

impl Domain {
    pub fn name(self) -> &'static str {
        match self {
            Domain::Im2Flow2Act => "im2flow2act",
            Domain::MetaWorld => "metaworld",
            Domain::Genflow => "genflow",
        }
    }
}

/// The fixed facts of a task, and how to build it on a loaded scene.
pub struct TaskSpec {
    pub name: &'static str,
    pub domain: Domain,
    pub robots: &'static [RobotKind],
    /// The text condition of the flow model.
    pub description: &'static str,
    /// Longest episode, in control steps.
    pub max_steps: usize,
    /// The MJCF scene of this task on `robot`.
    pub scene: fn(RobotKind) -> PathBuf,
    pub build: fn(&World, RobotKind) -> Result<Box<dyn Task>, SimError>,
}

/// All tasks genflow has, in a stable order.
pub fn registry() -> &'static [TaskSpec] {
    static TASKS: [TaskSpec; 10] = [
        pick_n_place::SPEC, opening::SPEC,
        // Meta-World v3 (src/tasks/metaworld)
        metaworld::ASSEMBLY,
        metaworld::COFFEE_PUSH,
        metaworld::DOOR_CLOSE,
        metaworld::LEVER_PULL,
        metaworld::STICK_PULL,
        pouring::SPEC,
        folding::SPEC,
        pivoting::SPEC,
    ];
    &TASKS
}

pub fn find(name: &str) -> Option<&'static TaskSpec> {
    registry().iter().find(|t| t.name == name)
}

/// An initial condition: named object and goal positions (metres, world
/// frame). Seeded resets draw one; `envs rollout --init` reads one from YAML.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Init {
    pub positions: BTreeMap<String, [f64; 3]>,
}

impl Init {
    /// An initial condition from (name, position) pairs.
    pub fn of<const N: usize>(positions: [(&str, [f64; 3]); N]) -> Init {
        Init { positions: positions.into_iter().map(|(name, p)| (name.to_string(), p)).collect() }
    }

    /// Draws two objects' positions until they stand at least `min` apart in
    /// the plane: the rejection sampling of Meta-World's and Im2Flow2Act's resets.
    pub fn two_apart(rng: &mut ChaCha8Rng, names: [&str; 2], min: f64, draw: impl Fn(&mut ChaCha8Rng) -> [[f64; 3]; 2]) -> Init {
        loop {
            let [a, b] = draw(rng);
            if expert::dist_xy(a, b) >= min {
                return Init::of([(names[0], a), (names[1], b)]);
            }
        }
    }

    pub fn get(&self, name: &str) -> Result<[f64; 3], SimError> {
        self.positions.get(name).copied().ok_or_else(|| SimError::UnknownName { kind: "initial position", name: name.into() })
    }
}

/// Signals the phase reward reads (docs/design/tasks.md): distance from the gripper
/// to the grasp or contact point, whether the sub-goal (grasp or contact)
/// holds, and whether the task is complete.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Phase {
    pub d_grip: f64,
    pub subgoal: bool,
    pub success: bool,
}

/// One step of Meta-World's state: hand (3), finger distance (1), the
/// objects' positions and quaternions padded to 14; and the goal (3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateObs {
    pub current: [f64; 18],
    pub goal: [f64; 3],
}

/// Where the tool starts in the tabletop scenes (pick-n-place, pouring,
/// folding): over the middle of the table, 25 cm up.
pub const TABLETOP_TOOL_START: [f64; 3] = [0.45, 0.0, 0.25];

pub trait Task: Send {
    fn spec(&self) -> &'static TaskSpec;
    /// Draws an initial condition from the task's reset distribution.
    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init;
    /// Places objects and goals as `init` says (after `World::reset`).
    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError>;
    /// Where the end effector starts, if the task fixes it.
    fn ee_start(&self) -> Option<[f64; 3]>;
    /// Bodies of the manipulated object(s): segmentation, boxes, keypoints.
    fn object_bodies(&self) -> &[usize];
    /// Poses of the task's objects (body position and quaternion).
    fn object_poses(&self, world: &World) -> Vec<[f64; 7]> {
        self.object_bodies()
            .iter()
            .map(|&b| {
                let (p, q) = (world.body_pos(b), world.body_quat(b));
                [p[0], p[1], p[2], q[0], q[1], q[2], q[3]]
            })
            .collect()
    }
    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase;
    /// Where the object is to end, where the task has one place for it
    /// (pick-n-place: the plate's centre), for `eval --trace`.
    fn goal_position(&self, _world: &World) -> Option<[f64; 3]> {
        None
    }
    /// The parts of the success test that fail now, by name (for `genflow
    /// eval`'s account of failed episodes); empty where the task does not
    /// break its test down.
    fn unmet(&self, _world: &World, _robot: &dyn Robot) -> Vec<&'static str> {
        Vec::new()
    }
    /// Whether the robot has let go of the task's objects, for the stricter
    /// success test that also asks for the release (`rl.require_release`,
    /// counted by `eval`); true where the task's own test settles it.
    fn released(&self, _world: &World, _robot: &dyn Robot) -> bool {
        true
    }
    /// Whether the episode can no longer succeed whatever the robot does
    /// (pick-n-place: the mug knocked over), for `rl.end_on_failure`; false
    /// where the task has no such state.
    fn failed(&self, _world: &World, _robot: &dyn Robot) -> bool {
        false
    }
    /// A scripted expert for this task on this robot.
    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert>;
    /// The camera the task is seen from.
    fn camera(&self) -> &'static str {
        "overview"
    }
    /// Places what must be placed after the robot's reset (Meta-World sets
    /// its free objects and hinges after the hand reset).
    fn after_robot_reset(&mut self, _world: &mut World, _init: &Init) -> Result<(), SimError> {
        Ok(())
    }
    /// The Sawyer's hand limits, where the task sets its own.
    fn sawyer_limits(&self) -> Option<crate::robots::SawyerLimits> {
        None
    }
    /// Meta-World's state observation without its frame stack (the
    /// environment stacks it into 39 numbers); None for other tasks.
    fn state_obs(&self, _world: &World, _robot: &dyn Robot) -> Option<StateObs> {
        None
    }
}

/// Path of a file in Meta-World's assets, unpacked by `scripts/setup.sh`
/// (override the folder with GENFLOW_METAWORLD_ASSETS).
pub fn metaworld_asset(rel: &str) -> PathBuf {
    let dir = std::env::var_os("GENFLOW_METAWORLD_ASSETS").map(PathBuf::from).unwrap_or_else(|| {
        let deps = option_env!("GENFLOW_DEPS_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".deps"));
        deps.join("metaworld/assets")
    });
    dir.join(rel)
}

/// Path of a file under the crate's `assets/` folder.
pub fn asset(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets").join(rel)
}
