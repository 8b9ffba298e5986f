//! The UR5 with a parallel-jaw gripper: joint position actuators; actions
//! are end-effector displacements (xyz + rotation vector) and a gripper
//! command, interpolated over the control period and turned into joint
//! targets by damped least-squares IK.

use nalgebra::{UnitQuaternion, Vector3};

use super::{clip_action, subtree, EeCommand, IkSolver, Pose, Robot, RobotKind};
use crate::sim::{SimError, World};

pub const JOINTS: [&str; 6] =
    ["ur5_shoulder_pan", "ur5_shoulder_lift", "ur5_elbow", "ur5_wrist_1", "ur5_wrist_2", "ur5_wrist_3"];
/// Home configuration (the joints' `ref`, so also qpos0): tool centre point
/// at (0.45, 0, 0.25), pointing straight down, elbow up. Kept to the
/// digit (one value is -pi/2 to seven places): a change moves the home pose
/// and so every collected episode.
#[allow(clippy::approx_constant)]
pub const HOME: [f64; 6] = [1.3257971, -1.6725413, 1.8640504, -1.7623054, -1.5707963, -1.8157955];
/// Largest tool displacement per control period (action 1.0), metres.
pub const MAX_TRANSLATION: f64 = 0.03;
/// Largest tool rotation per control period (action 1.0), radians.
pub const MAX_ROTATION: f64 = 0.15;
/// Control period, seconds (Im2Flow2Act interpolates each action over 0.1 s).
pub const CONTROL_PERIOD: f64 = 0.1;
/// IK solves per control period along the interpolated path.
const WAYPOINTS: usize = 5;
/// Largest IK residual (m, rad) of a waypoint the arm follows.
const IK_ACCEPT_POSITION: f64 = 0.002;
const IK_ACCEPT_ROTATION: f64 = 0.02;
/// Box the commanded tool position stays in (world frame). The floor keeps
/// the fingertips (2.5 cm past the tool centre point) 2 mm above the table
/// top, so a command can never press the fingers into the table.
const WORKSPACE_LOW: [f64; 3] = [0.15, -0.55, 0.027];
const WORKSPACE_HIGH: [f64; 3] = [0.95, 0.55, 0.6];
/// Farthest the commanded tool position may lead the measured one before
/// an action is added, metres. In free motion the servos track within a
/// few millimetres, so this never binds there; against a contact it stops
/// the command from winding up (each blocked action would otherwise push
/// the target, and the force, further).
const MAX_LEAD: f64 = 0.01;
/// The same bound for the orientation, radians.
const MAX_LEAD_ROTATION: f64 = 0.1;
/// A finger grips where the contact normal is within 45 degrees of the
/// closing axis (cos 45 degrees).
const GRIP_NORMAL_COS: f64 = std::f64::consts::FRAC_1_SQRT_2;
/// A finger grips a body if it pressed on it at the end of any of the last
/// this many waypoints of the control period (20 ms each), or does now: a
/// held mug's pad contacts sit at zero depth and now and then drop out of
/// MuJoCo's contact list for an instant, which an instantaneous test read
/// as a lost grasp in mid-air (`ur5_grasp_holds_through_a_fast_lift`).
const GRIP_WINDOW: usize = 3;
/// How far past its pad face (m) a finger's contact may lie and still be on
/// the inner side (the pads are 8 mm thick).
const GRIP_FACE_TOLERANCE: f64 = 0.002;

/// Tool orientation at a task's start: pointing down (tcp z = world -z)
/// with the fingers opening along world x, so that they close across a
/// mug whose handle points along y.
pub fn start_rotation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

pub struct Ur5 {
    ik: IkSolver,
    qpos: [usize; 6],
    actuators: [usize; 6],
    gripper: usize,
    gripper_range: [f64; 2],
    fingers: [usize; 2],
    finger_qpos: [usize; 2],
    finger_travel: f64,
    pads: Vec<usize>,
    tcp: usize,
    bodies: Vec<usize>,
    /// Commanded tool pose and joint targets.
    target: Pose,
    q_target: Vec<f64>,
    close: bool,
    /// The bodies each finger pressed on at the ends of the last control
    /// period's final waypoints (see `GRIP_WINDOW`).
    recent_grips: [Vec<usize>; 2],
}

