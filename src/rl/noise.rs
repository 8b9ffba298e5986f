//! The noise model on generated flows (supplementary 5.1): a Gaussian
//! random walk added cumulatively along each point's trajectory, plus a
//! Brownian bridge from no offset at the first frame to a perturbed
//! endpoint, shared by all points (the goal drifts). Both scale a base
//! deviation: the walk's per-frame std is `gauss * base`, the bridge's
//! per-frame std is `drift * base`, so its endpoint moves by about
//! `drift * base * sqrt(T - 1)` (28 px at 480 px for base 5 px, T = 32,
//! drift 1: the paper's "drifted by >= 20 pixels").

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::config::NoiseConfig;

/// The paper's four settings: small Gaussian, large Gaussian, small drift, large drift.
pub const PAPER_SETTINGS: [(&str, f64, f64); 4] = [("small gauss", 1.0, 0.0), ("large gauss", 4.0, 0.0), ("small drift", 2.0, 1.0), ("large drift", 2.0, 2.0)];

/// Perturbs trajectories `tracks[frame][point]` (pixels, image `size` wide) in place.
pub fn perturb(tracks: &mut [Vec<[f64; 2]>], noise: &NoiseConfig, size: usize, seed: u64) {
    let t = tracks.len();
    if t < 2 || (noise.gauss == 0.0 && noise.drift == 0.0) {
        return;
    }
    let base = noise.base_px_480 * size as f64 / 480.0;
    let n = tracks[0].len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let std_normal = Normal::new(0.0, 1.0).expect("unit normal");
    // Random walk per point.
    let sg = noise.gauss * base;
    if sg > 0.0 {
        for p in 0..n {
            let mut w = [0.0; 2];
            for frame in tracks.iter_mut().skip(1) {
                w[0] += sg * std_normal.sample(&mut rng);
                w[1] += sg * std_normal.sample(&mut rng);
                frame[p][0] += w[0];
                frame[p][1] += w[1];
            }
        }
    }
    // One Brownian bridge for the whole flow, shared by every point.
    let sd = noise.drift * base;
    if sd > 0.0 {
        let (offsets, _) = brownian_bridge(t, sd, &mut rng);
        for (frame, off) in tracks.iter_mut().zip(&offsets) {
            for p in frame.iter_mut() {
                p[0] += off[0];
                p[1] += off[1];
            }
        }
    }
}

