//! Throughput benchmarks of each stage (`genflow bench ...`), beside the
//! library they measure: each returns its figures and the CLI prints them.

pub mod collect;
pub mod flow;
pub mod rl;
pub mod sim;
pub mod tracker;

use std::time::Instant;

/// Events per second since `start`.
fn rate(n: usize, start: Instant) -> f64 {
    n as f64 / start.elapsed().as_secs_f64().max(1e-9)
}
