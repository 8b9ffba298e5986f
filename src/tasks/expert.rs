//! Shared machinery of the scripted experts: Cartesian waypoint following
//! with a proportional controller, and the noise option used for data
//! collection.

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::robots::{EeCommand, Robot};
use crate::sim::World;

/// A scripted policy: it reads the world and returns the robot's action.
pub trait Expert: Send {
    fn act(&mut self, world: &World, robot: &dyn Robot) -> Vec<f64>;
}

/// Noise of a scripted expert: Gaussian noise on each translation command
/// (standard deviation `std` metres per step), and a target offset drawn
/// once per episode (uniform, up to `offset` metres), so that demonstrations
/// differ in path as well as in jitter.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ExpertNoise {
    pub std: f64,
    pub offset: f64,
}

impl ExpertNoise {
    pub const NONE: ExpertNoise = ExpertNoise { std: 0.0, offset: 0.0 };
    /// The default for data collection.
    pub const COLLECT: ExpertNoise = ExpertNoise { std: 0.004, offset: 0.01 };
}

/// Steers the end effector toward Cartesian targets.
pub struct Waypoint {
    pub gain: f64,
    pub max_step: f64,
    noise: ExpertNoise,
    rng: ChaCha8Rng,
    normal: Normal<f64>,
}

impl Waypoint {
    pub fn new(max_step: f64, noise: ExpertNoise, seed: u64) -> Self {
        Self {
            gain: 0.8,
            max_step,
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
            normal: Normal::new(0.0, 1.0).unwrap(),
        }
    }

    /// A per-episode offset (x, y) within the noise's `offset`.
    pub fn draw_offset(&mut self) -> [f64; 2] {
        let o = self.noise.offset;
        if o <= 0.0 {
            return [0.0, 0.0];
        }
        let mut u = || (self.normal.sample(&mut self.rng) * 0.5).clamp(-1.0, 1.0) * o;
        [u(), u()]
    }

    /// The command that moves the tool from `now` toward `target`, holding
    /// orientation `rotation` where the robot has one.
    pub fn toward(&mut self, now: [f64; 3], target: [f64; 3], close: bool, rotation: Option<(UnitQuaternion<f64>, UnitQuaternion<f64>)>) -> EeCommand {
        let mut d = (Vector3::from(target) - Vector3::from(now)) * self.gain;
        if d.norm() > self.max_step {
            d *= self.max_step / d.norm();
        }
        if self.noise.std > 0.0 {
            for i in 0..3 {
                d[i] += self.normal.sample(&mut self.rng) * self.noise.std;
            }
        }
        let rot = rotation.map(|(want, have)| (want * have.inverse()).scaled_axis() * 0.8).unwrap_or_else(Vector3::zeros);
        EeCommand { translation: [d.x, d.y, d.z], rotation: [rot.x, rot.y, rot.z], close }
    }
}

/// Distance between two points.
pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Vector3::from(a) - Vector3::from(b)).norm()
}

/// Horizontal distance between two points.
pub fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
