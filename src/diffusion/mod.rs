//! The generative flow model (in progress): the flow autoencoder, the
//! noise schedule and DDIM sampling so far; the UNet with motion modules and
//! LoRA, the conditioning encoders and the training stages follow.

mod autoencoder;
mod motion;
mod scheduler;

pub use autoencoder::{Autoencoder, AutoencoderConfig, AutoencoderOutput};
pub use motion::{MotionModule, MotionModuleConfig};
pub use scheduler::{guide, Scheduler};