impl Ur5 {
    pub fn new(world: &World) -> Result<Self, SimError> {
        let mut ik = IkSolver::new(world, "ur5_tcp", &JOINTS)?;
        // Solutions stay on the elbow-up branch of home: upper arm above
        // the shoulder, elbow bent upward, so the forearm never sweeps the table.
        ik.limit_joint(1, -std::f64::consts::PI, 0.0);
        ik.limit_joint(2, 0.05, std::f64::consts::PI);
        let mut qpos = [0; 6];
        let mut actuators = [0; 6];
        for (i, name) in JOINTS.iter().enumerate() {
            qpos[i] = world.joint_qpos_addr(world.joint_id(name)?);
            actuators[i] = world.actuator_id(&format!("{name}_act"))?;
        }
        let gripper = world.actuator_id("ur5_gripper_act")?;
        let r = world.model().actuator_ctrlrange()[gripper];
        let fingers = [world.body_id("ur5_left_finger")?, world.body_id("ur5_right_finger")?];
        let lj = world.joint_id("ur5_left_finger_joint")?;
        let rj = world.joint_id("ur5_right_finger_joint")?;
        let travel = world.model().jnt_range()[lj];
        let pads = world
            .model()
            .geom_bodyid()
            .iter()
            .enumerate()
            .filter(|(_, b)| fingers.contains(&(**b as usize)))
            .map(|(g, _)| g)
            .collect();
        let base = world.body_id("ur5_base")?;
        Ok(Self {
            ik,
            qpos,
            actuators,
            gripper,
            gripper_range: [r[0], r[1]],
            fingers,
            finger_qpos: [world.joint_qpos_addr(lj), world.joint_qpos_addr(rj)],
            finger_travel: (travel[1] - travel[0]).abs().max(1e-6),
            pads,
            tcp: world.site_id("ur5_tcp")?,
            bodies: subtree(world, base),
            target: Pose { position: Vector3::zeros(), rotation: UnitQuaternion::identity() },
            q_target: HOME.to_vec(),
            close: false,
            recent_grips: [Vec::new(), Vec::new()],
        })
    }

    pub fn ik(&self) -> &IkSolver {
        &self.ik
    }

    fn set_joints(&self, world: &mut World, q: &[f64]) {
        let d = world.data_mut();
        for i in 0..6 {
            d.qpos_mut()[self.qpos[i]] = q[i];
            d.ctrl_mut()[self.actuators[i]] = q[i];
        }
    }

    fn gripper_ctrl(&self) -> f64 {
        // ctrlrange low = open, high = closed.
        if self.close { self.gripper_range[1] } else { self.gripper_range[0] }
    }

