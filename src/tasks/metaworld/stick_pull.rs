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

use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::{add, dist, dist_xy, hand_pos, limits, scipy_quat, state, tcp, uniform, Controller, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{SimError, World};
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
    let stick = world.body_id("stick")?;
    let free = world.model().body_jntadr()[stick];
    if free < 0 {
        return Err(SimError::UnknownName { kind: "free joint of body", name: "stick".into() });
    }
    let kettle = world.body_id("object")?;
    let stick_geoms = super::body_of_geom(world, "objGeom")?;
    let kettle_geoms = super::child_of(world, kettle, "object")?;
    let slide_x = world.joint_id("obj_slidex")?;
    Ok(Box::new(StickPull {
        stick,
        stick_geoms,
        stick_qpos: world.joint_qpos_addr(free as usize),
        stick_qvel: world.joint_dof_addr(free as usize),
        kettle_qpos: world.joint_qpos_addr(slide_x),
        kettle_qvel: world.joint_dof_addr(slide_x),
        stick_end: world.site_id("stick_end")?,
        insertion: world.site_id("insertion")?,
        goal_site: world.site_id("goal")?,
        target: [0.0; 3],
        objects: vec![stick_geoms, kettle_geoms],
    }))
}

pub struct StickPull {
    stick: usize,
    /// The bodies holding the stick's and the kettle's geoms.
    stick_geoms: usize,
    stick_qpos: usize,
    stick_qvel: usize,
    kettle_qpos: usize,
    kettle_qvel: usize,
    stick_end: usize,
    insertion: usize,
    goal_site: usize,
    target: [f64; 3],
    objects: Vec<usize>,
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
        loop {
            let stick = uniform(rng, STICK_LOW, STICK_HIGH);
            let goal = uniform(rng, GOAL_LOW, GOAL_HIGH);
            if dist_xy(stick, goal) >= MIN_XY {
                let mut init = Init::default();
                init.positions.insert("stick".into(), [stick[0], stick[1], HEIGHT]);
                init.positions.insert("goal".into(), [goal[0], goal[1], HEIGHT]);
                return init;
            }
        }
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        init.get("stick")?;
        self.target = init.get("goal")?;
        super::set_model_site_pos(world, self.goal_site, self.target);
        Ok(())
    }

    fn after_robot_reset(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let stick = init.get("stick")?;
        let d = world.data_mut();
        d.qpos_mut()[self.stick_qpos..self.stick_qpos + 3].copy_from_slice(&stick);
        d.qvel_mut()[self.stick_qvel..self.stick_qvel + 6].fill(0.0);
        d.qpos_mut()[self.kettle_qpos..self.kettle_qpos + 2].copy_from_slice(&KETTLE_SLIDE);
        // Meta-World's `_set_obj_xyz` zeroes qvel[16:18]; the kettle's slides
        // are dofs 15 and 16, so the x slide keeps the speed the hand reset
        // gave it (the arm brushes the kettle on its way to the start) and
        // the kettle drifts toward +x early in every episode. Kept as it is.
        let qvel = d.qvel_mut();
        let end = (self.kettle_qvel + 3).min(qvel.len());
        qvel[self.kettle_qvel + 1..end].fill(0.0);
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
        &self.objects
    }

    fn camera(&self) -> &'static str {
        "corner"
    }

    fn phase(&self, world: &World, robot: &dyn Robot) -> Phase {
        Phase {
            d_grip: dist(tcp(world, robot), world.body_pos(self.stick)),
            subgoal: robot.is_grasping(world, self.stick_geoms),
            success: Self::success_at(world.site_pos(self.insertion), world.site_pos(self.stick_end), self.target),
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let s = world.body_pos(self.stick);
        let q = scipy_quat(&world.body_mat(self.stick));
        let h = world.site_pos(self.insertion);
        let objects = [s[0], s[1], s[2], q[0], q[1], q[2], q[3], h[0], h[1], h[2], 0.0, 0.0, 0.0, 0.0];
        Some(state(world, robot, &objects, self.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(StickPullExpert {
            stick: self.stick,
            insertion: self.insertion,
            goal_site: self.goal_site,
            control: Controller::new(noise, seed),
            offset: None,
        })
    }
}

/// After Meta-World's `SawyerStickPullV3Policy`: above the stick, down,
/// grasp, carry it level with the kettle's handle, slide it in, and drag
/// the kettle to the target.
struct StickPullExpert {
    stick: usize,
    insertion: usize,
    goal_site: usize,
    control: Controller,
    offset: Option<[f64; 3]>,
}

impl Expert for StickPullExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let offset = *self.offset.get_or_insert_with(|| self.control.draw_offset());
        let hand = hand_pos(world, robot);
        let stick = add(world.body_pos(self.stick), [-0.015, 0.0, 0.03]);
        let kettle = add(world.site_pos(self.insertion), [-0.015, 0.0, 0.03]);
        let goal = add(world.site_pos(self.goal_site), [-0.05, 0.0, 0.0]);
        let target = if (stick[0] - kettle[0]).abs() > 0.04 {
            if dist_xy(hand, stick) > 0.02 {
                add(add(stick, [0.0, 0.0, 0.1]), offset)
            } else if (hand[2] - stick[2]).abs() > 0.02 {
                stick
            } else if (stick[1] - kettle[1]).abs() > 0.02 {
                [stick[0], kettle[1], stick[2]]
            } else if (stick[2] - kettle[2]).abs() > 0.02 {
                [stick[0], kettle[1], kettle[2]]
            } else {
                kettle
            }
        } else {
            goal
        };
        let grip = if dist_xy(hand, stick) > 0.02 || (hand[2] - stick[2]).abs() > 0.1 { -1.0 } else { 0.7 };
        self.control.action(hand, target, 25.0, grip)
    }
}
