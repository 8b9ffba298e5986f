//! Opening (Im2Flow2Act): open the drawer.
//! Ranges: the cabinet's drawer front at x in [0.45, 0.62], y in
//! [-0.40, -0.32], z (drawer centre height) in [0.05, 0.18], and turned by
//! yaw in [3pi/8, pi/2] (the drawer's own axis, the way it pulls out,
//! is (cos yaw, sin yaw, 0): toward the middle of the table).
//! Success: the handle moved at least 0.10 m along the drawer's own axis.
//!
//! The initial condition names `cabinet` (the centre of the drawer's
//! closed front face) and `drawer_axis` (a horizontal direction, the axis
//! the drawer pulls out along; it need not be unit length).

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::PathBuf;

use super::expert::{dist, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{ur5_start_rotation, Robot, RobotKind};
use crate::sim::{SimError, World};

pub const SPEC: TaskSpec = TaskSpec {
    name: "opening",
    domain: Domain::Im2Flow2Act,
    robots: &[RobotKind::Sphere, RobotKind::Ur5],
    description: "Open the drawer.",
    max_steps: 100,
    scene,
    build,
};

/// Handle travel along the drawer's axis that counts as open, metres.
pub const SUCCESS_TRAVEL: f64 = 0.10;
const YAW_RANGE: (f64, f64) = (3.0 * PI / 8.0, FRAC_PI_2);

fn scene(robot: RobotKind) -> PathBuf {
    asset(&format!("scenes/opening_{}.xml", robot.name()))
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let gauge = DrawerGauge::new(world)?;
    let mocap = world.model().body_mocapid()[gauge.cabinet];
    if mocap < 0 {
        return Err(SimError::UnknownName { kind: "mocap body", name: "cabinet".into() });
    }
    Ok(Box::new(Opening {
        cabinet_mocap: mocap as usize,
        slide_qpos: world.joint_qpos_addr(world.joint_id("drawer_slide")?),
        gauge,
        objects: vec![gauge.drawer],
    }))
}

pub struct Opening {
    cabinet_mocap: usize,
    slide_qpos: usize,
    /// The cabinet, drawer and handle, and where the handle rests.
    gauge: DrawerGauge,
    objects: Vec<usize>,
}

/// The drawer's pull-out axis in the world (the cabinet's local +x).
fn axis_of(world: &World, cabinet: usize) -> Vector3<f64> {
    world.body_rotation(cabinet) * Vector3::x()
}

impl Opening {
    /// How far the handle has moved out along the drawer's own axis, metres.
    pub fn travel(&self, world: &World) -> f64 {
        self.gauge.travel(world)
    }
}

/// Measures the drawer's opening on a scene with the opening objects: the
/// handle's displacement along the drawer's own axis, from the cabinet's
/// pose (not from the joint).
#[derive(Clone, Copy, Debug)]
pub struct DrawerGauge {
    cabinet: usize,
    drawer: usize,
    handle: usize,
    /// The handle's offset along the axis from the cabinet origin, drawer closed.
    rest: f64,
}

impl DrawerGauge {
    pub fn new(world: &World) -> Result<Self, SimError> {
        let cabinet = world.body_id("cabinet")?;
        let drawer = world.body_id("drawer")?;
        let handle = world.site_id("handle")?;
        let m = world.model();
        // The drawer body sits at the cabinet origin at rest.
        let rest = m.site_pos()[handle][0] + m.body_pos()[drawer][0];
        Ok(Self { cabinet, drawer, handle, rest })
    }

    pub fn travel(&self, world: &World) -> f64 {
        let offset = Vector3::from(world.site_pos(self.handle)) - Vector3::from(world.body_pos(self.cabinet));
        offset.dot(&axis_of(world, self.cabinet)) - self.rest
    }

    /// The drawer's axis (unit, world frame).
    pub fn axis(&self, world: &World) -> [f64; 3] {
        axis_of(world, self.cabinet).into()
    }
}

impl Task for Opening {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        let cabinet = [rng.random_range(0.45..0.62), rng.random_range(-0.40..-0.32), rng.random_range(0.05..0.18)];
        let yaw: f64 = rng.random_range(YAW_RANGE.0..YAW_RANGE.1);
        Init::of([("cabinet", cabinet), ("drawer_axis", [yaw.cos(), yaw.sin(), 0.0])])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let pos = init.get("cabinet")?;
        let a = init.get("drawer_axis")?;
        let norm = (a[0] * a[0] + a[1] * a[1]).sqrt();
        if norm < 1e-6 || a[2].abs() > 1e-6 * norm.max(1.0) || !norm.is_finite() {
            return Err(SimError::BadState(format!("positions.drawer_axis: {a:?} is not a horizontal, non-zero direction")));
        }
        let yaw = a[1].atan2(a[0]);
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let q = q.quaternion();
        let d = world.data_mut();
        d.mocap_pos_mut()[self.cabinet_mocap] = pos;
        d.mocap_quat_mut()[self.cabinet_mocap] = [q.w, q.i, q.j, q.k];
        d.qpos_mut()[self.slide_qpos] = 0.0;
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some([0.45, -0.05, 0.25])
    }

    fn object_bodies(&self) -> &[usize] {
        &self.objects
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        let ee: [f64; 3] = robot.ee_pose(world).position.into();
        Phase {
            d_grip: dist(ee, world.site_pos(self.gauge.handle)),
            subgoal: robot.is_grasping(world, self.gauge.drawer),
            success: self.travel(world) >= SUCCESS_TRAVEL,
        }
    }

    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(OpeningExpert::new(self, robot, noise, seed))
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// In front of the handle (sphere) or above it (UR5), turning the tool.
    Stage,
    /// Onto the handle.
    Reach,
    Close(usize),
    /// Along the drawer's axis, holding the handle.
    Pull,
}