    /// For each finger, the bodies it presses on now with its inner side: a
    /// contact whose normal lies along the closing axis (within 45 degrees)
    /// at a point inside the gap (no farther from the tool centre along that
    /// axis than the finger's pad face). A finger resting on a body's top
    /// (normal vertical), or pushing it with its back (point outside the
    /// gap), is not one. The normal's sign is not used: on near-zero-depth
    /// box-cylinder contacts MuJoCo's collider now and then returns it
    /// reversed, which made a mug held through a lift fail the test for a step.
    fn gripped_bodies(&self, world: &World) -> [Vec<usize>; 2] {
        let m = world.site_mat(self.tcp);
        // Row-major: column 1 is the tcp's y axis, the fingers' opening axis.
        let opening = Vector3::new(m[1], m[4], m[7]);
        let tcp = Vector3::from(world.site_pos(self.tcp));
        let q = world.data().qpos();
        // The left finger opens along +y, the right along -y; qpos is each
        // pad face's distance from the tcp.
        let face = [q[self.finger_qpos[0]].abs(), q[self.finger_qpos[1]].abs()];
        let side = [1.0, -1.0];
        let mut grips = [Vec::new(), Vec::new()];
        for c in world.contacts() {
            let normal = Vector3::new(c.frame[0], c.frame[1], c.frame[2]);
            let along = (Vector3::new(c.pos[0], c.pos[1], c.pos[2]) - tcp).dot(&opening);
            for (a, b) in [(c.geom[0], c.geom[1]), (c.geom[1], c.geom[0])] {
                if a < 0 || b < 0 || !self.pads.contains(&(a as usize)) {
                    continue;
                }
                let finger = world.geom_body(a as usize);
                if let Some(i) = self.fingers.iter().position(|&f| f == finger)
                    && normal.dot(&opening).abs() > GRIP_NORMAL_COS
                    && side[i] * along <= face[i] + GRIP_FACE_TOLERANCE
                {
                    grips[i].push(world.geom_body(b as usize));
                }
            }
        }
        grips
    }
}

/// `command` moved toward `measured` until it leads it by at most
/// `MAX_LEAD` (position) and `MAX_LEAD_ROTATION` (orientation).
fn anchored(command: &Pose, measured: &Pose) -> Pose {
    let lead = command.position - measured.position;
    let position = if lead.norm() > MAX_LEAD { measured.position + lead * (MAX_LEAD / lead.norm()) } else { command.position };
    let turn = command.rotation * measured.rotation.inverse();
    let rotation = if turn.angle() > MAX_LEAD_ROTATION {
        UnitQuaternion::from_scaled_axis(turn.scaled_axis() * (MAX_LEAD_ROTATION / turn.angle())) * measured.rotation
    } else {
        command.rotation
    };
    Pose { position, rotation }
}

