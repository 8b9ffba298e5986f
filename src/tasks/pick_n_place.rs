//! Pick-n-place (Im2Flow2Act): put the red mug onto the green plate.
//! Ranges: mug x in [0.42, 0.76], y in [-0.10, 0.02]; plate x in
//! [0.42, 0.65], y in [0.24, 0.32]; the two at least 0.15 m apart.
//! Success: mug within 0.1 m of the plate (xy), resting on it (its bottom
//! less than 0.03 m above the plate's top) and standing (its axis within 30
//! degrees of vertical). That is TASKS.md's test and Im2Flow2Act's
//! `check_success` (which looks at the mug's position only) plus the
//! standing test: without it a mug knocked over on the table within 0.1 m
//! of the plate counted (lying on its side, its bottom site is 0.023 m above
//! the plate's top), and RL policies learned to push the mug over there
//! instead of carrying it. Neither test asks for the gripper to let go; the
//! stricter test that does is `Task::released` (`rl.require_release`, and
//! `eval` counts it beside the task's test).

use nalgebra::UnitQuaternion;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::expert::{dist, dist_xy, Expert, ExpertNoise, Waypoint};
use super::{asset, Domain, Init, Phase, Task, TaskSpec};
use crate::robots::{Robot, RobotKind};
use crate::sim::{SimError, World};

pub const SPEC: TaskSpec = TaskSpec {
    name: "pick-n-place",
    domain: Domain::Im2Flow2Act,
    robots: &[RobotKind::Sphere, RobotKind::Ur5],
    description: "Put the red mug onto the green plate.",
    max_steps: 100,
    scene,
    build,
};

const MUG_HALF_HEIGHT: f64 = 0.045;
const PLATE_HALF_HEIGHT: f64 = 0.005;
const MIN_SEPARATION: f64 = 0.15;
const SUCCESS_XY: f64 = 0.1;
const SUCCESS_Z: f64 = 0.03;
/// cos(60 degrees): a mug tilted further has fallen over. Neither the
/// scripted expert nor a policy stands it up again, so the episode has
/// failed (`Task::failed`).
const FALLEN_UPRIGHT: f64 = 0.5;
/// cos(30 degrees): the mug's axis against the vertical.
const SUCCESS_UPRIGHT: f64 = 0.866_025_403_784_438_6;

fn scene(robot: RobotKind) -> PathBuf {
    asset(&format!("scenes/pick_n_place_{}.xml", robot.name()))
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let mug = world.body_id("mug")?;
    let plate = world.body_id("plate")?;
    let plate_mocap = world.model().body_mocapid()[plate];
    Ok(Box::new(PickNPlace {
        mug,
        plate,
        plate_mocap: plate_mocap as usize,
        mug_qpos: world.joint_qpos_addr(world.joint_id("mug_free")?),
        mug_bottom: world.site_id("mug_bottom")?,
        plate_top: world.site_id("plate_top")?,
        objects: vec![mug],
    }))
}

pub struct PickNPlace {
    mug: usize,
    plate: usize,
    plate_mocap: usize,
    mug_qpos: usize,
    mug_bottom: usize,
    plate_top: usize,
    objects: Vec<usize>,
}

