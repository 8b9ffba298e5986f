//! Pivoting (genflow's own, the paper's UR5 task): pivot the peg against
//! the wall to stand it up, by contact only (no grasp).
//!
//! Scene: a wall whose face looks toward -y, and a 0.14 m peg (0.04 m wide
//! in x, 0.03 m thick) lying on the table along y, its far end (A) against the
//! wall. Ranges (genflow's): wall x in [0.45, 0.60], its face at y in
//! [0.16, 0.26]; the peg's x within 0.04 of the wall's, end A 0 to 0.01 m
//! from the face; the robot starts at a varied tool position, x in
//! [0.38, 0.52], y in [-0.12, 0.05], z in [0.18, 0.28] (`robot_start`).
//!
//! Success: the peg's long axis within 10 degrees of vertical, held for
//! 5 control steps (0.5 s of simulated time) in a row, with the gripper not
//! grasping it.
//!
//! Data collection follows the paper: the expert's contact point on the
//! peg's near end (B) is one of 5 and its action script one of 5, both from
//! the episode seed (`seed % 5`, `seed / 5 % 5`), from the varied starts.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;
use std::path::PathBuf;

use super::expert::{dist, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{ur5_start_rotation, Robot, RobotKind};
use crate::sim::{SimError, World};

pub const SPEC: TaskSpec = TaskSpec {
    name: "pivoting",
    domain: Domain::Genflow,
    robots: &[RobotKind::Ur5],
    description: "Pivot the peg against the wall to stand it up.",
    max_steps: 100,
    scene,
    build,
};

/// Largest angle between the peg's long axis and the vertical that counts
/// as standing, radians (10 degrees).
pub const SUCCESS_TILT: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// Control steps the peg must stand in a row.
pub const SUCCESS_HOLD_STEPS: usize = 5;
const CONTROL_PERIOD: f64 = 0.1;
const PEG_HALF_LENGTH: f64 = 0.07;
const PEG_HALF_WIDTH: f64 = 0.015;
const WALL_HALF_THICKNESS: f64 = 0.02;
const WALL_HALF_HEIGHT: f64 = 0.11;

fn scene(robot: RobotKind) -> PathBuf {
    asset(&format!("scenes/pivoting_{}.xml", robot.name()))
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let wall = world.body_id("wall")?;
    let mocap = world.model().body_mocapid()[wall];
    if mocap < 0 {
        return Err(SimError::UnknownName { kind: "mocap body", name: "wall".into() });
    }
    let gauge = PegGauge::new(world)?;
    Ok(Box::new(Pivoting {
        peg: gauge.peg,
        wall_mocap: mocap as usize,
        peg_qpos: world.joint_qpos_addr(world.joint_id("peg_free")?),
        gauge,
        standing_since: Cell::new(None),
        robot_start: [0.45, -0.05, 0.25],
        objects: vec![world.body_id("peg")?],
    }))
}

/// The peg's pose measures, on any scene with the pivoting objects.
pub struct PegGauge {
    peg: usize,
}

impl PegGauge {
    pub fn new(world: &World) -> Result<Self, SimError> {
        Ok(Self { peg: world.body_id("peg")? })
    }

    /// The peg's long axis in the world (its local +y, toward end A).
    pub fn axis(&self, world: &World) -> Vector3<f64> {
        world.body_rotation(self.peg) * Vector3::y()
    }

    /// Angle between the peg's long axis and the vertical, radians
    /// (0 standing on either end, pi/2 lying).
    pub fn tilt(&self, world: &World) -> f64 {
        self.axis(world).z.abs().clamp(0.0, 1.0).acos()
    }

    /// Whether the peg stands now (tilt within [`SUCCESS_TILT`]).
    pub fn upright(&self, world: &World) -> bool {
        self.tilt(world) <= SUCCESS_TILT
    }

    /// Centre of the peg's near end face (B, the pushed one).
    pub fn end_b(&self, world: &World) -> Vector3<f64> {
        Vector3::from(world.body_pos(self.peg)) - self.axis(world) * PEG_HALF_LENGTH
    }
}

pub struct Pivoting {
    peg: usize,
    wall_mocap: usize,
    peg_qpos: usize,
    gauge: PegGauge,
    /// Simulated time at which the peg last began to stand (None: not standing).
    standing_since: Cell<Option<f64>>,
    robot_start: [f64; 3],
    objects: Vec<usize>,
}

impl Pivoting {
    pub fn gauge(&self) -> &PegGauge {
        &self.gauge
    }

    /// Whether the peg has stood for the hold time, as of `world`'s time.
    /// Reads and updates the standing timer; a clock that went backwards
    /// (a reset) restarts it.
    fn stood(&self, world: &World) -> bool {
        let now = world.time();
        if !self.gauge.upright(world) {
            self.standing_since.set(None);
            return false;
        }
        let since = match self.standing_since.get() {
            Some(t) if t <= now => t,
            _ => {
                self.standing_since.set(Some(now));
                now
            }
        };
        // The first upright observation counts as one step.
        now - since >= (SUCCESS_HOLD_STEPS as f64 - 1.0) * CONTROL_PERIOD - 1e-9
    }
}

impl Task for Pivoting {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        let wall_x: f64 = rng.random_range(0.45..0.60);
        let face_y: f64 = rng.random_range(0.16..0.26);
        let peg_x = wall_x + rng.random_range(-0.04..0.04);
        let gap: f64 = rng.random_range(0.0..0.01);
        let start = [rng.random_range(0.38..0.52), rng.random_range(-0.12..0.05), rng.random_range(0.18..0.28)];
        let mut init = Init::default();
        init.positions.insert("wall".into(), [wall_x, face_y + WALL_HALF_THICKNESS, WALL_HALF_HEIGHT]);
        init.positions.insert("peg".into(), [peg_x, face_y - PEG_HALF_LENGTH - gap, PEG_HALF_WIDTH]);
        init.positions.insert("robot_start".into(), start);
        init
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let wall = init.get("wall")?;
        let peg = init.get("peg")?;
        self.robot_start = init.get("robot_start")?;
        let d = world.data_mut();
        d.mocap_pos_mut()[self.wall_mocap] = wall;
        let q = d.qpos_mut();
        q[self.peg_qpos..self.peg_qpos + 3].copy_from_slice(&peg);
        q[self.peg_qpos + 3..self.peg_qpos + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        self.standing_since.set(None);
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(self.robot_start)
    }

    fn object_bodies(&self) -> &[usize] {
        &self.objects
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        let ee: [f64; 3] = robot.ee_pose(world).position.into();
        let b: [f64; 3] = self.gauge.end_b(world).into();
        let success = self.stood(world) && !robot.is_grasping(world, self.peg);
        Phase { d_grip: dist(ee, b), subgoal: robot.touched_bodies(world).contains(&self.peg), success }
    }

    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(PivotingExpert::new(self, robot, noise, seed))
    }
}

