//! MuJoCo simulation core: loading scenes, stepping, state snapshots,
//! offscreen rendering (RGB, metric depth, segmentation) and the pinhole
//! camera model that maps world points to pixels.

mod appearance;
mod camera;
mod error;
mod gl;
mod render;
mod world;

pub use appearance::{Appearance, AuthoredLook};
pub use camera::{Camera, Intrinsics};
pub use error::SimError;
pub use render::{Frame, FrameProfile, RenderQuality, Renderer, Segmentation};
pub use world::{JointAddr, State, World};

pub use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
