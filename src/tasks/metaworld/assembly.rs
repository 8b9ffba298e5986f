//! Meta-World `assembly-v3` (`SawyerNutAssemblyEnvV3`): pick up the nut
//! (the round nut with a wrench handle) and put it onto the peg.
//!
//! Reset: the nut at (0, 0.6, 0.02) (its range is a point); the peg top
//! drawn in (-0.1, 0.75, 0.1)..(0.1, 0.85, 0.1), drawn again while its xy
//! distance to the nut is under 0.1; the peg body at the top minus
//! (0, 0, 0.05). Hand starts at (0, 0.6, 0.2).
//! Success (`_reward_pos`): the nut's centre site `RoundNut` within 0.02 of
//! the peg top in xy, and below it.

use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use super::{add, dist, dist_xy, f32s, hand_pos, limits, state, tcp, uniform, Controller, HAND_LOW, MAX_PATH_LENGTH};
use crate::robots::{Robot, RobotKind, SawyerLimits};
use crate::sim::{SimError, World};
use crate::tasks::{metaworld_asset, Domain, Expert, ExpertNoise, Init, Phase, StateObs, Task, TaskSpec};

pub const SPEC: TaskSpec = TaskSpec {
    name: "assembly",
    domain: Domain::MetaWorld,
    robots: &[RobotKind::Sawyer],
    description: "Pick up the nut and put it onto the peg.",
    max_steps: MAX_PATH_LENGTH,
    scene,
    build,
};

pub const NUT_LOW: [f64; 3] = [0.0, 0.6, 0.02];
pub const NUT_HIGH: [f64; 3] = [0.0, 0.6, 0.02];
pub const GOAL_LOW: [f64; 3] = [-0.1, 0.75, 0.1];
pub const GOAL_HIGH: [f64; 3] = [0.1, 0.85, 0.1];
/// Drawn again while the nut and the peg top are closer than this in xy.
pub const MIN_XY: f64 = 0.1;
/// Success: nut centre within this of the peg top in xy (and below it).
pub const SUCCESS_XY: f64 = 0.02;
const PEG_BELOW_TOP: f64 = 0.05;
/// The nut's free joint starts at qpos 9 (Meta-World's `_set_obj_xyz`).
const NUT_QPOS: usize = 9;
const NUT_QVEL: usize = 9;

fn scene(_robot: RobotKind) -> PathBuf {
    metaworld_asset("sawyer_xyz/sawyer_assembly_peg.xml")
}

fn build(world: &World, _robot: RobotKind) -> Result<Box<dyn Task>, SimError> {
    let nut_body = world.body_id("RoundNut")?;
    let wrench = super::body_of_geom(world, "WrenchHandle")?;
    Ok(Box::new(Assembly {
        nut_body,
        wrench,
        peg: world.body_id("peg")?,
        nut_center: world.site_id("RoundNut")?,
        handle: world.site_id("RoundNut-8")?,
        common: super::Common::new(world, vec![wrench], "pegTop")?,
    }))
}

pub struct Assembly {
    nut_body: usize,
    /// The body with the nut's geoms (`asmbly_peg`).
    wrench: usize,
    peg: usize,
    nut_center: usize,
    handle: usize,
    /// The goal (its site: `pegTop`) is the peg top.
    common: super::Common,
}

impl Assembly {
    /// Meta-World's success test on the nut centre and the peg top.
    pub fn success_at(nut_center: [f64; 3], target: [f64; 3]) -> bool {
        let err = [target[0] - nut_center[0], target[1] - nut_center[1], target[2] - nut_center[2]];
        (err[0] * err[0] + err[1] * err[1]).sqrt() < SUCCESS_XY && err[2] > 0.0
    }
}