impl Task for PickNPlace {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::two_apart(rng, ["mug", "plate"], MIN_SEPARATION, |r| {
            [[r.random_range(0.42..0.76), r.random_range(-0.10..0.02), MUG_HALF_HEIGHT], [r.random_range(0.42..0.65), r.random_range(0.24..0.32), PLATE_HALF_HEIGHT]]
        })
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let mug = init.get("mug")?;
        let plate = init.get("plate")?;
        world.place_free(self.mug_qpos, mug);
        world.data_mut().mocap_pos_mut()[self.plate_mocap] = plate;
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(super::TABLETOP_TOOL_START)
    }

    fn object_bodies(&self) -> &[usize] {
        &self.objects
    }

    fn goal_position(&self, world: &World) -> Option<[f64; 3]> {
        Some(world.body_pos(self.plate))
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        let t = self.tests(world, robot);
        Phase { d_grip: t.d_grip, subgoal: t.grasped, success: t.near && t.resting && t.standing }
    }

    fn unmet(&self, world: &World, robot: &dyn Robot) -> Vec<&'static str> {
        let t = self.tests(world, robot);
        [(t.near, "near the plate"), (t.resting, "resting on it"), (t.standing, "standing")].into_iter().filter(|(ok, _)| !ok).map(|(_, name)| name).collect()
    }

    fn released(&self, world: &World, robot: &dyn Robot) -> bool {
        !robot.is_grasping(world, self.mug)
    }

    fn failed(&self, world: &World, _robot: &dyn Robot) -> bool {
        world.body_mat(self.mug)[8] < FALLEN_UPRIGHT
    }

    fn expert(&self, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(PickNPlaceExpert::new(self, robot, noise, seed))
    }
}

/// The parts of the success test.
struct SuccessTests {
    d_grip: f64,
    grasped: bool,
    near: bool,
    resting: bool,
    standing: bool,
}

