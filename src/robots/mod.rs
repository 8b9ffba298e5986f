//! The embodiments, all behind one trait: the floating sphere hand, the
//! UR5 arm with a parallel-jaw gripper (inverse kinematics), and
//! Meta-World's Sawyer (mocap-driven, as Meta-World drives it).

mod ik;
mod sawyer;
mod sphere;
mod ur5;

pub use ik::{IkReport, IkSolver};
pub use sawyer::{Sawyer, SawyerLimits};
pub use sphere::Sphere;
pub use ur5::{start_rotation as ur5_start_rotation, Ur5};

use crate::sim::{SimError, World};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The robots genflow knows, by the names the CLI uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RobotKind {
    Sphere,
    Ur5,
    Sawyer,
}

impl RobotKind {
    pub const ALL: [RobotKind; 3] = [RobotKind::Sphere, RobotKind::Ur5, RobotKind::Sawyer];
    pub fn name(self) -> &'static str {
        match self {
            RobotKind::Sphere => "sphere",
            RobotKind::Ur5 => "ur5",
            RobotKind::Sawyer => "sawyer",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == s)
    }
}

impl std::fmt::Display for RobotKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An end-effector pose in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

/// A robot-independent Cartesian command that scripted experts speak: a
/// displacement of the end effector (metres, radians as a rotation vector
/// in the world frame) for one control period, and whether to close the
/// gripper. Each robot turns it into its own action.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EeCommand {
    pub translation: [f64; 3],
    pub rotation: [f64; 3],
    pub close: bool,
}

/// What every embodiment offers to tasks, environments and experts.
pub trait Robot: Send {
    fn kind(&self) -> RobotKind;
    /// Size of the action vector and its per-dimension bounds.
    fn action_dim(&self) -> usize;
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// Names of the action dimensions, for plots and dumps.
    fn action_names(&self) -> Vec<&'static str>;
    /// Wall time of one control period (one `apply_action`).
    fn control_period(&self, world: &World) -> f64;
    /// Puts the robot at its initial pose (`ee_start` where the task gives one).
    fn reset(&mut self, world: &mut World, ee_start: Option<[f64; 3]>) -> Result<(), SimError>;
    /// Applies one action for one control period, stepping the physics.
    fn apply_action(&mut self, world: &mut World, action: &[f64]) -> Result<(), SimError>;
    /// Proprioceptive state (joint positions and velocities, gripper).
    fn proprio(&self, world: &World) -> Vec<f64>;
    fn ee_pose(&self, world: &World) -> Pose;
    /// Gripper opening in [0, 1]: 1 fully open, 0 closed.
    fn gripper_opening(&self, world: &World) -> f64;
    /// Bodies the gripper (fingers or hand) touches now.
    fn touched_bodies(&self, world: &World) -> Vec<usize>;
    /// Whether the robot holds `body` (grasped, not merely touching).
    fn is_grasping(&self, world: &World, body: usize) -> bool;
    /// Bodies that belong to the robot (for segmentation filters).
    fn bodies(&self) -> &[usize];
    /// Turns an expert's Cartesian command into this robot's action.
    fn action_for(&self, command: &EeCommand) -> Vec<f64>;
}

/// Clamps `action` into the bounds, after checking its length.
pub(crate) fn clip_action(action: &[f64], low: &[f64], high: &[f64]) -> Result<Vec<f64>, SimError> {
    if action.len() != low.len() {
        return Err(SimError::BadAction { expected: low.len(), got: action.len() });
    }
    Ok(action
        .iter()
        .zip(low.iter().zip(high))
        .map(|(&a, (&l, &h))| if a.is_finite() { a.clamp(l, h) } else { 0.0 })
        .collect())
}

/// All bodies in the subtree rooted at `root` (inclusive).
pub(crate) fn subtree(world: &World, root: usize) -> Vec<usize> {
    let parents = world.model().body_parentid();
    (0..parents.len())
        .filter(|&b| {
            let mut cur = b;
            loop {
                if cur == root {
                    return true;
                }
                if cur == 0 {
                    return false;
                }
                cur = parents[cur] as usize;
            }
        })
        .collect()
}
