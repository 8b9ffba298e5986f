//! Pouring (Im2Flow2Act): pour water from the mug to the blue bowl.
//! Ranges: mug x in [0.50, 0.64] (the task definition gives y only; x is genflow's
//! choice, inside pick-n-place's mug range), y in [-0.10, 0.12]; bowl x in
//! [0.42, 0.65], y in [0.15, 0.32]; the two at least 0.2 m apart (xy).
//!
//! The water is twelve small balls that start inside the mug. A ball is in
//! the bowl when its centre is inside the bowl's inner radius and below
//! its rim ([`WaterGauge`]).
//!
//! Success: the task definition's condition (docs/design/tasks.md), the mug over the bowl (|dx| < 0.07) and
//! tilted beyond pi/3 (the angle between the mug's axis and the vertical),
//! and, genflow's addition, at least half the water in the bowl: the tilt
//! alone would end an episode the moment the mug passes pi/3, before any
//! water has left it.

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_3;
use std::path::PathBuf;

use super::expert::{dist, dist_xy, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{Robot, RobotKind};
use crate::sim::{SimError, World};

pub const SPEC: TaskSpec = TaskSpec {
    name: "pouring",
    domain: Domain::Im2Flow2Act,
    robots: &[RobotKind::Sphere, RobotKind::Ur5],
    description: "Pour water from the mug to the blue bowl.",
    max_steps: 100,
    scene,
    build,
};

pub const WATER_BALLS: usize = 12;
const BALL_RADIUS: f64 = 0.007;
const MUG_HALF_HEIGHT: f64 = 0.045;
const MUG_INNER_RADIUS: f64 = 0.029;
/// The mug's inner floor above its centre (bottom plate top).
const MUG_FLOOR: f64 = -0.037;
const BOWL_INNER_RADIUS: f64 = 0.09;
const BOWL_RIM: f64 = 0.05;
const MIN_SEPARATION: f64 = 0.2;
pub const SUCCESS_DX: f64 = 0.07;
pub const SUCCESS_TILT: f64 = FRAC_PI_3;
pub const SUCCESS_FRACTION: f64 = 0.5;

fn scene(robot: RobotKind) -> PathBuf {
    asset(&format!("scenes/pouring_{}.xml", robot.name()))
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let mug = world.body_id("mug")?;
    let bowl = world.body_id("bowl")?;
    let mocap = world.model().body_mocapid()[bowl];
    if mocap < 0 {
        return Err(SimError::UnknownName { kind: "mocap body", name: "bowl".into() });
    }
    let gauge = WaterGauge::new(world)?;
    let water_qpos = (0..WATER_BALLS)
        .map(|i| Ok(world.joint_qpos_addr(world.joint_id(&format!("water{i}_free"))?)))
        .collect::<Result<Vec<_>, SimError>>()?;
    Ok(Box::new(Pouring {
        mug,
        bowl,
        bowl_mocap: mocap as usize,
        mug_qpos: world.joint_qpos_addr(world.joint_id("mug_free")?),
        water_qpos,
        gauge,
        objects: vec![mug],
    }))
}

/// Counts the water: balls `water0..water11` against the bowl, and the
/// mug's tilt. Works on any scene with the pouring objects.
pub struct WaterGauge {
    mug: usize,
    mug_inner_radius: f64,
    bowl: usize,
    balls: Vec<usize>,
}

impl WaterGauge {
    pub fn new(world: &World) -> Result<Self, SimError> {
        let balls = (0..WATER_BALLS).map(|i| world.body_id(&format!("water{i}"))).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { mug: world.body_id("mug")?, mug_inner_radius: MUG_INNER_RADIUS, bowl: world.body_id("bowl")?, balls })
    }

    /// Whether a ball centre at `p` is in the bowl: inside its inner radius
    /// (less the ball's own radius, with 1 mm slack), between its floor and
    /// its rim, and not still inside the mug (which may dip into the bowl).
    pub fn in_bowl(&self, world: &World, p: [f64; 3]) -> bool {
        let b = world.body_pos(self.bowl);
        let inside_bowl = dist_xy(p, b) < BOWL_INNER_RADIUS - BALL_RADIUS + 0.001 && p[2] > b[2] && p[2] < b[2] + BOWL_RIM;
        inside_bowl && !self.in_mug(world, p)
    }

    /// Whether a point is inside the mug's cavity (its cylinder, to the rim).
    pub fn in_mug(&self, world: &World, p: [f64; 3]) -> bool {
        let local = world.body_rotation(self.mug).inverse() * (Vector3::from(p) - Vector3::from(world.body_pos(self.mug)));
        local.xy().norm() < self.mug_inner_radius && local.z > MUG_FLOOR - 0.001 && local.z < MUG_HALF_HEIGHT
    }

    /// Balls in the bowl now.
    pub fn count(&self, world: &World) -> usize {
        self.balls.iter().filter(|&&b| self.in_bowl(world, world.body_pos(b))).count()
    }

    /// Fraction of the water in the bowl, 0..1.
    pub fn fraction(&self, world: &World) -> f64 {
        self.count(world) as f64 / self.balls.len() as f64
    }

    /// Angle between the mug's axis and the vertical, radians.
    pub fn tilt(&self, world: &World) -> f64 {
        world.body_mat(self.mug)[8].clamp(-1.0, 1.0).acos()
    }

    /// The pouring success test (module doc).
    pub fn success(&self, world: &World) -> bool {
        let dx = (world.body_pos(self.mug)[0] - world.body_pos(self.bowl)[0]).abs();
        dx < SUCCESS_DX && self.tilt(world) > SUCCESS_TILT && self.fraction(world) >= SUCCESS_FRACTION
    }
}

