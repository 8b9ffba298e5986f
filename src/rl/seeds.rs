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
    cfg.train_start_base + ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(episode as u64)).random_range(0..cfg.train_starts as u64)
}


#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_starts_run_from_their_base_and_stay_below_the_fresh_seeds() {
        let mut cfg = crate::config::Config::quickstart().rl;
        cfg.train_starts = 64;
        let plain: Vec<u64> = (0..200).map(|e| train_seed(&cfg, 3, e)).collect();
        assert!(plain.iter().all(|&s| s < 64));
        cfg.train_start_base = 112;
        let moved: Vec<u64> = (0..200).map(|e| train_seed(&cfg, 3, e)).collect();
        // The same draw, shifted: another set of starts, the same schedule.
        assert!(plain.iter().zip(&moved).all(|(a, b)| a + 112 == *b));
        assert!(cfg.validate().is_ok());
        cfg.train_start_base = FRESH_SEED_BASE - 10;
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("rl.train_start_base"), "{err}");
    }
}
