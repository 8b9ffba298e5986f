//! A per-decision record of evaluation episodes (`genflow eval --trace`):
//! what the policy commanded and what the tool and the object did, so that a
//! failure ("knocked over", "never grasped") can be seen step by step
//! instead of guessed from a GIF.

use serde::Serialize;

use super::{FlowEnv, RewardTerms};

/// One row per agent decision (and one at the reset, with no action): its
/// parts side by side, one CSV column per field of each part.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceRow {
    pub step: TraceStep,
    pub decision: TraceDecision,
    pub tool: TraceTool,
    pub phase: TracePhase,
    pub object: TraceObject,
}

/// Which episode, and how far into it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TraceStep {
    pub episode: usize,
    /// Environment steps taken in the episode so far.
    pub env_step: usize,
}

/// The policy's translation and gripper command, in units of the action
/// bound (the rotations of a full action are left out), and what the decision
/// was paid, term by term (summed over its environment steps). All empty at
/// the reset.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TraceDecision {
    pub act_x: Option<f32>,
    pub act_y: Option<f32>,
    pub act_z: Option<f32>,
    pub act_grip: Option<f32>,
    pub reward_reach: Option<f64>,
    pub reward_subgoal: Option<f64>,
    pub reward_flow: Option<f64>,
    pub reward_success: Option<f64>,
}

/// The tool centre point (m) and the gripper (0 closed, 1 open).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TraceTool {
    pub tool_x: f64,
    pub tool_y: f64,
    pub tool_z: f64,
    pub opening: f64,
}

/// The task's tests now.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TracePhase {
    /// The robot touches the task's first object.
    pub touching: bool,
    /// The sub-goal (grasp or contact) holds now, and has held at some step
    /// of the episode.
    pub subgoal: bool,
    pub subgoal_seen: bool,
    pub success: bool,
}

/// The task's first object, where the task wants it, and how far the tool is
/// from it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TraceObject {
    /// Its body (m), and the world z of the body's z axis (1 upright, 0 on
    /// its side).
    pub object_x: f64,
    pub object_y: f64,
    pub object_z: f64,
    pub object_upright: f64,
    /// Its orientation (w, x, y, z).
    pub object_qw: f64,
    pub object_qx: f64,
    pub object_qy: f64,
    pub object_qz: f64,
    /// Pick-n-place: the plate's centre; NaN where the task has no one place (m).
    pub goal_x: f64,
    pub goal_y: f64,
    pub goal_z: f64,
    /// Tool to grasp or contact point (m), the distance the reward's reach term reads.
    pub d_grip: f64,
}

/// Flat: the csv crate writes a tuple of structs as one row with every
/// field's header (it cannot flatten nested struct fields).
impl Serialize for TraceRow {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        (&self.step, &self.decision, &self.tool, &self.phase, &self.object).serialize(s)
    }
}

impl TraceRow {
    /// The state of `env` after a decision (its action and reward terms;
    /// None: just reset).
    pub fn of(env: &FlowEnv, episode: usize, decision: Option<(&[f32], &RewardTerms)>) -> Self {
        let action = decision.map(|d| d.0);
        let terms = decision.map(|d| d.1);
        let (world, robot, task) = (env.env.world(), env.env.robot(), env.env.task());
        let tool = robot.ee_pose(world).position;
        let object = task.object_bodies().first().copied();
        let (pos, upright, quat) = match object {
            Some(b) => (world.body_pos(b), world.body_mat(b)[8], world.body_quat(b)),
            None => ([f64::NAN; 3], f64::NAN, [f64::NAN; 4]),
        };
        let goal = task.goal_position(world).unwrap_or([f64::NAN; 3]);
        let touching = object.is_some_and(|b| robot.touched_bodies(world).contains(&b));
        let phase = env.env.phase();
        let a = |i: usize| action.and_then(|a| a.get(i).copied());
        let grip = action.and_then(|a| a.last().copied());
        Self {
            step: TraceStep { episode, env_step: env.env.steps() },
            decision: TraceDecision {
                act_x: a(0),
                act_y: a(1),
                act_z: a(2),
                act_grip: grip,
                reward_reach: terms.map(|t| t.reach),
                reward_subgoal: terms.map(|t| t.subgoal),
                reward_flow: terms.map(|t| t.flow),
                reward_success: terms.map(|t| t.success),
            },
            tool: TraceTool { tool_x: tool.x, tool_y: tool.y, tool_z: tool.z, opening: robot.gripper_opening(world) },
            phase: TracePhase { touching, subgoal: phase.subgoal, subgoal_seen: env.subgoal_seen(), success: phase.success },
            object: TraceObject {
                object_x: pos[0],
                object_y: pos[1],
                object_z: pos[2],
                object_upright: upright,
                object_qw: quat[0],
                object_qx: quat[1],
                object_qy: quat[2],
                object_qz: quat[3],
                goal_x: goal[0],
                goal_y: goal[1],
                goal_z: goal[2],
                d_grip: phase.d_grip,
            },
        }
    }
}
