//! Meta-World `door-close-v3` (`SawyerDoorCloseEnvV3`): close the door.
//!
//! Reset: the door body in (0.0, 0.85, 0.15)..(0.1, 0.95, 0.15), its hinge
//! open at -1.5708; the goal at the door + (0.2, -0.2, 0). Hand starts at
//! (-0.5, 0.6, 0.2).
//! Success: the handle (geom `handle`) within 0.08 of the goal.

use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::{add, dist, f32s, hand_pos, limits, scipy_quat, state, tcp, uniform, Controller, HAND_LOW, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{JointAddr, SimError, World};
use crate::tasks::{metaworld_asset, Domain, Expert, ExpertNoise, Init, Phase, StateObs, Task, TaskSpec};

pub const SPEC: TaskSpec = TaskSpec {
    name: "door-close",
    domain: Domain::MetaWorld,
    robots: &[RobotKind::Sawyer],
    description: "Close the door.",
    max_steps: MAX_PATH_LENGTH,
    scene,
    build,
};

pub const DOOR_LOW: [f64; 3] = [0.0, 0.85, 0.15];
pub const DOOR_HIGH: [f64; 3] = [0.1, 0.95, 0.15];
pub const GOAL_OFFSET: [f64; 3] = [0.2, -0.2, 0.0];
/// The hinge angle the door starts at (open): Meta-World's literal, not
/// -pi/2, so that its states are matched to the last digit.
#[allow(clippy::approx_constant)]
pub const OPEN_ANGLE: f64 = -1.5708;
pub const SUCCESS_DIST: f64 = 0.08;

fn scene(_robot: RobotKind) -> PathBuf {
    metaworld_asset("sawyer_xyz/sawyer_door_pull.xml")
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let handle = world.geom_id("handle")?;
    let door_link = world.geom_body(handle);
    Ok(Box::new(DoorClose {
        door: world.body_id("door")?,
        door_link,
        handle,
        hinge: world.joint_addr(world.joint_id("doorjoint")?),
        common: super::Common::new(world, vec![door_link], "goal")?,
    }))
}

pub struct DoorClose {
    /// The door's frame, placed at the reset.
    door: usize,
    /// The body with the handle's geom, which the flow tracks.
    door_link: usize,
    handle: usize,
    /// The hinge (opened at the reset).
    hinge: JointAddr,
    common: super::Common,
}

impl Task for DoorClose {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::of([("door", uniform(rng, DOOR_LOW, DOOR_HIGH))])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let door = init.get("door")?;
        self.common.set_goal(world, add(door, GOAL_OFFSET));
        super::set_model_body_pos(world, self.door, door);
        Ok(())
    }

    fn after_robot_reset(&mut self, world: &mut World, _init: &Init) -> Result<(), SimError> {
        let d = world.data_mut();
        d.qpos_mut()[self.hinge.qpos] = OPEN_ANGLE;
        d.qvel_mut()[self.hinge.dof] = 0.0;
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(f32s([-0.5, 0.6, 0.2]))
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
        let handle = world.data().geom_xpos()[self.handle];
        Phase {
            d_grip: dist(tcp(world, robot), handle),
            subgoal: robot.touched_bodies(world).contains(&self.door_link),
            success: dist(handle, self.common.target) <= SUCCESS_DIST,
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let p = world.data().geom_xpos()[self.handle];
        let q = scipy_quat(&world.data().geom_xmat()[self.handle]);
        Some(state(world, robot, &[p[0], p[1], p[2], q[0], q[1], q[2], q[3]], self.common.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(DoorCloseExpert { handle: self.handle, goal_site: self.common.goal_site, control: Controller::new(noise, seed) })
    }
}

/// After Meta-World's `SawyerDoorCloseV3Policy`: rise above the open door,
/// come over the outer side of its handle, go down beside it and push it
/// round toward the goal.
struct DoorCloseExpert {
    handle: usize,
    goal_site: usize,
    control: Controller,
}

impl Expert for DoorCloseExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let offset = self.control.episode_offset();
        let hand = hand_pos(world, robot);
        let door = add(world.data().geom_xpos()[self.handle], [0.05, 0.12, 0.1]);
        let goal = world.site_pos(self.goal_site);
        let target = if hand[0] > door[0] {
            if hand[2] < door[2] + 0.2 {
                [hand[0], hand[1], door[2] + 0.25]
            } else {
                add([door[0] - 0.02, door[1], hand[2]], offset)
            }
        } else if (hand[2] - door[2]).abs() > 0.04 {
            add(door, [-0.02, 0.0, 0.0])
        } else {
            goal
        };
        self.control.action(hand, target, 25.0, 1.0)
    }
}
