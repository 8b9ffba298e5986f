//! The generative flow model (in progress): the flow autoencoder, the
//! noise schedule and DDIM sampling so far; the UNet with motion modules and
//! LoRA, the conditioning encoders and the training stages follow.

mod autoencoder;
mod conditioning;
mod model;
mod motion;
mod scheduler;
mod train;
mod unet;

pub use autoencoder::{Autoencoder, AutoencoderConfig, AutoencoderOutput};
pub use conditioning::{tokenize, Conditioning, ConditioningConfig};
pub use model::{denormalise_flow, image_tensor, normalise_flow, normalise_points, Condition, Denoiser, FlowModelConfig};
pub use motion::{MotionModule, MotionModuleConfig};
pub use scheduler::{guide, Scheduler};
pub use train::{split, train, MetricRow, Run, RunState, Stage, StageConfig, TrainFlowConfig};
pub use unet::{UNet, UNetConfig};
