//! genflow: GenFlowRL in Rust. Visual reinforcement learning with rewards
//! shaped by generated object-centric flow, from MuJoCo data collection to
//! policy evaluation.

pub mod bench;
pub mod collect;
pub mod commands;
pub mod config;
pub mod data;
pub mod diffusion;
pub mod env;
pub mod flow;
pub mod io;
pub mod nn;
pub mod rl;
pub mod robots;
pub mod sim;
pub mod tasks;
pub mod tracker;