/// A Brownian bridge over `t` frames with per-frame std `sd`, to an endpoint
/// drawn with std `sd * sqrt(t - 1)` per axis: a walk W, then
/// W_k - (k / (t - 1)) (W_end - E). Returns the offsets (0 at the first
/// frame, E at the last) and E.
fn brownian_bridge(t: usize, sd: f64, rng: &mut ChaCha8Rng) -> (Vec<[f64; 2]>, [f64; 2]) {
    let std_normal = Normal::new(0.0, 1.0).expect("unit normal");
    let mut walk = vec![[0.0; 2]; t];
    for k in 1..t {
        walk[k] = [walk[k - 1][0] + sd * std_normal.sample(rng), walk[k - 1][1] + sd * std_normal.sample(rng)];
    }
    let end_std = sd * ((t - 1) as f64).sqrt();
    let end = [end_std * std_normal.sample(rng), end_std * std_normal.sample(rng)];
    let offsets = (0..t)
        .map(|k| {
            let s = k as f64 / (t - 1) as f64;
            [walk[k][0] - s * (walk[t - 1][0] - end[0]), walk[k][1] - s * (walk[t - 1][1] - end[1])]
        })
        .collect();
    (offsets, end)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(t: usize, n: usize) -> Vec<Vec<[f64; 2]>> {
        vec![vec![[64.0, 64.0]; n]; t]
    }

    #[test]
    fn no_noise_changes_nothing_and_the_first_frame_stays() {
        let mut a = still(32, 8);
        perturb(&mut a, &NoiseConfig { gauss: 0.0, drift: 0.0, base_px_480: 5.0 }, 128, 1);
        assert_eq!(a, still(32, 8));
        let mut b = still(32, 8);
        perturb(&mut b, &NoiseConfig { gauss: 2.0, drift: 2.0, base_px_480: 5.0 }, 128, 1);
        assert_eq!(b[0], still(1, 8)[0]);
        assert_ne!(b, still(32, 8));
    }

    #[test]
    fn walk_and_bridge_have_the_documented_spread() {
        // Over many seeds: the walk's endpoint std is gauss * base * sqrt(T-1) per axis,
        // and the bridge moves every point by the same offset.
        let (t, seeds) = (32, 400);
        let base = 5.0 * 480.0 / 480.0;
        let mut sq = 0.0;
        for s in 0..seeds {
            let mut a = still(t, 1);
            perturb(&mut a, &NoiseConfig { gauss: 1.0, drift: 0.0, base_px_480: 5.0 }, 480, s);
            sq += (a[t - 1][0][0] - 64.0).powi(2);
        }
        let std = (sq / seeds as f64).sqrt();
        let expected = base * ((t - 1) as f64).sqrt();
        assert!((std / expected - 1.0).abs() < 0.15, "walk endpoint std {std} vs {expected}");
        let mut b = still(t, 4);
        perturb(&mut b, &NoiseConfig { gauss: 0.0, drift: 1.0, base_px_480: 5.0 }, 480, 3);
        for frame in &b {
            assert!(frame.iter().all(|p| p == &frame[0]), "the bridge is shared by all points");
        }
    }

    #[test]
    fn the_walks_variance_grows_with_time() {
        // Per axis, the walk's variance at frame k is k (gauss * base)^2.
        let (t, seeds) = (32, 600);
        let mut var = vec![0.0; t];
        for s in 0..seeds {
            let mut a = still(t, 1);
            perturb(&mut a, &NoiseConfig { gauss: 1.0, drift: 0.0, base_px_480: 5.0 }, 480, s);
            for (k, frame) in a.iter().enumerate() {
                var[k] += (frame[0][0] - 64.0).powi(2) / seeds as f64;
            }
        }
        assert_eq!(var[0], 0.0);
        for k in [4, 8, 16, 31] {
            assert!((var[k] / (25.0 * k as f64) - 1.0).abs() < 0.2, "frame {k}: variance {} against {}", var[k], 25.0 * k as f64);
        }
        assert!(var[4] < var[8] && var[8] < var[16] && var[16] < var[31]);
    }

    #[test]
    fn the_bridge_starts_at_zero_and_ends_at_the_perturbed_endpoint() {
        let (t, sd) = (32, 5.0);
        let mut sq = 0.0;
        let seeds = 400;
        for s in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            let (off, end) = brownian_bridge(t, sd, &mut rng);
            assert_eq!(off.len(), t);
            assert_eq!(off[0], [0.0, 0.0]);
            assert!((off[t - 1][0] - end[0]).abs() < 1e-9 && (off[t - 1][1] - end[1]).abs() < 1e-9, "ends at {:?}, not {end:?}", off[t - 1]);
            sq += end[0].powi(2);
        }
        let std = (sq / seeds as f64).sqrt();
        let expected = sd * ((t - 1) as f64).sqrt();
        assert!((std / expected - 1.0).abs() < 0.15, "endpoint std {std} against {expected}");
        // perturb adds the same bridge: the points' last offset is that endpoint.
        let mut a = still(t, 3);
        perturb(&mut a, &NoiseConfig { gauss: 0.0, drift: 1.0, base_px_480: 5.0 }, 480, 9);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (_, end) = brownian_bridge(t, 5.0, &mut rng);
        assert!((a[t - 1][2][0] - 64.0 - end[0]).abs() < 1e-9 && (a[t - 1][2][1] - 64.0 - end[1]).abs() < 1e-9);
    }
}
