//! Meta-World's Sawyer (`xyz_base`), driven as Meta-World v3 drives it: the
//! hand is welded to a mocap body; an action's xyz times 1/100 moves the
//! mocap (clipped to the hand limits), its orientation stays (1, 0, 1, 0),
//! and the gripper value a goes to the r_close/l_close actuators as (a, -a);
//! each action lasts frame_skip = 5 physics steps.

use nalgebra::Vector3;

use super::{clip_action, subtree, EeCommand, Pose, Robot, RobotKind};
use crate::sim::{SimError, World};

pub const ACTION_SCALE: f64 = 1.0 / 100.0;
pub const FRAME_SKIP: usize = 5;
const MOCAP_QUAT: [f64; 4] = [1.0, 0.0, 1.0, 0.0];
/// Meta-World's `_reset_hand`: 50 actions of holding the start pose, gripper open.
const RESET_HAND_STEPS: usize = 50;

/// The box the mocap (and so the hand) may move in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SawyerLimits {
    pub low: [f64; 3],
    pub high: [f64; 3],
}

impl Default for SawyerLimits {
    /// Meta-World's hand_low / hand_high for most tasks.
    fn default() -> Self {
        Self { low: [-0.5, 0.40, 0.05], high: [0.5, 1.0, 0.5] }
    }
}

pub struct Sawyer {
    limits: SawyerLimits,
    mocap: usize,
    hand: usize,
    right_claw: usize,
    left_claw: usize,
    right_tip: usize,
    left_tip: usize,
    pads: [usize; 2],
    /// Actuators on r_close and l_close.
    gripper: [usize; 2],
    arm_qpos: Vec<usize>,
    bodies: Vec<usize>,
}

impl Sawyer {
    pub fn new(world: &mut World, limits: SawyerLimits) -> Result<Self, SimError> {
        let mocap_body = world.body_id("mocap")?;
        let mocap = world.model().body_mocapid()[mocap_body];
        if mocap < 0 {
            return Err(SimError::UnknownName { kind: "mocap body", name: "mocap".into() });
        }
        let actuator_on = |world: &World, joint: &str| -> Result<usize, SimError> {
            let j = world.joint_id(joint)?;
            let m = world.model();
            (0..m.ffi().nu as usize)
                .find(|&a| m.actuator_trnid()[a][0] == j as i32)
                .ok_or_else(|| SimError::UnknownName { kind: "actuator on joint", name: joint.into() })
        };
        let gripper = [actuator_on(world, "r_close")?, actuator_on(world, "l_close")?];
        let arm_qpos = (0..7)
            .map(|i| world.joint_id(&format!("right_j{i}")).map(|j| world.joint_qpos_addr(j)))
            .collect::<Result<_, _>>()?;
        let base = world.root_body(world.body_id("hand")?);
        let robot = Self {
            limits,
            mocap: mocap as usize,
            hand: world.body_id("hand")?,
            right_claw: world.body_id("rightclaw")?,
            left_claw: world.body_id("leftclaw")?,
            right_tip: world.site_id("rightEndEffector")?,
            left_tip: world.site_id("leftEndEffector")?,
            pads: [world.geom_id("leftpad_geom")?, world.geom_id("rightpad_geom")?],
            gripper,
            arm_qpos,
            bodies: subtree(world, base),
        };
        robot.reset_mocap_welds(world, mocap_body);
        Ok(robot)
    }

    /// Meta-World's `reset_mocap_welds`, with its meaning rather than its
    /// 11-number array (MuJoCo 3.17 has 12): zero anchor, identity relative
    /// pose (quaternion written as (-1, 0, 0, 0)), torque scale 5.
    fn reset_mocap_welds(&self, world: &mut World, mocap_body: usize) {
        let m = world.model();
        let welds: Vec<usize> = (0..m.ffi().neq as usize)
            .filter(|&e| {
                m.eq_type()[e] == mujoco_rs::mujoco_c::mjtEq::mjEQ_WELD
                    && (m.eq_obj1id()[e] as usize == mocap_body || m.eq_obj2id()[e] as usize == mocap_body)
            })
            .collect();
        for e in welds {
            let d = world.equality_data_mut(e);
            d[0..6].fill(0.0);
            d[6..10].copy_from_slice(&[-1.0, 0.0, 0.0, 0.0]);
            d[10] = 5.0;
        }
    }

    pub fn limits(&self) -> SawyerLimits {
        self.limits
    }

    /// The mocap target position.
    pub fn mocap_pos(&self, world: &World) -> [f64; 3] {
        world.data().mocap_pos()[self.mocap]
    }

