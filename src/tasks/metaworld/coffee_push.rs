//! Meta-World `coffee-push-v3` (`SawyerCoffeePushEnvV3`): push the mug to
//! the target under the coffee machine.
//!
//! Reset: the mug in (-0.1, 0.55, -0.001)..(0.1, 0.65, 0.001), the target in
//! (-0.05, 0.70, -0.001)..(0.05, 0.75, 0.001), both drawn again while their
//! xy distance is under 0.15; the machine at the target + (0, 0.22, 0).
//! Hand starts at (0, 0.4, 0.2).
//! Success: the mug (body `obj`) within 0.07 of the target.

use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::{add, dist, dist_xy, hand_pos, limits, scipy_quat, state, tcp, uniform, Controller, HAND_LOW, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{SimError, World};
use crate::tasks::{metaworld_asset, Domain, Expert, ExpertNoise, Init, Phase, StateObs, Task, TaskSpec};

pub const SPEC: TaskSpec = TaskSpec {
    name: "coffee-push",
    domain: Domain::MetaWorld,
    robots: &[RobotKind::Sawyer],
    description: "Push the coffee mug to the target under the machine.",
    max_steps: MAX_PATH_LENGTH,
    scene,
    build,
};

pub const MUG_LOW: [f64; 3] = [-0.1, 0.55, -0.001];
pub const MUG_HIGH: [f64; 3] = [0.1, 0.65, 0.001];
pub const GOAL_LOW: [f64; 3] = [-0.05, 0.70, -0.001];
pub const GOAL_HIGH: [f64; 3] = [0.05, 0.75, 0.001];
/// Drawn again while the mug and the target are closer than this in xy.
pub const MIN_XY: f64 = 0.15;
pub const SUCCESS_DIST: f64 = 0.07;
const MACHINE_OFFSET: [f64; 3] = [0.0, 0.22, 0.0];

fn scene(_robot: RobotKind) -> PathBuf {
    metaworld_asset("sawyer_xyz/sawyer_coffee.xml")
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let mug_geom = world.geom_id("mug")?;
    let mug = world.geom_body(mug_geom);
    let (obj, free) = super::free_body(world, "obj")?;
    Ok(Box::new(CoffeePush {
        obj,
        mug,
        mug_geom,
        mug_qpos: world.joint_qpos_addr(free),
        machine: world.body_id("coffee_machine")?,
        common: super::Common::new(world, vec![mug], "mug_goal")?,
    }))
}

pub struct CoffeePush {
    /// The mug's free body (Meta-World's `obj`), and the body with its geoms.
    obj: usize,
    mug: usize,
    mug_geom: usize,
    mug_qpos: usize,
    machine: usize,
    common: super::Common,
}

impl Task for CoffeePush {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::two_apart(rng, ["mug", "goal"], MIN_XY, |r| [uniform(r, MUG_LOW, MUG_HIGH), uniform(r, GOAL_LOW, GOAL_HIGH)])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        init.get("mug")?;
        let goal = init.get("goal")?;
        self.common.set_goal(world, goal);
        super::set_model_body_pos(world, self.machine, add(goal, MACHINE_OFFSET));
        Ok(())
    }

    fn after_robot_reset(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let mug = init.get("mug")?;
        let d = world.data_mut();
        d.qpos_mut()[self.mug_qpos..self.mug_qpos + 3].copy_from_slice(&mug);
        // Meta-World's `_set_obj_xyz` zeroes qvel[9:15] here (not the mug's
        // own velocities); kept as it is.
        d.qvel_mut()[9..15].fill(0.0);
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some([0.0, 0.4, 0.2])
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
        let mug = world.body_pos(self.obj);
        Phase {
            d_grip: dist(tcp(world, robot), mug),
            subgoal: robot.touched_bodies(world).contains(&self.mug),
            success: dist(mug, self.common.target) <= SUCCESS_DIST,
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let p = world.body_pos(self.obj);
        let q = scipy_quat(&world.data().geom_xmat()[self.mug_geom]);
        Some(state(world, robot, &[p[0], p[1], p[2], q[0], q[1], q[2], q[3]], self.common.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(CoffeePushExpert { obj: self.obj, goal_site: self.common.goal_site, control: Controller::new(noise, seed), stage: Stage::Above })
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    Above,
    Down,
    Close(usize),
    Push,
}

const CLOSE_STEPS: usize = 8;
/// Meta-World's grip effort around the mug.
const GRIP: f64 = 0.5;

/// After Meta-World's `SawyerCoffeePushV3Policy`: above the mug, down
/// around it, the fingers half closed, then push it along to the target.
/// Unlike Meta-World's policy it keeps a stage (it closes only once down)
/// and steers the mug, not the hand, onto the target, at the height it
/// took the mug.
struct CoffeePushExpert {
    obj: usize,
    goal_site: usize,
    control: Controller,
    stage: Stage,
}

impl Expert for CoffeePushExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let offset = self.control.episode_offset();
        let hand = hand_pos(world, robot);
        let mug_pos = world.body_pos(self.obj);
        let mug = add(mug_pos, [0.01, 0.0, 0.05]);
        let goal = world.site_pos(self.goal_site);
        let (target, grip, p) = loop {
            match self.stage {
                Stage::Above => {
                    let above = add(add(mug, [0.0, 0.0, 0.2]), offset);
                    if dist_xy(hand, above) < 0.02 {
                        self.stage = Stage::Down;
                        continue;
                    }
                    break (above, -1.0, 10.0);
                }
                Stage::Down => {
                    if dist_xy(hand, mug) > 0.04 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (hand[2] - mug[2]).abs() < 0.01 {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break (mug, -1.0, 25.0);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        self.stage = Stage::Push;
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break (mug, GRIP, 25.0);
                }
                Stage::Push => {
                    if dist_xy(hand, mug) > 0.04 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    let t = [hand[0] + goal[0] - mug_pos[0], hand[1] + goal[1] - mug_pos[1], mug[2]];
                    break (t, GRIP, 10.0);
                }
            }
        };
        self.control.action(hand, target, p, grip)
    }
}