impl Task for Assembly {
    fn spec(&self) -> &'static TaskSpec {
        &SPEC
    }

    fn sample_init(&self, rng: &mut ChaCha8Rng) -> Init {
        Init::two_apart(rng, ["nut", "peg_top"], MIN_XY, |r| [uniform(r, NUT_LOW, NUT_HIGH), uniform(r, GOAL_LOW, GOAL_HIGH)])
    }

    fn apply_init(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        init.get("nut")?;
        let peg_top = init.get("peg_top")?;
        self.common.set_goal(world, peg_top);
        super::set_model_body_pos(world, self.peg, add(peg_top, [0.0, 0.0, -PEG_BELOW_TOP]));
        Ok(())
    }

    fn after_robot_reset(&mut self, world: &mut World, init: &Init) -> Result<(), SimError> {
        let nut = init.get("nut")?;
        let d = world.data_mut();
        d.qpos_mut()[NUT_QPOS..NUT_QPOS + 3].copy_from_slice(&nut);
        d.qvel_mut()[NUT_QVEL..NUT_QVEL + 6].fill(0.0);
        world.forward();
        Ok(())
    }

    fn ee_start(&self) -> Option<[f64; 3]> {
        Some(f32s([0.0, 0.6, 0.2]))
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
        let handle = world.site_pos(self.handle);
        Phase {
            d_grip: dist(tcp(world, robot), handle),
            subgoal: robot.is_grasping(world, self.wrench),
            success: Self::success_at(world.site_pos(self.nut_center), self.common.target),
        }
    }

    fn state_obs(&self, world: &World, robot: &dyn Robot) -> Option<StateObs> {
        let p = world.site_pos(self.handle);
        let q = world.body_quat(self.nut_body);
        Some(state(world, robot, &[p[0], p[1], p[2], q[0], q[1], q[2], q[3]], self.common.target))
    }

    fn expert(&self, _robot: RobotKind, noise: ExpertNoise, seed: u64) -> Box<dyn Expert> {
        Box::new(AssemblyExpert {
            handle: self.handle,
            nut_center: self.nut_center,
            peg: self.peg,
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
    Lift,
    Carry,
    Insert,
}

/// Steps the fingers get to close before lifting.
const CLOSE_STEPS: usize = 15;
/// Meta-World's grip effort on the wrench.
const GRIP: f64 = 0.6;

/// After Meta-World's `SawyerAssemblyV3Policy`: over the handle (2 cm on
/// the nut's side of its end), down, close, up to the peg's height plus
/// 0.14, over the peg, and down. Unlike Meta-World's policy it keeps a
/// stage (it closes only once down, so a noisy descent does not close the
/// fingers on top of the handle) and steers the nut's centre rather than
/// the hand over the peg (a grasp that turned the nut would miss it).
struct AssemblyExpert {
    handle: usize,
    nut_center: usize,
    peg: usize,
    control: Controller,
    stage: Stage,
}

impl Expert for AssemblyExpert {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64> {
        let offset = self.control.episode_offset();
        let hand = hand_pos(world, robot);
        let wrench = add(world.site_pos(self.handle), [-0.02, 0.0, 0.0]);
        let center = world.site_pos(self.nut_center);
        let top = add(world.body_pos(self.peg), [0.0, 0.0, PEG_BELOW_TOP]);
        let grasp_z = wrench[2] + 0.03;
        let carry_z = top[2] + 0.14;
        // The hand position that puts the nut's centre over the peg.
        let over_peg = [hand[0] + top[0] - center[0], hand[1] + top[1] - center[1], carry_z];
        let (target, grip, p) = loop {
            match self.stage {
                Stage::Above => {
                    // Half the path offset: the descent needs the hand within 2 cm.
                    let above = add(add(wrench, [0.0, 0.0, 0.1]), [0.5 * offset[0], 0.5 * offset[1], 0.0]);
                    if dist_xy(hand, above) < 0.01 {
                        self.stage = Stage::Down;
                        continue;
                    }
                    break (above, -1.0, 10.0);
                }
                Stage::Down => {
                    if dist_xy(hand, wrench) > 0.02 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (hand[2] - grasp_z).abs() < 0.01 {
                        self.stage = Stage::Close(0);
                        continue;
                    }
                    break ([wrench[0], wrench[1], grasp_z], -1.0, 25.0);
                }
                Stage::Close(n) => {
                    if n >= CLOSE_STEPS {
                        self.stage = Stage::Lift;
                        continue;
                    }
                    self.stage = Stage::Close(n + 1);
                    break ([wrench[0], wrench[1], grasp_z], GRIP, 25.0);
                }
                Stage::Lift => {
                    // Lost: the handle left the hand, or stayed down as the hand rose.
                    if dist_xy(hand, wrench) > 0.03 || (wrench[2] < 0.03 && hand[2] > grasp_z + 0.04) {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if (hand[2] - carry_z).abs() < 0.02 {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    break ([hand[0], hand[1], carry_z], GRIP, 10.0);
                }
                Stage::Carry => {
                    if dist_xy(hand, wrench) > 0.03 {
                        self.stage = Stage::Above;
                        continue;
                    }
                    if dist_xy(center, top) < 0.006 {
                        self.stage = Stage::Insert;
                        continue;
                    }
                    break (over_peg, GRIP, 25.0);
                }
                Stage::Insert => {
                    if dist_xy(center, top) > 0.015 && center[2] > top[2] {
                        self.stage = Stage::Carry;
                        continue;
                    }
                    break (add(over_peg, [0.0, 0.0, -0.2]), GRIP, 25.0);
                }
            }
        };
        self.control.action(hand, target, p, grip)
    }
}
