//! Shared neural-network code: the compute device, LoRA-wrapped linear
//! layers, multi-head attention with an optional context (cross-attention),
//! sinusoidal embeddings, learning-rate schedules, SafeTensors checkpoints and optimiser state. Stages build their
//! models from these.

mod activation;
mod attention;
pub mod attention_kernel;
mod checkpoint;
mod conv;
pub mod conv_kernels;
pub mod dense;
mod device;
mod ema;
mod embedding;
pub mod fast_math;
mod flex_slices;
mod lora;
mod norm;
mod optim_state;
mod resblock;
mod schedule;

pub use activation::{gelu, silu, softmax_last};
pub use attention::{Attention, AttentionConfig};
pub use checkpoint::{load_module, save_module};
pub use conv::{conv2d, conv_transpose2d};
pub use device::{device, ComputeDevice};
pub use ema::ema_update;
#[cfg(test)]
pub(crate) use device::seeded_for_test;
pub use embedding::{sincos_2d, sinusoidal, sinusoidal_tensor};
pub use lora::{LoraLinear, LoraLinearConfig};
pub use norm::group_norm_forward;
pub use optim_state::{load_optimizer, save_optimizer, with_stable_ids};
pub use resblock::{conv3x3, group_norm, ResBlock};
pub use schedule::warmup_cosine;