impl Robot for Ur5 {
    fn kind(&self) -> RobotKind {
        RobotKind::Ur5
    }
    fn action_dim(&self) -> usize {
        7
    }
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; 7], vec![1.0; 7])
    }
    fn action_names(&self) -> Vec<&'static str> {
        vec!["dx", "dy", "dz", "drx", "dry", "drz", "grip"]
    }
    fn control_period(&self, _world: &World) -> f64 {
        CONTROL_PERIOD
    }

    fn reset(&mut self, world: &mut World, ee_start: Option<[f64; 3]>) -> Result<(), SimError> {
        self.close = false;
        self.recent_grips = [Vec::new(), Vec::new()];
        self.set_joints(world, &HOME);
        let mut q = HOME.to_vec();
        let mut pose = self.ik.forward(world, &HOME);
        if let Some(p) = ee_start {
            pose.position = Vector3::from(p);
            pose.rotation = start_rotation();
            let sol = self.ik.solve(world, &HOME, &pose);
            q = sol.q;
        }
        self.set_joints(world, &q);
        let open = self.gripper_ctrl();
        let d = world.data_mut();
        d.ctrl_mut()[self.gripper] = open;
        d.qvel_mut().fill(0.0);
        world.forward();
        self.target = self.ik.forward(world, &q);
        self.q_target = q;
        Ok(())
    }

    fn apply_action(&mut self, world: &mut World, action: &[f64]) -> Result<(), SimError> {
        let (lo, hi) = self.action_bounds();
        let a = clip_action(action, &lo, &hi)?;
        let start = anchored(&self.target, &self.ee_pose(world));
        let mut end_p = start.position + Vector3::new(a[0], a[1], a[2]) * MAX_TRANSLATION;
        for i in 0..3 {
            end_p[i] = end_p[i].clamp(WORKSPACE_LOW[i], WORKSPACE_HIGH[i]);
        }
        let turn = UnitQuaternion::from_scaled_axis(Vector3::new(a[3], a[4], a[5]) * MAX_ROTATION);
        let end = Pose { position: end_p, rotation: turn * start.rotation };
        self.close = a[6] > 0.0;
        let grip = self.gripper_ctrl();
        world.data_mut().ctrl_mut()[self.gripper] = grip;

        let substeps = (CONTROL_PERIOD / world.timestep()).round().max(1.0) as usize;
        let per_waypoint = (substeps / WAYPOINTS).max(1);
        let mut done = 0;
        let mut recent_grips = [Vec::new(), Vec::new()];
        for k in 1..=WAYPOINTS {
            let f = k as f64 / WAYPOINTS as f64;
            let waypoint = Pose {
                position: start.position.lerp(&end.position, f),
                rotation: start.rotation.slerp(&end.rotation, f),
            };
            let sol = self.ik.solve(world, &self.q_target, &waypoint);
            // A waypoint the arm cannot reach is not followed: the tool stops
            // where it last could go. Following the damped solver's
            // compromise there tilts the tool, and a few steps on folded the
            // arm over the table's edge with the tool 5-12 cm below its top.
            if sol.position_error < IK_ACCEPT_POSITION && sol.rotation_error < IK_ACCEPT_ROTATION {
                self.q_target = sol.q;
            }
            for i in 0..6 {
                world.data_mut().ctrl_mut()[self.actuators[i]] = self.q_target[i];
            }
            let n = if k == WAYPOINTS { substeps - done } else { per_waypoint };
            world.step(n)?;
            done += n;
            if k + GRIP_WINDOW > WAYPOINTS {
                for (recent, now) in recent_grips.iter_mut().zip(self.gripped_bodies(world)) {
                    recent.extend(now);
                }
            }
        }
        self.recent_grips = recent_grips;
        // Where IK could not follow (limits, singularities), keep the command
        // where the joint targets actually put the tool, so it cannot run away.
        self.target = self.ik.forward(world, &self.q_target);
        Ok(())
    }

    fn proprio(&self, world: &World) -> Vec<f64> {
        let q = world.data().qpos();
        let mut out: Vec<f64> = self.qpos.iter().map(|&i| q[i]).collect();
        let pose = self.ee_pose(world);
        out.extend(pose.position.iter());
        let r = pose.rotation.quaternion();
        out.extend([r.w, r.i, r.j, r.k]);
        out.push(self.gripper_opening(world));
        out
    }

    fn ee_pose(&self, world: &World) -> Pose {
        let m = nalgebra::Matrix3::from_row_slice(&world.site_mat(self.tcp));
        Pose {
            position: Vector3::from(world.site_pos(self.tcp)),
            rotation: UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m)),
        }
    }

    fn gripper_opening(&self, world: &World) -> f64 {
        let q = world.data().qpos();
        let open = (q[self.finger_qpos[0]].abs() + q[self.finger_qpos[1]].abs()) / (2.0 * self.finger_travel);
        open.clamp(0.0, 1.0)
    }

    fn touched_bodies(&self, world: &World) -> Vec<usize> {
        world.bodies_touching(&self.bodies)
    }

    /// Both fingers press on the body from either side while the gripper is
    /// closing. Touching alone is not enough: closed fingers pressed on the
    /// mug's top touch it with both pads, and a learner paid for that as a
    /// grasp (the sub-goal, latched for the rest of the episode) learned to
    /// press on the top and drag the mug over instead of grasping it.
    fn is_grasping(&self, world: &World, body: usize) -> bool {
        if !self.close {
            return false;
        }
        let now = self.gripped_bodies(world);
        (0..2).all(|i| now[i].contains(&body) || self.recent_grips[i].contains(&body))
    }

    fn bodies(&self) -> &[usize] {
        &self.bodies
    }

    fn action_for(&self, command: &EeCommand) -> Vec<f64> {
        let mut a: Vec<f64> = command.translation.iter().map(|d| (d / MAX_TRANSLATION).clamp(-1.0, 1.0)).collect();
        a.extend(command.rotation.iter().map(|r| (r / MAX_ROTATION).clamp(-1.0, 1.0)));
        a.push(if command.close { 1.0 } else { -1.0 });
        a
    }
}