/// Sphere: in front of the handle at its height, onto the bar, grasp, pull
/// straight out along the axis. UR5: above the bar with the fingers opening
/// along the axis, down so that they straddle it, close, pull.
struct OpeningExpert {
    robot: RobotKind,
    drawer: DrawerGauge,
    stage: Stage,
    path: Waypoint,
    /// Per-episode offset along the bar (metres), from the noise.
    along: f64,
}

/// Sphere radius plus bar radius: where the sphere touches the bar.
const SPHERE_TOUCH: f64 = 0.03 + 0.009;
const CLOSE_STEPS: usize = 4;
/// How far the expert pulls (beyond the success travel, below the joint's end).
const PULL_TO: f64 = 0.125;

impl OpeningExpert {
    fn new(task: &Opening, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let mut path = Waypoint::new(0.03, noise, seed);
        let o = path.draw_offset();
        Self {
            robot,
            drawer: task.gauge,
            stage: Stage::Stage,
            path,
            // Up to 1 cm along the bar: the pads (4.4 cm wide) then stay clear of
            // the posts at 5 cm.
            along: o[0],
        }
    }
}

impl Expert for OpeningExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let axis = axis_of(world, self.drawer.cabinet);
        let yaw = axis[1].atan2(axis[0]);
        // Fingers open along the axis: the start orientation (fingers along
        // world x) turned by the drawer's yaw.
        let want = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * ur5_start_rotation();
        let ur5 = self.robot == RobotKind::Ur5;
        let rot = ur5.then_some((want, pose.rotation));
        let turned = !ur5 || (want * pose.rotation.inverse()).angle() < 0.06;
        let bar_dir = Vector3::z().cross(&axis);
        let handle = Vector3::from(world.site_pos(self.drawer.handle)) + bar_dir * self.along;
        let grasped = robot.is_grasping(world, self.drawer.drawer);
        let v = |p: Vector3<f64>| -> [f64; 3] { p.into() };
        let (target, close) = loop {
            match self.stage {
                Stage::Stage => {
                    let t = if ur5 { handle + Vector3::z() * 0.1 } else { handle + axis * (SPHERE_TOUCH + 0.05) };
                    if dist(ee, v(t)) < 0.01 && turned {
                        self.stage = Stage::Reach;
                        continue;
                    }
                    break (v(t), false);
                }
                Stage::Reach => {
                    // The sphere presses slightly into the bar so that it touches.
                    let t = if ur5 { handle } else { handle + axis * (SPHERE_TOUCH - 0.006) };
                    let lateral = if ur5 { ((Vector3::from(ee) - t) - Vector3::z() * (ee[2] - t[2])).norm() } else { 0.0 };
                    if lateral > 0.015 {
                        self.stage = Stage::Stage;
                        continue;
                    }
                    let there = if ur5 { (ee[2] - t[2]).abs() < 0.006 } else { (Vector3::from(ee) - t).dot(&axis) < SPHERE_TOUCH + 0.002 };
                    if there {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break (v(t), false);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        self.stage = if grasped { Stage::Pull } else { Stage::Stage };
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    let t = if ur5 { handle } else { handle + axis * (SPHERE_TOUCH - 0.006) };
                    break (v(t), true);
                }
                Stage::Pull => {
                    if !grasped {
                        self.stage = Stage::Stage;
                        continue;
                    }
                    // The tool keeps its offset from the handle; the handle goes to PULL_TO.
                    let closed = Vector3::from(world.body_pos(self.drawer.cabinet)) + axis * self.drawer.rest;
                    let goal = closed + axis * PULL_TO;
                    let now = Vector3::from(world.site_pos(self.drawer.handle));
                    let t = Vector3::from(ee) + (goal - now);
                    break (v(t), true);
                }
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, ?handle, grasped, "opening expert");
        let command = self.path.toward(ee, target, close, rot);
        robot.action_for(&command)
    }
}
