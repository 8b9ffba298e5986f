//! Which reset seeds each kind of episode uses: training starts, the
//! held-out starts of `eval`, and the starts of the evaluations that pick
//! the best policy, kept apart so that no figure is chosen on its own test.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::RlConfig;

/// Reset seeds of `eval`'s held-out episodes start here (training starts use 0..).
pub const EVAL_SEED_BASE: u64 = 1_000_000;
/// Reset seeds of the evaluations during training (which pick the `best`
/// policy) start here: starts of their own, so that `eval`'s figure stays
/// unbiased by the choice.
pub const SELECT_SEED_BASE: u64 = 2_000_000;

/// Reset seeds of training episodes with fresh starts (`train_starts: 0`).
pub const FRESH_SEED_BASE: u64 = 100_000;

/// The reset seed of training episode `episode`.
pub fn train_seed(cfg: &RlConfig, seed: u64, episode: usize) -> u64 {
    if cfg.train_starts == 0 {
        return FRESH_SEED_BASE + episode as u64;
    }
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(episode as u64)).random_range(0..cfg.train_starts as u64)
}

