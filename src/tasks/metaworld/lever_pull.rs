//! Meta-World `lever-pull-v3` (`SawyerLeverPullEnvV3`): pull the lever up.
//!
//! Reset: the lever base in (-0.1, 0.7, 0)..(0.1, 0.8, 0); the goal at the
//! base + (0.12, 0, 0.45) (the handle pointing straight up). Hand starts at
//! (0, 0.4, 0.2); the hand may go down to z = -0.15 here.
//! Success: the lever angle (minus the `LeverAxis` joint) within pi/24 of
//! pi/2.

use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use std::path::PathBuf;

use super::{add, dist, dist_xy, f32s, hand_pos, limits, scipy_quat, state, uniform, Controller, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{SimError, World};
use crate::tasks::{metaworld_asset, Domain, Expert, ExpertNoise, Init, Phase, StateObs, Task, TaskSpec};

pub const SPEC: TaskSpec = TaskSpec {
    name: "lever-pull",
    domain: Domain::MetaWorld,
    robots: &[RobotKind::Sawyer],
    description: "Pull the lever up.",
    max_steps: MAX_PATH_LENGTH,
    scene,
    build,
};

pub const LEVER_LOW: [f64; 3] = [-0.1, 0.7, 0.0];
pub const LEVER_HIGH: [f64; 3] = [0.1, 0.8, 0.0];
/// Meta-World's `LEVER_RADIUS`.
const LEVER_RADIUS: f64 = 0.2;
pub const GOAL_OFFSET: [f64; 3] = [0.12, 0.0, 0.25 + LEVER_RADIUS];
pub const HAND_LOW: [f64; 3] = [-0.5, 0.40, -0.15];
/// Meta-World's reward offset from the hand to the part of it that lifts the lever.
const SHOULDER: [f64; 3] = [0.0, 0.055, 0.07];
/// Success: the lever angle within this of pi/2.
pub const SUCCESS_ANGLE: f64 = PI / 24.0;

fn scene(_robot: RobotKind) -> PathBuf {
    metaworld_asset("sawyer_xyz/sawyer_lever_pull.xml")
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let handle_geom = world.geom_id("objGeom")?;
    let link = world.geom_body(handle_geom);
    Ok(Box::new(LeverPull {
        lever: world.body_id("lever")?,
        link,
        handle_geom,
        lever_start: world.site_id("leverStart")?,
        axis_qpos: world.joint_qpos_addr(world.joint_id("LeverAxis")?),
        common: super::Common::new(world, vec![link], "goal")?,
    }))
}

pub struct LeverPull {
    lever: usize,
    /// The moving link (`lever_link1`).
    link: usize,
    handle_geom: usize,
    lever_start: usize,
    axis_qpos: usize,
    common: super::Common,
}

impl LeverPull {
    /// The lever angle as Meta-World reads it: minus the hinge position.
    pub fn angle(&self, world: &World) -> f64 {
        -world.data().qpos()[self.axis_qpos]
    }

    pub fn success_at(angle: f64) -> bool {
        (angle - PI / 2.0).abs() <= SUCCESS_ANGLE
    }
}

impl Task for LeverPull {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::of([("lever", uniform(rng, LEVER_LOW, LEVER_HIGH))])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let lever = init.get("lever")?;
        self.common.set_goal(world, add(lever, GOAL_OFFSET));
        super::set_model_body_pos(world, self.lever, lever);
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(f32s([0.0, 0.4, 0.2]))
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
        // The lever is lifted with the hand's "shoulder", not the fingers:
        // d_grip is measured from the point Meta-World's reward uses for it.
        let shoulder = add(hand_pos(world, robot), SHOULDER);
        Phase {
            d_grip: dist(shoulder, world.site_pos(self.lever_start)),
            subgoal: robot.touched_bodies(world).contains(&self.link),
            success: Self::success_at(self.angle(world)),
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let p = world.site_pos(self.lever_start);
        let q = scipy_quat(&world.data().geom_xmat()[self.handle_geom]);
        Some(state(world, robot, &[p[0], p[1], p[2], q[0], q[1], q[2], q[3]], self.common.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(LeverPullExpert { lever_start: self.lever_start, control: Controller::new(noise, seed) })
    }
}

/// After Meta-World's `SawyerLeverPullV3Policy`: below the lever's end,
/// up to it (the hand's shoulder under the handle), then up and forward,
/// lifting it.
struct LeverPullExpert {
    lever_start: usize,
    control: Controller,
}

impl Expert for LeverPullExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let hand = hand_pos(world, robot);
        let lever = add(world.site_pos(self.lever_start), [0.0, -0.055, 0.0]);
        let target = if dist_xy(hand, lever) > 0.02 {
            add(lever, [0.0, 0.0, -0.1])
        } else if (hand[2] - lever[2]).abs() > 0.02 {
            lever
        } else {
            add(lever, [0.0, 0.08, 0.02])
        };
        self.control.action(hand, target, 25.0, 1.0)
    }
}