pub struct Pouring {
    mug: usize,
    bowl: usize,
    bowl_mocap: usize,
    mug_qpos: usize,
    water_qpos: Vec<usize>,
    gauge: WaterGauge,
    objects: Vec<usize>,
}

impl Pouring {
    pub fn gauge(&self) -> &WaterGauge {
        &self.gauge
    }
}

/// Where ball `i` starts, relative to the mug's centre: three layers of
/// four on the mug's floor, each layer turned by 45 degrees.
fn ball_offset(i: usize) -> [f64; 3] {
    let layer = i / 4;
    let a = std::f64::consts::FRAC_PI_2 * (i % 4) as f64 + std::f64::consts::FRAC_PI_4 * layer as f64;
    let r = 0.0135;
    [r * a.cos(), r * a.sin(), MUG_FLOOR + BALL_RADIUS + 0.0005 + layer as f64 * 0.0145]
}

impl Task for Pouring {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::two_apart(rng, ["mug", "bowl"], MIN_SEPARATION, |r| {
            [[r.random_range(0.5..0.64), r.random_range(-0.10..0.12), MUG_HALF_HEIGHT], [r.random_range(0.42..0.65), r.random_range(0.15..0.32), 0.0]]
        })
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let mug = init.get("mug")?;
        let bowl = init.get("bowl")?;
        world.place_free(self.mug_qpos, mug);
        for (i, &a) in self.water_qpos.iter().enumerate() {
            let o = ball_offset(i);
            world.place_free(a, [mug[0] + o[0], mug[1] + o[1], mug[2] + o[2]]);
        }
        world.data_mut().mocap_pos_mut()[self.bowl_mocap] = bowl;
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(super::TABLETOP_TOOL_START)
    }

    fn object_bodies(&self) -> &[usize] {
        &self.objects
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        let ee: [f64; 3] = robot.ee_pose(world).position.into();
        Phase { d_grip: dist(ee, world.body_pos(self.mug)), subgoal: robot.is_grasping(world, self.mug), success: self.gauge.success(world) }
    }

    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(PouringExpert::new(self, robot, noise, seed))
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Above,
    Descend,
    /// Forward (+x) onto the mug: the sphere until it touches the handle,
    /// the UR5 until its fingers are around the mug.
    Reach,
    Close(usize),
    /// Open and back out along the reach direction after a missed grasp.
    Back(usize),
    Lift,
    Carry,
    /// Sphere only: down beside the bowl, the mug's bottom below the rim.
    Lower,
    /// Sphere: along a path that catches the mug's bottom on the bowl's
    /// wall and tips it over the rim. UR5: turns the tool about world x.
    /// (waypoint, steps spent on it)
    Tip(usize, usize),
}

/// Sphere: behind the mug, onto its -x wall, grasp (the weld holds the mug's
/// centre but lets it turn), up, beside the bowl, down so that the mug's
/// bottom is below the rim, then toward the bowl and up: the bottom catches
/// on the bowl's wall and the mug tips over the rim, mouth first.
/// UR5: grasp the mug from its -y side (tool along +y, fingers across x,
/// the palm over the handle), up, beside the bowl, turn the tool about
/// world x (pointing it down, the wrist away from the bowl) until the mouth
/// points into the bowl.
struct PouringExpert {
    robot: RobotKind,
    mug: usize,
    bowl: usize,
    stage: Stage,
    path: Waypoint,
    /// Like `path`, with a quarter of its noise.
    fine: Waypoint,
    offset: [f64; 2],
    /// Tool orientation for the grasp (UR5).
    grasp_rotation: UnitQuaternion<f64>,
    /// How far the UR5 turns the mug, radians.
    pour_angle: f64,
    /// Tool position relative to the mug's centre when it took the mug.
    hold_offset: Option<[f64; 3]>,
    /// The mug's centre in the tool frame when it was taken.
    tool_hold: Option<Vector3<f64>>,
    gauge: WaterGauge,
}

