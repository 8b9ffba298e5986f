//! Pivoting (genflow's own, the paper's UR5 task): pivot the peg against
//! the wall to stand it up, by contact only (no grasp).
//!
//! Scene: a wall whose face looks toward -y, with a low ledge at its foot
//! (8 mm tall, reaching 32 mm out), and a 0.14 m peg (0.04 m wide in x,
//! 0.03 m thick) lying on the table along y, its far end (A, a flat foot
//! with a weight inside) against the ledge's front, its near end (B) a
//! round nose. Ranges (genflow's): wall x in [0.45, 0.60], its face at y in
//! [0.16, 0.26]; the peg's x within 0.04 of the wall's, end A 0 to 0.01 m
//! from the ledge; the robot starts at a varied tool position, x in
//! [0.38, 0.52], y in [-0.12, 0.05], z in [0.18, 0.28] (`robot_start`).
//!
//! Why this shape: with end A in the wall's corner (the first try) the peg
//! cannot stand, as its foot, 0.03 m thick, would have to slide back from
//! the wall while the push holds it there; on a bare table end A slides.
//! The ledge stops end A and the peg turns about the ledge's edge; pushed
//! level with the nose's axis (above that edge), the push always turns it
//! up, and the standing peg's foot sits on the ledge, its top resting on
//! the wall a few degrees past vertical.
//!
//! Success: the peg's long axis within 10 degrees of vertical, held for
//! 5 control steps (0.5 s of simulated time) in a row, with the gripper not
//! grasping it.
//!
//! Data collection follows the paper: the expert's contact point on the
//! peg's near end (B) is one of 5 and its action script one of 5, both from
//! the episode seed (`seed % 5`, `seed / 5 % 5`), from the varied starts.

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;
use std::path::PathBuf;

