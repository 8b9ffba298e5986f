//! The tracker's training data: `collect` videos with their oracle tracks
//! (exact positions and depth-tested visibility of the keypoint grid), cut
//! into seeded clips of one window with colour jitter.

use anyhow::{bail, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::{AugmentConfig, TrackPoint, TrackerConfig};
use crate::data::Dataset;

/// One episode's frames and the true tracks at those frames.
pub struct TrackingEpisode {
    pub size: usize,
    /// [F, S, S, 3] RGB.
    pub frames: Vec<u8>,
    /// [F][N] over the keypoint grid.
    pub tracks: Vec<Vec<TrackPoint>>,
    /// Grid indices of the points the flow filters kept (on the moving object).
    pub object_points: Vec<usize>,
    pub name: String,
}

impl TrackingEpisode {
    pub fn frames_len(&self) -> usize {
        self.tracks.len()
    }
    pub fn frame(&self, t: usize) -> &[u8] {
        let n = self.size * self.size * 3;
        &self.frames[t * n..(t + 1) * n]
    }
}

/// Loads episode `i` of a dataset: its stored frames and the full-rate
/// tracks at their steps. Needs `collect.frames_every > 0` and
/// `collect.store_tracks: true`.
pub fn load_episode(ds: &Dataset, i: usize) -> Result<TrackingEpisode> {
    let ep = ds.episode(i)?;
    let path = ds.path_of(i);
    let Some(tracks) = &ep.tracks else {
        bail!("{}: has no `tracks` array; collect it with `collect.store_tracks: true` to train or evaluate a tracker", path.display())
    };
    if ep.frames_index.len() < 2 {
        bail!("{}: stores {} RGB frame(s); collect it with `collect.frames_every: 1` (or another k > 0) to train or evaluate a tracker", path.display(), ep.frames_index.len());
    }
    let n = ep.points();
    let steps = ep.len() + 1;
    let per_frame: Vec<Vec<TrackPoint>> = ep
        .frames_index
        .iter()
        .map(|&s| {
            let s = s as usize;
            if s >= steps {
                return Err(anyhow::anyhow!("{}: frames_index {s} is past the episode's {steps} steps", path.display()));
            }
            Ok((0..n)
                .map(|k| {
                    let o = (s * n + k) * 3;
                    TrackPoint { u: tracks[o], v: tracks[o + 1], visible: tracks[o + 2] > 0.5 }
                })
                .collect())
        })
        .collect::<Result<_>>()?;
    let entry = &ds.manifest.episodes[i];
    Ok(TrackingEpisode {
        size: ep.size,
        frames: ep.frames,
        tracks: per_frame,
        object_points: ep.filtered_indices.iter().map(|&k| k as usize).collect(),
        name: format!("{}/{} #{}", entry.task, entry.robot, i),
    })
}

/// One training window: S + 1 frames (the query frame first, then the
/// window's S frames), and per (track, window frame) the truth and the
/// starting estimate.
pub struct Clip {
    /// (S + 1) frames, each [3, H, W] in [0, 1], jittered.
    pub frames: Vec<f32>,
    pub query_xy: Vec<[f32; 2]>,
    /// Per (n, t): truth (positions NaN where undefined) and start.
    pub truth: Vec<TrackPoint>,
    pub init_xy: Vec<[f32; 2]>,
    pub init_vis: Vec<f32>,
    pub active: Vec<f32>,
}

/// Cuts one clip of `cfg.model.window` frames from `ep`. Half the clips
/// start at their query frame (a video's first window: every estimate
/// starts at the query); the others start later, with the frames an
/// earlier window would have estimated set to the truth plus noise and the
/// new ones to the last of those (a later window).
pub fn sample_clip(ep: &TrackingEpisode, cfg: &TrackerConfig, rng: &mut ChaCha8Rng) -> Option<Clip> {
    let s = cfg.model.window;
    let f = ep.frames_len();
    let step = rng.random_range(1..=cfg.max_frame_step).min(((f - 1) / (s - 1)).max(1));
    let span = step * (s - 1);
    if span >= f {
        return None;
    }
    let first_window = rng.random_bool(0.5) || span + 1 >= f;
    let (query_frame, start) = if first_window {
        let a = rng.random_range(0..f - span);
        (a, a)
    } else {
        let a = rng.random_range(1..f - span);
        (rng.random_range(0..a), a)
    };
    let window: Vec<usize> = (0..s).map(|j| start + j * step).collect();
    // Points defined and visible in the query frame.
    let q = &ep.tracks[query_frame];
    let ok = |k: usize| q[k].visible && q[k].u.is_finite() && q[k].v.is_finite();
    let objects: Vec<usize> = ep.object_points.iter().copied().filter(|&k| ok(k)).collect();
    let all: Vec<usize> = (0..q.len()).filter(|&k| ok(k)).collect();
    if all.is_empty() {
        return None;
    }
    let points: Vec<usize> = (0..cfg.points)
        .map(|_| if !objects.is_empty() && rng.random_bool(cfg.object_share) { objects[rng.random_range(0..objects.len())] } else { all[rng.random_range(0..all.len())] })
        .collect();
    let sigma = rng.random_range(0.0..2.0f32);
    let noise = Normal::new(0.0f32, sigma.max(1e-6)).expect("a positive std");
    let known = s - cfg.model.stride;
    let (mut truth, mut init_xy, mut init_vis, mut active) = (vec![], vec![], vec![], vec![]);
    for &k in &points {
        let mut last = ([q[k].u, q[k].v], 1.0);
        for (j, &t) in window.iter().enumerate() {
            let g = ep.tracks[t][k];
            truth.push(g);
            let held = first_window && j == 0;
            active.push(if held { 0.0 } else { 1.0 });
            if first_window {
                init_xy.push([q[k].u, q[k].v]);
                init_vis.push(1.0);
            } else if j < known && g.u.is_finite() && g.v.is_finite() {
                last = ([g.u + noise.sample(rng), g.v + noise.sample(rng)], if g.visible { 1.0 } else { 0.0 });
                init_xy.push(last.0);
                init_vis.push(last.1);
            } else {
                init_xy.push(last.0);
                init_vis.push(last.1);
            }
        }
    }
    let frames = std::iter::once(query_frame).chain(window).flat_map(|t| super::window::planar(ep.frame(t), ep.size, ep.size)).collect::<Vec<f32>>();
    Some(Clip { frames: jitter(frames, ep.size, &cfg.augment, rng), query_xy: points.iter().map(|&k| [q[k].u, q[k].v]).collect(), truth, init_xy, init_vis, active })
}

/// One brightness, contrast and per-channel gain draw for the whole clip,
/// plus pixel noise; values stay in [0, 1].
fn jitter(mut frames: Vec<f32>, size: usize, a: &AugmentConfig, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let sym = |rng: &mut ChaCha8Rng, r: f32| if r > 0.0 { rng.random_range(-r..r) } else { 0.0 };
    let brightness = sym(rng, a.brightness);
    let contrast = 1.0 + sym(rng, a.contrast);
    let gains: [f32; 3] = std::array::from_fn(|_| 1.0 + sym(rng, a.colour));
    let noise = Normal::new(0.0f32, a.noise.max(1e-9)).expect("a positive std");
    let hw = size * size;
    for (i, x) in frames.iter_mut().enumerate() {
        let c = (i / hw) % 3;
        let mut y = (*x - 0.5) * contrast + 0.5 + brightness;
        y *= gains[c];
        if a.noise > 0.0 {
            y += noise.sample(rng);
        }
        *x = y.clamp(0.0, 1.0);
    }
    frames
}

/// Every frame's true tracks of `points` in `ep`, from `from` on, every
/// `step`-th frame: [frame][point].
pub fn truth_of(ep: &TrackingEpisode, points: &[usize], from: usize, step: usize) -> Vec<Vec<TrackPoint>> {
    (from..ep.frames_len()).step_by(step).map(|t| points.iter().map(|&k| ep.tracks[t][k]).collect()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// 30 frames of 16 px; 4 grid points moving 0.5 px a frame to the right,
    /// point 3 hidden in frames 10..20, point 2 the object's.
    fn episode() -> TrackingEpisode {
        let size = 16;
        let tracks = (0..30)
            .map(|t| (0..4).map(|k| TrackPoint { u: 2.0 + 3.0 * k as f32 + 0.25 * t as f32, v: 8.0, visible: !(k == 3 && (10..20).contains(&t)) }).collect())
            .collect();
        TrackingEpisode { size, frames: (0..30 * size * size * 3).map(|i| (i % 251) as u8).collect(), tracks, object_points: vec![2], name: "test".into() }
    }

    #[test]
    fn clips_start_at_the_query_or_from_noisy_truth_and_hold_only_the_query_frame() {
        let cfg = crate::config::Config::quickstart().tracker;
        let (s, known) = (cfg.model.window, cfg.model.window - cfg.model.stride);
        let ep = episode();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut firsts, mut laters) = (0, 0);
        for _ in 0..200 {
            let Some(c) = sample_clip(&ep, &cfg, &mut rng) else { continue };
            assert_eq!(c.frames.len(), (s + 1) * 3 * 16 * 16, "the query frame, then the window");
            assert_eq!(c.truth.len(), cfg.points * s);
            assert!(c.frames.iter().all(|x| (0.0..=1.0).contains(x)));
            let held = c.active.iter().filter(|&&a| a == 0.0).count();
            if held > 0 {
                firsts += 1;
                // The first frame of every track is its query, held; every start is the query.
                assert_eq!(held, cfg.points);
                for n in 0..cfg.points {
                    assert_eq!(c.active[n * s], 0.0);
                    assert_eq!(c.truth[n * s].u, c.query_xy[n][0]);
                    assert!(c.init_xy[n * s..(n + 1) * s].iter().all(|p| *p == c.query_xy[n]));
                }
            } else {
                laters += 1;
                // Known frames start near the truth; new ones at the last known start.
                for n in 0..cfg.points {
                    let row = &c.init_xy[n * s..(n + 1) * s];
                    for (j, p) in row.iter().enumerate().take(known) {
                        assert!((p[0] - c.truth[n * s + j].u).abs() < 10.0, "{p:?}");
                    }
                    assert!(row[known..].iter().all(|p| *p == row[known - 1]));
                }
            }
        }
        assert!(firsts > 50 && laters > 50, "both kinds of clip: {firsts} first, {laters} later");
    }
}