const HOVER: f64 = 0.17;
const CLOSE_STEPS: usize = 6;
/// The sphere's centre behind the mug's centre (-x) when it touches its wall.
const SPHERE_BEHIND: f64 = 0.035 + 0.03;
/// The sphere's tipping path, mug centre relative to the bowl (y, z).
/// It ends with the mug's centre low inside the rim, so that the mug,
/// its bottom resting on the rim, points its mouth down into the bowl.
const TIP_PATH: [[f64; 2]; 8] =
    [[-0.14, 0.075], [-0.115, 0.078], [-0.085, 0.09], [-0.06, 0.1], [-0.05, 0.085], [-0.04, 0.07], [-0.035, 0.058], [-0.035, 0.058]];
/// The sphere tips the mug this far in front (+x) of the bowl's centre, so
/// that the hand (behind the mug) stays clear of the bowl's wall.
const TIP_DX: f64 = 0.03;
const TIP_STEPS: usize = 6;
/// The UR5 grasps from beside the mug (-y), fingers across x, and starts
/// this far from it.
const UR5_BEHIND: f64 = 0.09;

impl PouringExpert {
    fn new(task: &Pouring, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let mut path = Waypoint::new(0.03, noise, seed);
        let offset = path.draw_offset();
        let fine = Waypoint::new(0.03, ExpertNoise { std: noise.std * 0.25, offset: noise.offset }, seed ^ 0xF1E);
        // Tool z (approach) along world +y, fingers opening along world x.
        let m = nalgebra::Matrix3::from_columns(&[Vector3::z(), Vector3::x(), Vector3::y()]);
        let grasp_rotation = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m));
        Self {
            robot,
            mug: task.mug,
            bowl: task.bowl,
            stage: Stage::Above,
            path,
            fine,
            offset: [offset[0] * 0.3, offset[1] * 0.3],
            grasp_rotation,
            pour_angle: 1.75 + offset[0] * 5.0,
            hold_offset: None,
            tool_hold: None,
            gauge: WaterGauge { mug: task.gauge.mug, mug_inner_radius: task.gauge.mug_inner_radius, bowl: task.gauge.bowl, balls: task.gauge.balls.clone() },
        }
    }
}