/// The 5 contact points on end B's face: (sideways along x, along the
/// face's "up" direction), metres.
pub const CONTACT_POINTS: [[f64; 2]; 5] = [[0.0, 0.0], [-0.004, -0.002], [0.004, 0.002], [0.0, -0.003], [0.0, 0.003]];
/// The 5 action scripts: (advance along the arc per step, push depth into
/// the peg, highest start of the final horizontal push less 0.04), metres.
pub const ACTION_SCRIPTS: [[f64; 3]; 5] =
    [[0.006, 0.006, 0.06], [0.008, 0.008, 0.07], [0.010, 0.006, 0.08], [0.008, 0.010, 0.065], [0.012, 0.008, 0.075]];

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// High, behind end B.
    Above,
    /// Down behind end B, at the contact height.
    Descend,
    /// Along the arc about end A: into B's face and up.
    Push,
    /// Horizontally (+y) against the peg's underside, now facing the
    /// robot, until the peg stands against the wall.
    Lean,
    /// Off the standing peg: back and up.
    Retreat,
}

/// Closed gripper pointing down; its fingers' side pushes on the peg's end
/// face B toward end A (pinning A in the wall's corner) while sliding up the
/// arc, so that the peg pivots about A; past 65 degrees it pushes the peg's
/// underside horizontally, at the height it got to, until the peg stands
/// against the wall; then it backs off.
/// Every step aims from the peg's measured pose, so the push follows the peg.
struct PivotingExpert {
    peg: usize,
    stage: Stage,
    path: Waypoint,
    /// Like `path`, with a quarter of its noise.
    fine: Waypoint,
    contact: [f64; 2],
    script: [f64; 3],
    /// Height of the horizontal push, set when it starts.
    lean_z: f64,
}

/// The point of the fingers that pushes is this far below the tool centre
/// point (on the fingers' side, 4 mm above their tips).
const FINGER_DROP: f64 = 0.021;
/// The fingers' half thickness along the push (their face from the tool centre).
const FINGER_HALF: f64 = 0.012;
const HOVER: f64 = 0.12;
/// Lowest height of the pushing point (the fingertips stay off the table).
const MIN_PUSH_Z: f64 = 0.007;
/// Tilt (from vertical) below which the push turns horizontal.
const PRESS_TILT: f64 = 0.5;
/// How far below the middle of end B's face the fingers aim.
const LOW_ON_FACE: f64 = 0.008;
/// How far behind end B the fingers come down.
const STANDOFF: f64 = 0.05;
/// Tilt (from vertical) at which the expert stops pushing and backs off:
/// the peg stands against the wall.
const DONE_TILT: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// Tilt (from vertical) below which the arc push gives way to the
/// horizontal one.
const LEAN_TILT: f64 = 0.0;

