//! Shared neural-network code (layers used by several stages will live
//! here). For now: choosing the compute device.

mod device;

pub use device::{device, ComputeDevice};