impl Expert for PouringExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let ur5 = self.robot == RobotKind::Ur5;
        let mug = world.body_pos(self.mug);
        let bowl = world.body_pos(self.bowl);
        let grasped = robot.is_grasping(world, self.mug);
        // Held: the robot reports a grasp, or the mug still sits where it sat
        // in the tool's frame when taken (finger contacts flicker).
        let in_tool = pose.rotation.inverse() * (Vector3::from(mug) - pose.position);
        let holding = grasped || self.tool_hold.is_some_and(|o| (in_tool - o).norm() < 0.015);
        if !holding {
            self.tool_hold = None;
        }
        let mut rotation = self.grasp_rotation;
        // Grasp point relative to the mug's centre: the UR5's pads around
        // its middle, the sphere against the handle.
        let hold = if ur5 { [self.offset[0], self.offset[1], 0.025] } else { [-SPHERE_BEHIND + 0.005, self.offset[1], 0.005] };
        // Both come down beside the mug, clear of it, then reach in along
        // `dir`: the sphere from -x (onto the -x wall), the UR5 from -y.
        let (back, dir) = if ur5 { (UR5_BEHIND, [0.0, 1.0]) } else { (0.04, [1.0, 0.0]) };
        let at = |h: f64| [mug[0] + hold[0], mug[1] + hold[1], h];
        // Steer the mug's centre to `goal`: the tool keeps the offset it had
        // from the mug's centre when it took it (a fixed offset, so that the
        // mug's jolts against the bowl do not feed back into the command).
        let held = self.hold_offset.unwrap_or([0.0; 3]);
        let steer = |goal: [f64; 3]| [goal[0] + held[0], goal[1] + held[1], goal[2] + held[2]];
        let (target, close) = loop {
            match self.stage {
                Stage::Above => {
                    let t = [mug[0] + hold[0] - back * dir[0], mug[1] + hold[1] - back * dir[1], HOVER];
                    let turned = !ur5 || (rotation * pose.rotation.inverse()).angle() < 0.06;
                    if dist_xy(ee, t) < 0.006 && (ee[2] - HOVER).abs() < 0.03 && turned {
                        self.stage = Stage::Descend;
                        continue;
                    }
                    break (t, false);
                }
                Stage::Descend => {
                    let t = [mug[0] + hold[0] - back * dir[0], mug[1] + hold[1] - back * dir[1], mug[2] + hold[2]];
                    if dist_xy(ee, t) > 0.015 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (ee[2] - t[2]).abs() < 0.006 {
                        self.stage = Stage::Reach;
                        continue;
                    }
                    break (t, false);
                }
                Stage::Reach => {
                    let t = at(mug[2] + hold[2]);
                    let touched = !ur5 && robot.touched_bodies(world).contains(&self.mug);
                    let short = (t[0] - ee[0]) * dir[0] + (t[1] - ee[1]) * dir[1];
                    if short < 0.003 || touched {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    // The UR5's open fingers clear the mug by 5 mm a side:
                    // square up sideways first, then go in.
                    let side = (t[0] - ee[0]) * dir[1] - (t[1] - ee[1]) * dir[0];
                    if ur5 && side.abs() > 0.002 {
                        let t = [ee[0] + (t[0] - ee[0]) * dir[1].abs(), ee[1] + (t[1] - ee[1]) * dir[0].abs(), t[2]];
                        break (t, false);
                    }
                    break (t, false);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS || (grasped && n >= CLOSE_STEPS / 2) {
                        self.stage = if grasped { Stage::Lift } else { Stage::Back(0) };
                        self.hold_offset = grasped.then_some([ee[0] - mug[0], ee[1] - mug[1], ee[2] - mug[2]]);
                        self.tool_hold = grasped.then_some(in_tool);
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break (at(mug[2] + hold[2]), true);
                }
                Stage::Back(n) => {
                    // Open in place first, so as not to drag the mug along.
                    if n < 3 {
                        self.stage = Stage::Back(n + 1);
                        break (ee, false);
                    }
                    let t = [mug[0] + hold[0] - back * dir[0], mug[1] + hold[1] - back * dir[1], ee[2]];
                    if dist_xy(ee, t) < 0.01 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    break (t, false);
                }
                Stage::Lift => {
                    if !holding {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if mug[2] > HOVER - 0.02 {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    break ([ee[0], ee[1], (ee[2] + 0.015).min(HOVER + 0.01)], true);
                }
                Stage::Carry => {
                    if !holding {
                        self.stage = Stage::Above;
                        continue;
                    }
                    let goal = if ur5 { [bowl[0], bowl[1] - 0.11, HOVER - 0.05] } else { [bowl[0] + TIP_DX, bowl[1] + TIP_PATH[0][0], HOVER] };
                    if dist_xy(mug, goal) < 0.01 && (!ur5 || (mug[2] - goal[2]).abs() < 0.02) {
                        self.stage = if ur5 { Stage::Tip(0, 0) } else { Stage::Lower };
                        continue;
                    }
                    break (steer(goal), true);
                }
                Stage::Lower => {
                    let goal = [bowl[0] + TIP_DX, bowl[1] + TIP_PATH[0][0], TIP_PATH[0][1]];
                    if (mug[2] - goal[2]).abs() < 0.006 {
                        self.stage = Stage::Tip(1, 0);
                        continue;
                    }
                    break (steer(goal), true);
                }
                Stage::Tip(k, n) => {
                    if ur5 {
                        rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -self.pour_angle) * self.grasp_rotation;
                        break (steer([bowl[0], bowl[1] - 0.11, HOVER - 0.05]), true);
                    }
                    // The hand follows the path; the mug, caught on the wall,
                    // lags it. Next waypoint once the hand is there or after
                    // TIP_STEPS steps.
                    let p = TIP_PATH[k.min(TIP_PATH.len() - 1)];
                    let t = steer([bowl[0] + TIP_DX, bowl[1] + p[0], p[1]]);
                    if k + 1 < TIP_PATH.len() && (dist(ee, t) < 0.006 || n >= TIP_STEPS) {
                        self.stage = Stage::Tip(k + 1, 0);
                        continue;
                    }
                    self.stage = Stage::Tip(k, n + 1);
                    break (t, true);
                }
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, ?mug, grasped, tilt = self.gauge.tilt(world), water = self.gauge.count(world), "pouring expert");
        // Slow while tipping, so that the water runs out rather than flies.
        self.path.max_step = if matches!(self.stage, Stage::Tip(..)) { 0.012 } else { 0.03 };
        let rot = ur5.then_some((rotation, pose.rotation));
        // The UR5's open fingers clear the mug by 5 mm a side: going in and
        // closing, it moves with a quarter of the noise.
        let fine = ur5 && matches!(self.stage, Stage::Reach | Stage::Close(_) | Stage::Back(_));
        let path = if fine { &mut self.fine } else { &mut self.path };
        let command = path.toward(ee, target, close, rot);
        robot.action_for(&command)
    }
}
