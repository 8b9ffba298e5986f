//! Meta-World `stick-pull-v3` (`SawyerStickPullEnvV3`): pick up the stick,
//! insert it into the kettle's handle and pull the kettle to the target.
//!
//! Reset: the stick in (-0.1, 0.55)..(0.0, 0.65) at z 0.02, the target in
//! (0.35, 0.45)..(0.45, 0.55) at z 0.02, both drawn again while their xy
//! distance is under 0.1; the kettle's slide joints at (0, 0.09), which
//! puts it at (0.2, 0.69). Hand starts at (0, 0.6, 0.2); the hand may go
//! back to y = 0.35 here.
//! Success: the handle's insertion site within 0.12 of the target, with the
//! stick inserted (its end past the handle in x, within 0.04 in y and 0.06
//! in z).
//! Init names: `stick` and `goal`. Seeded draws put both at z = 0.02 as
//! Meta-World does (it draws a z and drops it); an explicit init is taken
//! as given.

use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::{add, dist, dist_xy, hand_pos, limits, scipy_quat, state, tcp, uniform, Controller, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{JointAddr, SimError, World};
use crate::tasks::{metaworld_asset, Domain, Expert, ExpertNoise, Init, Phase, StateObs, Task, TaskSpec};

pub const SPEC: TaskSpec = TaskSpec {
    name: "stick-pull",
    domain: Domain::MetaWorld,
    robots: &[RobotKind::Sawyer],
    description: "Pick up the stick, insert it into the kettle handle and pull the kettle to the target.",
    max_steps: MAX_PATH_LENGTH,
    scene,
    build,
};

pub const STICK_LOW: [f64; 3] = [-0.1, 0.55, 0.0];
pub const STICK_HIGH: [f64; 3] = [0.0, 0.65, 0.001];
pub const GOAL_LOW: [f64; 3] = [0.35, 0.45, 0.0199];
pub const GOAL_HIGH: [f64; 3] = [0.45, 0.55, 0.0201];
/// The height Meta-World puts both the stick and the target at.
pub const HEIGHT: f64 = 0.02;
/// Drawn again while the stick and the target are closer than this in xy.
pub const MIN_XY: f64 = 0.1;
/// The kettle's slide joints (x, y) at reset.
pub const KETTLE_SLIDE: [f64; 2] = [0.0, 0.09];
pub const HAND_LOW: [f64; 3] = [-0.5, 0.35, 0.05];
pub const SUCCESS_DIST: f64 = 0.12;

fn scene(_robot: RobotKind) -> PathBuf {
    metaworld_asset("sawyer_xyz/sawyer_stick_obj.xml")
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let (stick, free) = super::free_body(world, "stick")?;
    let kettle = world.body_id("object")?;
    let stick_geoms = super::body_of_geom(world, "objGeom")?;
    let kettle_geoms = super::child_of(world, kettle, "object")?;
    Ok(Box::new(StickPull {
        stick,
        stick_geoms,
        stick_joint: world.joint_addr(free),
        kettle_slide: world.joint_addr(world.joint_id("obj_slidex")?),
        stick_end: world.site_id("stick_end")?,
        insertion: world.site_id("insertion")?,
        common: super::Common::new(world, vec![stick_geoms, kettle_geoms], "goal")?,
    }))
}

pub struct StickPull {
    stick: usize,
    /// The bodies holding the stick's and the kettle's geoms.
    stick_geoms: usize,
    /// The stick's free joint and the kettle's x slide (set at the reset).
    stick_joint: JointAddr,
    kettle_slide: JointAddr,
    stick_end: usize,
    insertion: usize,
    common: super::Common,
}

impl StickPull {
    /// Meta-World's `_stick_is_inserted`.
    pub fn inserted(handle: [f64; 3], end: [f64; 3]) -> bool {
        end[0] >= handle[0] && (end[1] - handle[1]).abs() <= 0.04 && (end[2] - handle[2]).abs() <= 0.06
    }

    pub fn success_at(handle: [f64; 3], end: [f64; 3], target: [f64; 3]) -> bool {
        dist(handle, target) <= SUCCESS_DIST && Self::inserted(handle, end)
    }
}

impl Task for StickPull {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        // The test is in the plane, so the heights can be set before it.
        Init::two_apart(rng, ["stick", "goal"], MIN_XY, |r| {
            let (s, g) = (uniform(r, STICK_LOW, STICK_HIGH), uniform(r, GOAL_LOW, GOAL_HIGH));
            [[s[0], s[1], HEIGHT], [g[0], g[1], HEIGHT]]
        })
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        init.get("stick")?;
        self.common.set_goal(world, init.get("goal")?);
        Ok(())
    }

    fn after_robot_reset(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let stick = init.get("stick")?;
        let d = world.data_mut();
        let (s, k) = (self.stick_joint, self.kettle_slide);
        d.qpos_mut()[s.qpos..s.qpos + 3].copy_from_slice(&stick);
        d.qvel_mut()[s.dof..s.dof + 6].fill(0.0);
        d.qpos_mut()[k.qpos..k.qpos + 2].copy_from_slice(&KETTLE_SLIDE);
        // Meta-World's `_set_obj_xyz` zeroes qvel[16:18]; the kettle's slides
        // are dofs 15 and 16, so the x slide keeps the speed the hand reset
        // gave it (the arm brushes the kettle on its way to the start) and
        // the kettle drifts toward +x early in every episode. Kept as it is.
        let qvel = d.qvel_mut();
        let end = (k.dof + 3).min(qvel.len());
        qvel[k.dof + 1..end].fill(0.0);
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some([0.0, 0.6, 0.2])
    }

    fn sawyer_limits(&self) -> Option<SawyerLimits> {
        Some(limits(HAND_LOW))
    }

    fn object_bodies(&self) -> &[usize] {
        &self.common.objects
    }

    fn camera(&self) -> &'static str {
        "corner"
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        Phase {
            d_grip: dist(tcp(world, robot), world.body_pos(self.stick)),
            subgoal: robot.is_grasping(world, self.stick_geoms),
            success: Self::success_at(world.site_pos(self.insertion), world.site_pos(self.stick_end), self.common.target),
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let s = world.body_pos(self.stick);
        let q = scipy_quat(&world.body_mat(self.stick));
        let h = world.site_pos(self.insertion);
        let objects = [s[0], s[1], s[2], q[0], q[1], q[2], q[3], h[0], h[1], h[2], 0.0, 0.0, 0.0, 0.0];
        Some(state(world, robot, &objects, self.common.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(StickPullExpert {
            stick: self.stick,
            stick_end: self.stick_end,
            insertion: self.insertion,
            goal_site: self.common.goal_site,
            control: Controller::new(noise, seed),
            stage: Stage::Above,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Above,
    Down,
    Close(usize),
    Carry,
    Pull,
}

const CLOSE_STEPS: usize = 10;
/// Meta-World's grip effort on the stick.
const GRIP: f64 = 0.7;

/// After Meta-World's `SawyerStickPullV3Policy`: above the stick (1.5 cm
/// behind its middle), down, grasp, up to the kettle handle's height, in
/// line with it, slide the stick in, and drag the kettle to the target.
/// Unlike Meta-World's policy it keeps a stage (it closes only once down),
/// steers the stick rather than the hand (a grasp that let the stick sag
/// still reaches the handle), pulls until the handle, not the hand, is at
/// the target, and goes back to inserting when the stick comes out.
struct StickPullExpert {
    stick: usize,
    stick_end: usize,
    insertion: usize,
    goal_site: usize,
    control: Controller,
    stage: Stage,
}

impl Expert for StickPullExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let offset = self.control.episode_offset();
        let hand = hand_pos(world, robot);
        let stick = add(world.body_pos(self.stick), [-0.015, 0.0, 0.03]);
        let handle = world.site_pos(self.insertion);
        let kettle = add(handle, [-0.015, 0.0, 0.03]);
        let end = world.site_pos(self.stick_end);
        let goal = world.site_pos(self.goal_site);
        // Where the hand goes to put the grasp point at `want`.
        let steer = |want: [f64; 3]| [want[0] + hand[0] - stick[0], want[1] + hand[1] - stick[1], want[2] + hand[2] - stick[2]];
        let (target, grip) = loop {
            match self.stage {
                Stage::Above => {
                    let above = add(add(stick, [0.0, 0.0, 0.1]), [0.5 * offset[0], 0.5 * offset[1], 0.0]);
                    if dist_xy(hand, above) < 0.01 {
                        self.stage = Stage::Down;
                        continue;
                    }
                    break (above, -1.0);
                }
                Stage::Down => {
                    if dist_xy(hand, stick) > 0.02 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (hand[2] - stick[2]).abs() < 0.01 {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break (stick, -1.0);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break (stick, GRIP);
                }
                Stage::Carry => {
                    if dist_xy(hand, stick) > 0.03 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    // Well in (with a margin on Meta-World's own test).
                    if end[0] >= handle[0] + 0.01 && (end[1] - handle[1]).abs() <= 0.03 && (end[2] - handle[2]).abs() <= 0.05 {
                        self.stage = Stage::Pull;
                        continue;
                    }
                    let t = if (stick[2] - kettle[2]).abs() > 0.02 {
                        [hand[0], hand[1], steer(kettle)[2]]
                    } else if (stick[1] - kettle[1]).abs() > 0.02 {
                        steer([stick[0], kettle[1], kettle[2]])
                    } else {
                        steer(kettle)
                    };
                    break (t, GRIP);
                }
                Stage::Pull => {
                    if dist_xy(hand, stick) > 0.03 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if !StickPull::inserted(handle, end) {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    // Drag the handle 2 cm past the target in x, down at the
                    // target's height as Meta-World's policy does.
                    break ([hand[0] + goal[0] + 0.02 - handle[0], hand[1] + goal[1] - handle[1], goal[2]], GRIP);
                }
            }
        };
        self.control.action(hand, target, 25.0, grip)
    }
}
