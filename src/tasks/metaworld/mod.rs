//! Meta-World v3's Sawyer tasks (metaworld 3.1.1), on Meta-World's own scene
//! files: assembly, coffee-push, door-close, lever-pull and stick-pull.
//!
//! What is kept identical to Meta-World (read from `metaworld/envs/
//! sawyer_<task>_v3.py` and `sawyer_xyz_env.py`):
//! - the reset: MuJoCo's reset, the model-level placements (bodies and goal
//!   sites fixed in the model, such as the peg or the lever base), then 50
//!   hand-reset actions, then the joint-level placements (free objects,
//!   the door hinge), with the same velocities zeroed as Meta-World zeroes;
//! - the reset distributions and their resampling rules, the targets,
//!   max_path_length 500, the success criteria;
//! - the 39-D state observation: hand (3), normalised finger distance (1),
//!   the objects' positions and quaternions padded to 14, the previous
//!   step's 18, and the goal (3). The goal is given, as in Meta-World's MT
//!   benchmarks (`partially_observable = False`). Quaternions are in the
//!   order Meta-World reports them: body `xquat` (w, x, y, z) where it reads
//!   it, and scipy's `as_quat` (x, y, z, w) where it converts a matrix.
//!
//! The Sawyer's mocap action semantics live in `robots/sawyer.rs`; each task
//! only names its hand limits.

mod assembly;
mod coffee_push;
mod door_close;
mod lever_pull;
mod stick_pull;

pub use assembly::SPEC as ASSEMBLY;
pub use coffee_push::SPEC as COFFEE_PUSH;
pub use door_close::SPEC as DOOR_CLOSE;
pub use lever_pull::SPEC as LEVER_PULL;
pub use stick_pull::SPEC as STICK_PULL;

use super::expert::{dist, dist_xy};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::{ExpertNoise, StateObs};
use crate::robots::{Robot, SawyerLimits};
use crate::sim::{SimError, World};

/// Meta-World's `action_scale`: an action's xyz moves the mocap by 1/100.
const ACTION_SCALE: f64 = 1.0 / 100.0;

/// Meta-World's `max_path_length`.
pub const MAX_PATH_LENGTH: usize = 500;

/// Meta-World's `_HAND_SPACE`: the observation bounds of the hand position.
const HAND_SPACE_LOW: [f64; 3] = [-0.525, 0.348, -0.0525];
const HAND_SPACE_HIGH: [f64; 3] = [0.525, 1.025, 0.7];

/// Meta-World's `hand_low` / `hand_high` for these tasks, except where a
/// task widens them.
const HAND_LOW: [f64; 3] = [-0.5, 0.40, 0.05];
const HAND_HIGH: [f64; 3] = [0.5, 1.0, 0.5];

fn limits(low: [f64; 3]) -> SawyerLimits {
    SawyerLimits { low, high: HAND_HIGH }
}

/// A Meta-World constant given as float32 in its source (`hand_init_pos`
/// of some tasks), widened as numpy widens it, so the mocap starts at the
/// very same number.
fn f32s(v: [f32; 3]) -> [f64; 3] {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}

/// A uniform draw in the box [low, high] (numpy's `uniform(low, high)`).
fn uniform(rng: &mut ChaCha8Rng, low: [f64; 3], high: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = if high[i] > low[i] { rng.random_range(low[i]..high[i]) } else { low[i] };
    }
    out
}


fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Quaternion (x, y, z, w) of a row-major rotation matrix, as scipy's
/// `Rotation.from_matrix(m).as_quat()` gives it: the branch is chosen by the
/// largest of the diagonal and the trace, which fixes the sign.
pub fn scipy_quat(m: &[f64; 9]) -> [f64; 4] {
    let at = |i: usize, j: usize| m[3 * i + j];
    let trace = at(0, 0) + at(1, 1) + at(2, 2);
    let decision = [at(0, 0), at(1, 1), at(2, 2), trace];
    let mut choice = 0;
    for k in 1..4 {
        if decision[k] > decision[choice] {
            choice = k;
        }
    }
    let mut q = [0.0; 4];
    if choice != 3 {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - trace + 2.0 * at(i, i);
        q[j] = at(j, i) + at(i, j);
        q[k] = at(k, i) + at(i, k);
        q[3] = at(k, j) - at(j, k);
    } else {
        q[0] = at(2, 1) - at(1, 2);
        q[1] = at(0, 2) - at(2, 0);
        q[2] = at(1, 0) - at(0, 1);
        q[3] = 1.0 + trace;
    }
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

/// The current 18 numbers of Meta-World's observation: the hand position
/// and finger distance from the robot (clipped to the observation space, as
/// Meta-World clips), then the objects' (position, quaternion) pairs padded
/// with zeros to 14.
fn state(world: &World, robot: &dyn Robot, objects: &[f64], goal: [f64; 3]) -> StateObs {
    let p = robot.proprio(world);
    let mut current = [0.0; 18];
    for i in 0..3 {
        current[i] = p[i].clamp(HAND_SPACE_LOW[i], HAND_SPACE_HIGH[i]);
    }
    current[3] = p[3].clamp(-1.0, 1.0);
    current[4..4 + objects.len()].copy_from_slice(objects);
    StateObs { current, goal }
}

/// Writes a body's position in the model (Meta-World's `model.body(..).pos = ..`).
fn set_model_body_pos(world: &mut World, body: usize, pos: [f64; 3]) {
    // SAFETY: a value changes; no size or address does.
    unsafe { world.data_mut().model_mut() }.body_pos_mut()[body] = pos;
}

/// Writes a site's position relative to its body in the model
/// (Meta-World's `model.site(..).pos = ..`).
fn set_model_site_pos(world: &mut World, site: usize, pos: [f64; 3]) {
    // SAFETY: a value changes; no size or address does.
    unsafe { world.data_mut().model_mut() }.site_pos_mut()[site] = pos;
}

/// The body that holds a named geom.
fn body_of_geom(world: &World, geom: &str) -> Result<usize, SimError> {
    Ok(world.geom_body(world.geom_id(geom)?))
}

/// The first child of `parent` (for the scenes' unnamed bodies that carry
/// the geoms of a named one).
/// A named body and its (first) joint, the free joint a reset places it with.
fn free_body(world: &World, name: &str) -> Result<(usize, usize), SimError> {
    let body = world.body_id(name)?;
    let joint = world.model().body_jntadr()[body];
    if joint < 0 {
        return Err(SimError::UnknownName { kind: "free joint of body", name: name.into() });
    }
    Ok((body, joint as usize))
}

fn child_of(world: &World, parent: usize, what: &str) -> Result<usize, SimError> {
    let parents = world.model().body_parentid();
    (0..parents.len())
        .find(|&b| b != parent && parents[b] as usize == parent)
        .ok_or_else(|| SimError::UnknownName { kind: "child body of", name: what.into() })
}

/// Position control as Meta-World's scripted policies do it: the action is
/// `p` times the error toward a target, plus (for collection) Gaussian
/// noise of `noise.std` metres per step, clipped to [-1, 1].
struct Controller {
    noise: ExpertNoise,
    rng: ChaCha8Rng,
    normal: Normal<f64>,
    offset: Option<[f64; 3]>,
}

impl Controller {
    fn new(noise: ExpertNoise, seed: u64) -> Self {
        Self { noise, rng: ChaCha8Rng::seed_from_u64(seed ^ 0x4D57_5F45), normal: Normal::new(0.0, 1.0).unwrap(), offset: None }
    }

    /// The episode's offset (x, y), up to `noise.offset` metres, for the
    /// parts of a path where precision does not matter. Drawn at the first
    /// call, before that step's action noise, from the same stream.
    fn episode_offset(&mut self) -> [f64; 3] {
        if let Some(o) = self.offset {
            return o;
        }
        let o = self.noise.offset;
        let offset = if o <= 0.0 {
            [0.0; 3]
        } else {
            let mut u = || (self.normal.sample(&mut self.rng) * 0.5).clamp(-1.0, 1.0) * o;
            [u(), u(), 0.0]
        };
        *self.offset.insert(offset)
    }

    fn action(&mut self, hand: [f64; 3], target: [f64; 3], p: f64, grip: f64) -> Vec<f64> {
        let scale = ACTION_SCALE;
        let mut a = vec![0.0; 4];
        for i in 0..3 {
            let n = if self.noise.std > 0.0 { self.normal.sample(&mut self.rng) * self.noise.std / scale } else { 0.0 };
            a[i] = (p * (target[i] - hand[i]) + n).clamp(-1.0, 1.0);
        }
        a[3] = grip;
        a
    }
}

/// What every Meta-World task keeps besides its own handles: the episode's
/// goal (Meta-World's `_target_pos`) and the site that marks it, the bodies
/// the flow tracks, and the turned corner camera.
struct Common {
    target: [f64; 3],
    goal_site: usize,
    objects: Vec<usize>,
    corner: Corner,
}

impl Common {
    fn new(world: &World, objects: Vec<usize>, goal_site: &str) -> Result<Self, SimError> {
        Ok(Self { target: [0.0; 3], goal_site: world.site_id(goal_site)?, objects, corner: Corner::new(world)? })
    }

    /// The start of every reset: the turned camera, the episode's goal, and
    /// the site that marks it (as Meta-World does, the site's *local*
    /// position gets the world target).
    fn set_goal(&mut self, world: &mut World, target: [f64; 3]) {
        self.corner.apply(world);
        self.target = target;
        set_model_site_pos(world, self.goal_site, target);
    }
}

/// Meta-World's `corner` camera, the right way up. Its `xyaxes` put the
/// image's up along the world's down, so Meta-World's corner images come
/// out upside down; the same camera turned half a turn about its view axis
/// (image x and y both negated, nothing mirrored) shows the scene upright.
struct Corner {
    cam: usize,
    quat: [f64; 4],
}

impl Corner {
    fn new(world: &World) -> Result<Self, SimError> {
        let cam = world.camera_id("corner")?;
        let [w, x, y, z] = world.model().cam_quat()[cam];
        // q * (0, 0, 0, 1): a half turn about the camera's own z axis.
        Ok(Self { cam, quat: [-z, y, -x, w] })
    }

    /// Sets the turned orientation in the model (the same every time).
    fn apply(&self, world: &mut World) {
        // SAFETY: a value changes; no size or address does.
        unsafe { world.data_mut().model_mut() }.cam_quat_mut()[self.cam] = self.quat;
    }
}

/// The hand position (Meta-World's `hand_pos`, obs[0..3]) from the robot.
fn hand_pos(world: &World, robot: &dyn Robot) -> [f64; 3] {
    let p = robot.proprio(world);
    [p[0], p[1], p[2]]
}

fn tcp(world: &World, robot: &dyn Robot) -> [f64; 3] {
    robot.ee_pose(world).position.into()
}
