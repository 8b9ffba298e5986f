//! The generative flow model: the flow autoencoder, the UNet with motion
//! modules and LoRA, the conditioning encoders, the noise schedule with
//! DDIM sampling, the training stages, and a generator for trained runs.

mod autoencoder;
mod conditioning;
mod eval;
mod export;
mod generator;
mod model;
mod motion;
mod oracle_predictor;
mod scheduler;
mod train;
mod unet;

pub use autoencoder::{Autoencoder, AutoencoderConfig, AutoencoderOutput, Reconstruction, Upsample};
pub use conditioning::{tokenize, Conditioning, ConditioningConfig};
pub use eval::{evaluate, EvalFlow, EvalOptions, EvalRow, AUTOENCODER, MEAN_FLOW, MODEL, ORACLE, ZERO_MOTION};
pub use export::{generate_to, Generated, Source};
pub use generator::{FlowGenerator, GeneratedFlow};
pub use model::{anchor_end, denormalise_flow, end_point, fill_static, image_tensor, normalise_flow, normalise_points, training_frames, Condition, ConditionPart, Conditions, Denoiser, FlowModelConfig, LatentSpace, Sampling};
pub use motion::{MotionModule, MotionModuleConfig};
pub use oracle_predictor::OraclePredictor;
pub use scheduler::{guide, Prediction, Scheduler};
pub use train::{split, train, MetricRow, Run, RunState, Stage, StageConfig, TrainFlowConfig};
pub use unet::{UNet, UNetConfig};
