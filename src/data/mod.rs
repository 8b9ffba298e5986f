//! The dataset on disk: one `.npz` file per episode (numpy opens it) and
//! a `manifest.json`; readers that check names and shapes and hand batches
//! to training code.

mod draw;
mod episode;
mod manifest;
mod reader;
mod seeds;
mod split;

pub use draw::{draw_episode, DrawnEpisode};
pub use episode::{EpisodeArrays, EpisodeRecord};
pub use manifest::{file_sha256, CameraEntry, EpisodeEntry, Manifest, FORMAT_VERSION};
pub use reader::{Dataset, FlowSample};
pub use seeds::episode_seed;
pub use split::{split, TrainedOn};
