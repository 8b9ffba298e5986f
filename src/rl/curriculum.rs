//! Where a demo-reset episode starts (`rl.demo_resets`,
//! `rl.demo_curriculum`): the share of the scripted expert's steps to the
//! task's completion that the expert takes before the policy does.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// How the share of a demo reset is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemoCurriculum {
    /// Uniform in [0, 1).
    #[default]
    Uniform,
    /// A reverse curriculum at the frontier (after Florensa et al. 2017):
    /// [0, 1) is cut into `BINS` equal bins, a bin is drawn with weight
    /// p (1 - p) + `FLOOR`, p the success rate (Laplace-smoothed) of the
    /// last `WINDOW` training episodes that started in it, and the share
    /// is uniform within the bin. Starts from which the policy succeeds
    /// about half the time come most often; those it always or never
    /// completes, least.
    Frontier,
}

/// Bins of the share in the frontier curriculum.
pub const BINS: usize = 10;
/// Recent episodes per bin that set its success rate.
pub const WINDOW: usize = 10;
/// Weight every bin keeps, so that none is dropped for good.
pub const FLOOR: f64 = 0.02;

/// The bin of `share` (in [0, 1)).
pub fn bin_of(share: f64) -> usize {
    ((share.clamp(0.0, 1.0) * BINS as f64) as usize).min(BINS - 1)
}

/// The frontier weights from past demo-reset episodes, `(share, success)`
/// in the order they ran: each bin's last `WINDOW` count.
pub fn frontier_weights<I>(history: I) -> [f64; BINS]
where
    I: DoubleEndedIterator<Item = (f64, bool)>,
{
    let mut tries = [0usize; BINS];
    let mut wins = [0usize; BINS];
    for (share, success) in history.rev() {
        let b = bin_of(share);
        if tries[b] < WINDOW {
            tries[b] += 1;
            wins[b] += success as usize;
        }
        if tries.iter().all(|&t| t >= WINDOW) {
            break;
        }
    }
    std::array::from_fn(|b| {
        let p = (wins[b] as f64 + 1.0) / (tries[b] as f64 + 2.0);
        p * (1.0 - p) + FLOOR
    })
}

/// Draws the share of a demo reset. `Uniform` takes one number from `rng`,
/// as demo resets always did; `Frontier` two (the bin, then the share in it).
pub fn draw_share<R: Rng, I>(kind: DemoCurriculum, history: I, rng: &mut R) -> f64
where
    I: DoubleEndedIterator<Item = (f64, bool)>,
{
    match kind {
        DemoCurriculum::Uniform => rng.random::<f64>(),
        DemoCurriculum::Frontier => {
            let w = frontier_weights(history);
            let mut pick = rng.random::<f64>() * w.iter().sum::<f64>();
            let mut bin = BINS - 1;
            for (b, &wb) in w.iter().enumerate() {
                if pick < wb {
                    bin = b;
                    break;
                }
                pick -= wb;
            }
            (bin as f64 + rng.random::<f64>()) / BINS as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `n` episodes in the bin of `share`, the first `wins` of them successes.
    fn episodes(share: f64, n: usize, wins: usize) -> Vec<(f64, bool)> {
        (0..n).map(|i| (share, i < wins)).collect()
    }

    #[test]
    fn the_frontier_weighs_half_solved_starts_most() {
        let none = frontier_weights(Vec::<(f64, bool)>::new().into_iter());
        assert!(none.iter().all(|&w| (w - (0.25 + FLOOR)).abs() < 1e-12), "no history: every bin alike, {none:?}");
        let mut h = episodes(0.05, 10, 0);
        h.extend(episodes(0.55, 10, 5));
        h.extend(episodes(0.95, 10, 10));
        let w = frontier_weights(h.clone().into_iter());
        assert!(w[5] > w[0] && w[5] > w[9], "{w:?}");
        assert!((w[0] - w[9]).abs() < 1e-12, "never and always solved weigh the same");
        assert!(w[0] > FLOOR && w[0] < 0.1, "{w:?}");
        // Only the last WINDOW episodes of a bin count: ten late wins in bin 0 make it solved.
        h.extend(episodes(0.01, WINDOW, WINDOW));
        let later = frontier_weights(h.into_iter());
        assert!((later[0] - later[9]).abs() < 1e-12, "{later:?}");
    }

    #[test]
    fn frontier_shares_fall_in_the_weighted_bins() {
        let mut h = Vec::new();
        for b in 0..BINS {
            // Bin 3 half solved, every other one always solved.
            let wins = if b == 3 { WINDOW / 2 } else { WINDOW };
            h.extend(episodes((b as f64 + 0.5) / BINS as f64, WINDOW, wins));
        }
        let w = frontier_weights(h.clone().into_iter());
        let expected = w[3] / w.iter().sum::<f64>();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let n = 4000;
        let shares: Vec<f64> = (0..n).map(|_| draw_share(DemoCurriculum::Frontier, h.iter().copied(), &mut rng)).collect();
        assert!(shares.iter().all(|s| (0.0..1.0).contains(s)));
        let in3 = shares.iter().filter(|&&s| bin_of(s) == 3).count() as f64 / n as f64;
        assert!((in3 - expected).abs() < 0.03, "bin 3 drawn {in3}, weight share {expected}");
        // Uniform ignores the history and draws one number, as before.
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
        assert_eq!(draw_share(DemoCurriculum::Uniform, h.iter().copied(), &mut a), b.random::<f64>());
    }
}