    /// Midpoint of the two finger tips (Meta-World's `tcp_center`).
    pub fn tcp_center(&self, world: &World) -> [f64; 3] {
        let (r, l) = (world.site_pos(self.right_tip), world.site_pos(self.left_tip));
        [(r[0] + l[0]) / 2.0, (r[1] + l[1]) / 2.0, (r[2] + l[2]) / 2.0]
    }

    /// Meta-World's normalised finger distance (obs[3]).
    pub fn gripper_distance(&self, world: &World) -> f64 {
        let (r, l) = (Vector3::from(world.body_pos(self.right_claw)), Vector3::from(world.body_pos(self.left_claw)));
        ((r - l).norm() / 0.1).clamp(0.0, 1.0)
    }

    fn set_mocap(&self, world: &mut World, pos: [f64; 3]) {
        let d = world.data_mut();
        d.mocap_pos_mut()[self.mocap] = pos;
        d.mocap_quat_mut()[self.mocap] = MOCAP_QUAT;
    }

    fn run(&self, world: &mut World, grip: f64) -> Result<(), SimError> {
        let ctrl = world.data_mut().ctrl_mut();
        ctrl[self.gripper[0]] = grip;
        ctrl[self.gripper[1]] = -grip;
        world.step(FRAME_SKIP)
    }

    fn pad_contacts(&self, world: &World, body: usize) -> [bool; 2] {
        let mut hit = [false; 2];
        for c in world.contacts() {
            for (k, &pad) in self.pads.iter().enumerate() {
                let (g1, g2) = (c.geom[0], c.geom[1]);
                let other = if g1 == pad as i32 { g2 } else if g2 == pad as i32 { g1 } else { continue };
                if other >= 0 && world.geom_body(other as usize) == body {
                    hit[k] = true;
                }
            }
        }
        hit
    }
}

impl Robot for Sawyer {
    fn kind(&self) -> RobotKind {
        RobotKind::Sawyer
    }
    fn action_dim(&self) -> usize {
        4
    }
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; 4], vec![1.0; 4])
    }
    fn action_names(&self) -> Vec<&'static str> {
        vec!["dx", "dy", "dz", "grip"]
    }
    fn control_period(&self, world: &World) -> f64 {
        FRAME_SKIP as f64 * world.timestep()
    }

    fn reset(&mut self, world: &mut World, ee_start: Option<[f64; 3]>) -> Result<(), SimError> {
        let start = ee_start.unwrap_or([0.0, 0.6, 0.2]);
        for _ in 0..RESET_HAND_STEPS {
            self.set_mocap(world, start);
            self.run(world, -1.0)?;
        }
        Ok(())
    }

    fn apply_action(&mut self, world: &mut World, action: &[f64]) -> Result<(), SimError> {
        let (lo, hi) = self.action_bounds();
        let a = clip_action(action, &lo, &hi)?;
        let cur = self.mocap_pos(world);
        let mut next = [0.0; 3];
        for i in 0..3 {
            next[i] = (cur[i] + a[i] * ACTION_SCALE).clamp(self.limits.low[i], self.limits.high[i]);
        }
        self.set_mocap(world, next);
        self.run(world, a[3])
    }

    fn proprio(&self, world: &World) -> Vec<f64> {
        let mut out = world.body_pos(self.hand).to_vec();
        out.push(self.gripper_distance(world));
        let q = world.data().qpos();
        out.extend(self.arm_qpos.iter().map(|&i| q[i]));
        out
    }

    fn ee_pose(&self, world: &World) -> Pose {
        Pose { position: Vector3::from(self.tcp_center(world)), rotation: world.body_rotation(self.hand) }
    }

    fn gripper_opening(&self, world: &World) -> f64 {
        self.gripper_distance(world)
    }

    fn touched_bodies(&self, world: &World) -> Vec<usize> {
        world.bodies_touching(&self.bodies)
    }

    /// Both finger pads touch the body (Meta-World's `touching_object` on each pad).
    fn is_grasping(&self, world: &World, body: usize) -> bool {
        self.pad_contacts(world, body) == [true, true]
    }

    fn bodies(&self) -> &[usize] {
        &self.bodies
    }

    fn action_for(&self, command: &EeCommand) -> Vec<f64> {
        let mut a: Vec<f64> = command.translation.iter().map(|d| (d / ACTION_SCALE).clamp(-1.0, 1.0)).collect();
        a.push(if command.close { 1.0 } else { -1.0 });
        a
    }
}

