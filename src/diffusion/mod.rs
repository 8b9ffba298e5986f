//! The generative flow model (in progress): noise schedule and DDIM
//! sampling so far; the flow autoencoder, the UNet with motion modules and
//! LoRA, the conditioning encoders and the training stages follow.

mod motion;
mod scheduler;

pub use motion::{MotionModule, MotionModuleConfig};
pub use scheduler::{guide, Scheduler};