impl PickNPlace {
    fn tests(&self, world: &World, robot: &dyn Robot) -> SuccessTests {
        let mug = world.body_pos(self.mug);
        let ee: [f64; 3] = robot.ee_pose(world).position.into();
        let above = world.site_pos(self.mug_bottom)[2] - world.site_pos(self.plate_top)[2];
        SuccessTests {
            d_grip: dist(ee, mug),
            grasped: robot.is_grasping(world, self.mug),
            near: dist_xy(mug, world.body_pos(self.plate)) < SUCCESS_XY,
            resting: above < SUCCESS_Z,
            // Row-major rotation: element 8 is the world z of the mug's axis.
            standing: world.body_mat(self.mug)[8] > SUCCESS_UPRIGHT,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Above,
    Descend,
    Close(usize),
    Lift,
    Carry,
    Lower,
    Release(usize),
    Retreat,
}

/// Above the mug, down, grasp, up, over the plate, down, release, up.
/// A grasp that did not take is retried from the top.
struct PickNPlaceExpert {
    robot: RobotKind,
    mug: usize,
    plate: usize,
    mug_bottom: usize,
    plate_top: usize,
    stage: Stage,
    path: Waypoint,
    offset: [f64; 2],
    /// Tool height above the mug's bottom while holding it.
    hold_height: f64,
    /// Tool position relative to the mug's centre when it took the mug.
    hold_offset: Option<[f64; 3]>,
    /// Tool orientation to hold (the start orientation).
    rotation: Option<UnitQuaternion<f64>>,
}

const HOVER: f64 = 0.17;
const CLOSE_STEPS: usize = 4;
/// Stage tolerances (metres). They are loose enough that the expert still
/// moves on with exploration-sized noise on its actions (`envs check
/// --action-noise`, about 1 cm per step at 0.3): with a 4 mm alignment
/// test it hovered above the mug until the time limit instead.
const ALIGNED: f64 = 0.01;
const MISALIGNED: f64 = 0.025;
const AT_HEIGHT: f64 = 0.01;
const OVER_PLATE: f64 = 0.025;

impl PickNPlaceExpert {
    fn new(task: &PickNPlace, robot: RobotKind, noise: ExpertNoise, seed: u64) -> Self {
        let mut path = Waypoint::new(0.03, noise, seed);
        let offset = path.draw_offset();
        Self {
            robot,
            mug: task.mug,
            plate: task.plate,
            mug_bottom: task.mug_bottom,
            plate_top: task.plate_top,
            stage: Stage::Above,
            path,
            offset: [offset[0] * 0.3, offset[1] * 0.3],
            hold_height: 0.0,
            hold_offset: None,
            rotation: None,
        }
    }

    /// Tool height at which it takes the mug: the sphere presses on its
    /// top, the gripper's pads close around its middle.
    /// (Heights from the mug resting upright on the table, so that a mug
    /// pushed upward cannot pull the target along with it.)
    fn grasp_z(&self) -> f64 {
        match self.robot {
            RobotKind::Sphere => 2.0 * MUG_HALF_HEIGHT + 0.026,
            _ => MUG_HALF_HEIGHT + 0.01,
        }
    }
}

impl Expert for PickNPlaceExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let pose = robot.ee_pose(world);
        let ee: [f64; 3] = pose.position.into();
        let rotation = *self.rotation.get_or_insert(pose.rotation);
        let rot = (self.robot == RobotKind::Ur5).then_some((rotation, pose.rotation));
        let mug = world.body_pos(self.mug);
        let plate = world.body_pos(self.plate);
        // Held: the robot reports a grasp, or the mug still moves with the
        // tool as it did when taken (contacts flicker; a grip does not).
        let grasped = robot.is_grasping(world, self.mug)
            || self.hold_offset.is_some_and(|o| dist([ee[0] - o[0], ee[1] - o[1], ee[2] - o[2]], mug) < 0.012);
        let over_mug = [mug[0] + self.offset[0], mug[1] + self.offset[1]];
        let (target, close) = loop {
            match self.stage {
                Stage::Above => {
                    let t = [over_mug[0], over_mug[1], HOVER];
                    if dist_xy(ee, t) < ALIGNED && (ee[2] - HOVER).abs() < 0.03 {
                        self.stage = Stage::Descend;
                        continue;
                    }
                    break (t, false);
                }
                Stage::Descend => {
                    let t = [over_mug[0], over_mug[1], self.grasp_z()];
                    if dist_xy(ee, t) > MISALIGNED {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (ee[2] - t[2]).abs() < AT_HEIGHT {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break (t, false);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        if grasped {
                            self.hold_height = ee[2] - world.site_pos(self.mug_bottom)[2];
                            self.hold_offset = Some([ee[0] - mug[0], ee[1] - mug[1], ee[2] - mug[2]]);
                            self.stage = Stage::Lift;
                        } else {
                            self.stage = Stage::Above;
                        }
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break ([over_mug[0], over_mug[1], self.grasp_z()], true);
                }
                Stage::Lift => {
                    if !grasped {
                        self.hold_offset = None;
                        self.stage = Stage::Above;
                        continue;
                    }
                    // Slowly at first, while the grip settles.
                    let t = [ee[0], ee[1], (ee[2] + 0.012).min(HOVER)];
                    if ee[2] > HOVER - 0.02 {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    break (t, true);
                }
                Stage::Carry => {
                    if !grasped {
                        self.hold_offset = None;
                        self.stage = Stage::Above;
                        continue;
                    }
                    // Steer the mug (not the tool) over the plate.
                    let t = [plate[0] + ee[0] - mug[0], plate[1] + ee[1] - mug[1], HOVER];
                    if dist_xy(mug, plate) < OVER_PLATE {
                        self.stage = Stage::Lower;
                        continue;
                    }
                    break (t, true);
                }
                Stage::Lower => {
                    if !grasped {
                        self.stage = Stage::Retreat;
                        continue;
                    }
                    let z = world.site_pos(self.plate_top)[2] + 0.01 + self.hold_height;
                    let t = [plate[0] + ee[0] - mug[0], plate[1] + ee[1] - mug[1], z];
                    if ee[2] - z < AT_HEIGHT {
                        self.stage = Stage::Release(0);
                        continue;
                    }
                    break (t, true);
                }
                Stage::Release(n) => {
                    self.hold_offset = None;
                    if n >= CLOSE_STEPS {
                        self.stage = Stage::Retreat;
                        continue;
                    }
                    self.stage = Stage::Release(n + 1);
                    break (ee, false);
                }
                Stage::Retreat => break ([ee[0], ee[1], HOVER], false),
            }
        };
        tracing::debug!(stage = ?self.stage, ?ee, ?mug, grasped, "pick-n-place expert");
        let command = self.path.toward(ee, target, close, rot);
        robot.action_for(&command)
    }
}