use super::expert::{dist, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{Robot, RobotKind};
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
/// How far the ledge at the wall's foot reaches out from its face (the
/// scene's `ledge` geom).
const LEDGE_DEPTH: f64 = 0.032;
/// Radius of end B's round nose (the scene's `peg_nose`), the peg's half thickness.
const NOSE_RADIUS: f64 = 0.015;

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

    /// The tip of the peg's near end (B, the pushed one) on its long axis.
    pub fn end_b(&self, world: &World) -> Vector3<f64> {
        Vector3::from(world.body_pos(self.peg)) - self.axis(world) * PEG_HALF_LENGTH
    }

    /// The axis of end B's round nose, in the peg's middle (x).
    pub fn nose(&self, world: &World) -> Vector3<f64> {
        Vector3::from(world.body_pos(self.peg)) - self.axis(world) * (PEG_HALF_LENGTH - NOSE_RADIUS)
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
        Init::of([
            ("wall", [wall_x, face_y + WALL_HALF_THICKNESS, WALL_HALF_HEIGHT]),
            ("peg", [peg_x, face_y - LEDGE_DEPTH - PEG_HALF_LENGTH - gap, PEG_HALF_WIDTH]),
            ("robot_start", start),
        ])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let wall = init.get("wall")?;
        let peg = init.get("peg")?;
        self.robot_start = init.get("robot_start")?;
        world.data_mut().mocap_pos_mut()[self.wall_mocap] = wall;
        world.place_free(self.peg_qpos, peg);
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

/// The 5 contact points: (sideways along x from the peg's middle, the
/// fingertips' height below the nose's axis), metres.
pub const CONTACT_POINTS: [[f64; 2]; 5] = [[0.0, 0.008], [-0.006, 0.006], [0.006, 0.010], [0.003, 0.012], [-0.003, 0.007]];
/// The 5 action scripts: (how far above the nose's axis the fingers aim,
/// so that their friction helps it up; push depth into the nose; how far
/// the fingers back off from the leaning peg), metres.
pub const ACTION_SCRIPTS: [[f64; 3]; 5] =
    [[0.002, 0.010, 0.06], [0.004, 0.012, 0.05], [0.001, 0.011, 0.07], [0.003, 0.013, 0.055], [0.005, 0.010, 0.065]];

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// High, behind end B.
    Above,
    /// Down behind end B, at the pushing height.
    Descend,
    /// Horizontally (+y) against the nose, level with its axis, rising
    /// with it as B pivots up about the ledge's edge, until the peg passes
    /// vertical and leans on the wall.
    Push,
    /// At the nose, not pushing, while the peg comes to rest on the wall.
    Settle,
    /// Horizontally away from the leaning peg (-y), so that nothing drags it.
    Back,
    /// Up and clear.
    Up,
}

/// Closed gripper pointing down, its fingers opening along world y; the
/// back of the +y finger pushes end B's round nose toward the wall, level
/// with the nose's axis: the push passes through the axis (the nose is
/// round), above the ledge's edge that stops end A, so it turns the peg up
/// about that edge whatever its tilt. The fingers follow the nose up its
/// arc, past vertical, until the peg falls onto the wall (its foot on the
/// ledge); then they back off horizontally and rise.
/// Every step aims from the peg's measured pose, so the push follows the peg.
struct PivotingExpert {
    peg: usize,
    stage: Stage,
    path: Waypoint,
    /// Like `path`, with a quarter of its noise.
    fine: Waypoint,
    contact: [f64; 2],
    script: [f64; 3],
    /// Where the backing off ends (tool position), set when it starts.
    back_to: [f64; 3],
    /// Steps spent in [`Stage::Settle`].
    settled: usize,
}

/// The fingertips are this far below the tool centre point.
const FINGER_TIP: f64 = 0.025;
/// The closed fingers' outer face from the tool centre, along their opening
/// axis, which the expert turns onto world y (the push): one finger pushes
/// with its back, and a push on it only closes the gripper further (across
/// the push, the peg could pry the fingers apart and slip between them).
const FINGER_HALF: f64 = 0.02;
const HOVER: f64 = 0.12;
/// Lowest height of the fingertips (they stay off the table).
const MIN_TIP_Z: f64 = 0.004;
/// How far behind the nose the fingers come down.
const STANDOFF: f64 = 0.04;
/// How far past vertical, toward the wall, the peg's top must be (the sine
/// of the lean) before the expert lets go: it then rests on the wall.
const LEAN_SIN: f64 = 0.03;
/// Control steps the fingers stay at the nose once the peg leans on the wall.
const SETTLE_STEPS: usize = 2;
/// Backing off, a peg that falls back from the wall to within this tilt of
/// vertical is pushed up again (further down, it lies on the table).
const REPUSH_TILT: f64 = 1.0;

impl PivotingExpert {
    fn new(task: &Pivoting, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let contact = CONTACT_POINTS[(seed % 5) as usize];
        let script = ACTION_SCRIPTS[((seed / 5) % 5) as usize];
        let path = Waypoint::new(0.03, noise, seed);
        let fine = Waypoint::new(0.03, ExpertNoise { std: noise.std * 0.25, offset: noise.offset }, seed ^ 0xF1E);
        Self { peg: task.peg, stage: Stage::Above, path, fine, contact, script, back_to: [0.0; 3], settled: 0 }
    }
}

impl Expert for PivotingExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let gauge = PegGauge { peg: self.peg };
        let a = gauge.axis(world);
        let tilt = gauge.tilt(world);
        let nose = gauge.nose(world);
        let c = Vector3::from(world.body_pos(self.peg));
        // B's side of the long axis leans toward the wall by this sine
        // (B above A; otherwise it counts as not leaning at all).
        let lean = if a.z < 0.0 { -a.y } else { -1.0 };
        // The tool centre for the fingers' face to be `depth` into the
        // nose's back (level with its axis, or `above` it), the fingertips
        // the contact's height below the axis.
        let x = c.x + self.contact[0];
        let push_y = |depth: f64| nose.y - NOSE_RADIUS - FINGER_HALF + depth;
        let tip_z = |above: f64| (nose.z - self.contact[1] + above).max(MIN_TIP_Z) + FINGER_TIP;
        let target = loop {
            match self.stage {
                Stage::Above => {
                    let t = [x, push_y(-STANDOFF), HOVER];
                    if dist(ee, t) < 0.01 {
                        self.stage = Stage::Descend;
                        continue;
                    }
                    break t;
                }
                Stage::Descend => {
                    let t = [x, push_y(-STANDOFF), tip_z(0.0)];
                    if dist(ee, t) < 0.006 {
                        self.stage = Stage::Push;
                        continue;
                    }
                    break t;
                }
                Stage::Push => {
                    if lean > LEAN_SIN {
                        self.settled = 0;
                        self.stage = Stage::Settle;
                        continue;
                    }
                    break [x, push_y(self.script[1]), tip_z(self.script[0])];
                }
                Stage::Settle => {
                    // Still against the nose, pressing no more: the peg
                    // swings onto the wall and comes to rest before the
                    // fingers leave it (leaving it swinging, it can bounce
                    // back off the wall).
                    if lean <= LEAN_SIN {
                        self.stage = Stage::Push;
                        continue;
                    }
                    self.settled += 1;
                    if self.settled > SETTLE_STEPS {
                        self.back_to = [ee[0], ee[1] - self.script[2], ee[2]];
                        self.stage = Stage::Back;
                        continue;
                    }
                    break [x, push_y(0.0), tip_z(0.0)];
                }
                Stage::Back => {
                    // Fallen back off the wall: push it up again.
                    if lean < 0.0 && tilt < REPUSH_TILT {
                        self.stage = Stage::Push;
                        continue;
                    }
                    if dist(ee, self.back_to) < 0.01 {
                        self.stage = Stage::Up;
                        continue;
                    }
                    break self.back_to;
                }
                Stage::Up => break [self.back_to[0], self.back_to[1], HOVER + 0.1],
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, b = ?[nose.x, nose.y, nose.z], tilt, lean, touch = robot.touched_bodies(world).contains(&self.peg), open = robot.gripper_opening(world), "pivoting expert");
        // Pointing down, the fingers opening along world y (the start's
        // rotation turned a quarter about z).
        let want = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let rot = Some((want, pose.rotation));
        // In contact, a quarter of the noise: a jolt could knock the fingers off.
        let path = if matches!(self.stage, Stage::Push | Stage::Settle) { &mut self.fine } else { &mut self.path };
        let command = path.toward(ee, target, true, rot);
        robot.action_for(&command)
    }
}
