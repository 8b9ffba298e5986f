//! Point trackers: given query pixels in the first observation, where each
//! point is, and whether it is visible, in every later one. The oracle reads
//! the simulator; the learned CoTracker-style model (`model.rs`, trained by
//! `train.rs` on `collect` videos) sits behind the same trait.

mod config;
pub mod correlation;
pub mod data;
pub mod eval;
mod learned;
pub mod metrics;
pub mod model;
mod oracle;
pub mod train;
pub mod video;
pub mod window;

pub use config::{AugmentConfig, TrackerConfig, TrackerModelConfig};
pub use learned::LearnedTracker;
pub use oracle::OracleTracker;
pub use train::{train, TrackerRun};
pub use window::{track_offline, track_online, OnlineTracks, Query};

use anyhow::Result;
use serde::{Deserialize, Serialize};

use crate::sim::{Camera, Frame, Segmentation, World};

pub use crate::flow::TrackPoint;

/// What a tracker may look at in one step: the rendered frame (RGB and
/// depth), the first frame's segmentation when there is one, the camera,
/// and (for the oracle only) the simulator.
pub struct Observation<'a> {
    pub frame: &'a Frame,
    pub segmentation: Option<&'a Segmentation>,
    pub camera: &'a Camera,
    pub world: &'a World,
}

pub trait PointTracker {
    /// Starts tracking `queries` (u, v) of the first observation.
    fn start(&mut self, first: &Observation, queries: &[[f32; 2]]) -> Result<()>;
    /// Positions and visibility of every query in this observation.
    fn step(&mut self, obs: &Observation) -> Result<Vec<TrackPoint>>;
}

/// Which tracker a command uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TrackerKind {
    Oracle,
    Learned,
}