impl PivotingExpert {
    fn new(task: &Pivoting, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let contact = CONTACT_POINTS[(seed % 5) as usize];
        let script = ACTION_SCRIPTS[((seed / 5) % 5) as usize];
        let path = Waypoint::new(0.03, noise, seed);
        let fine = Waypoint::new(0.03, ExpertNoise { std: noise.std * 0.25, offset: noise.offset }, seed ^ 0xF1E);
        Self { peg: task.peg, stage: Stage::Above, path, fine, contact, script, lean_z: 0.0 }
    }
}

impl Expert for PivotingExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let gauge = PegGauge { peg: self.peg };
        let a = gauge.axis(world);
        // n: end B's outward face normal (from A to B), kept in the y-z plane;
        // t: the arc's "up" direction, n turned a quarter toward +z.
        let n = Vector3::new(0.0, -a.y, -a.z).try_normalize(1e-9).unwrap_or(-Vector3::y());
        let t = Vector3::new(0.0, n.z, -n.y);
        let b = gauge.end_b(world);
        // The contact point: low on the face (near its lower edge, where the
        // fingers lift rather than slide off the top), moved by the contact choice.
        let point = b + Vector3::x() * self.contact[0] + t * (self.contact[1] - LOW_ON_FACE);
        // Where the tool centre point goes for the pushing point to be at `p`.
        let tcp_for = |p: Vector3<f64>| -> [f64; 3] { [p.x, p.y, p.z + FINGER_DROP] };
        let tilt = gauge.tilt(world);
        let target = loop {
            match self.stage {
                Stage::Above => {
                    let behind = point + n * (FINGER_HALF + STANDOFF);
                    let t = [behind.x, behind.y, HOVER];
                    if dist(ee, t) < 0.01 {
                        self.stage = Stage::Descend;
                        continue;
                    }
                    break t;
                }
                Stage::Descend => {
                    let behind = point + n * (FINGER_HALF + STANDOFF);
                    let t = tcp_for(behind);
                    if dist(ee, t) < 0.006 {
                        self.stage = Stage::Push;
                        continue;
                    }
                    break t;
                }
                Stage::Push => {
                    if tilt < LEAN_TILT {
                        // Push on at the height the fingers are at, no lower
                        // than the script's: leaving the peg now drops it.
                        self.lean_z = (ee[2] - FINGER_DROP).min(self.script[2].max(0.05) + 0.04);
                        self.stage = Stage::Lean;
                        continue;
                    }
                    // Into the face by the script's depth, and up the arc.
                    // A pushed low on B may instead climb the wall, B staying on
                    // the table (the peg then stands on B): push B straight on.
                    if a.z > 0.02 {
                        let mut p = point + n * (FINGER_HALF - self.script[1]);
                        p.z = p.z.max(MIN_PUSH_Z);
                        break tcp_for(p);
                    }
                    // Near upright, the fingers sit on B's corner: push them
                    // straight toward the wall (the arc would roll the peg
                    // over its side).
                    if tilt < PRESS_TILT {
                        break [b.x + self.contact[0], ee[1] + 2.0 * self.script[0], ee[2]];
                    }
                    let p = point + n * (FINGER_HALF - self.script[1]) + t * self.script[0];
                    break tcp_for(p);
                }
                Stage::Lean => {
                    if tilt < DONE_TILT {
                        self.stage = Stage::Retreat;
                        continue;
                    }
                    // The underside (local -z) plane's y at the push height,
                    // in the peg's middle (x); the fingers press into it.
                    let c = Vector3::from(world.body_pos(self.peg));
                    let m = world.body_rotation(self.peg) * -Vector3::z();
                    let z = self.lean_z;
                    let y = if m.y < -0.2 { c.y + (PEG_HALF_WIDTH - (z - c.z) * m.z) / m.y } else { b.y };
                    let p = Vector3::new(c.x + self.contact[0], y - FINGER_HALF + self.script[1], z);
                    break tcp_for(p);
                }
                Stage::Retreat => {
                    // Straight up off the peg (which falls flush against the
                    // wall), then back toward -y.
                    let peg = Vector3::from(world.body_pos(self.peg));
                    let clear = peg.z + PEG_HALF_LENGTH + 0.05;
                    if ee[2] < clear - 0.01 {
                        break [ee[0], ee[1], clear];
                    }
                    break [peg.x, peg.y - 0.1, clear];
                }
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, b = ?[b.x, b.y, b.z], tilt, "pivoting expert");
        let rot = Some((ur5_start_rotation(), pose.rotation));
        // In contact, a quarter of the noise: a jolt could knock the fingers off.
        let path = if matches!(self.stage, Stage::Push | Stage::Lean) { &mut self.fine } else { &mut self.path };
        let command = path.toward(ee, target, true, rot);
        robot.action_for(&command)
    }
}
