//! The filters of supplementary 3.3: the moving filter drops points that
//! move less than a threshold; the segment filter drops points that are not
//! on the object; then a fixed number of points is sampled from the rest.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::Flow;
use crate::sim::Segmentation;

/// How the segment filter decides that a point is on the object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentRule {
    /// The point's first-frame pixel shows one of the task object's bodies.
    Object,
    /// The paper's SAM rule: the segment under the point is smaller than
    /// an area threshold (large segments are the table, robot, background).
    Area,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterConfig {
    /// Least displacement a point must reach, in pixels at 480 x 480
    /// (scaled with the image size). The paper: 50.
    pub moving_threshold_480: f32,
    pub segment_rule: SegmentRule,
    /// Largest segment area for the `area` rule, in pixels at 480 x 480
    /// (scaled with the image area). The paper: 10,000.
    pub area_threshold_480: f32,
    /// Points kept after filtering. The paper: 128.
    pub points: usize,
}

impl FilterConfig {
    pub fn moving_threshold(&self, size: usize) -> f32 {
        self.moving_threshold_480 * size as f32 / 480.0
    }
    pub fn area_threshold(&self, size: usize) -> f32 {
        self.area_threshold_480 * (size as f32 / 480.0).powi(2)
    }
}

/// Points whose largest displacement from their first position reaches `threshold` pixels.
pub fn moving_mask(flow: &Flow, threshold: f32) -> Vec<bool> {
    let n = flow.h * flow.w;
    (0..n)
        .map(|p| {
            let (u0, v0, _) = flow.at(0, p);
            (0..flow.t).any(|k| {
                let (u, v, _) = flow.at(k, p);
                ((u - u0).powi(2) + (v - v0).powi(2)).sqrt() >= threshold
            })
        })
        .collect()
}

/// Points on the object, by `rule`, judged at their first-frame pixel.
pub fn segment_mask(points: &[[f32; 2]], seg: &Segmentation, object_bodies: &[usize], rule: SegmentRule, area_threshold: f32) -> Vec<bool> {
    let area = |body: i32| seg.body.iter().filter(|&&b| b == body).count() as f32;
    let mut areas = std::collections::HashMap::new();
    points
        .iter()
        .map(|&[u, v]| {
            let (x, y) = (u.floor() as isize, v.floor() as isize);
            if x < 0 || y < 0 || x >= seg.width as isize || y >= seg.height as isize {
                return false;
            }
            let body = seg.body_at(x as usize, y as usize);
            match rule {
                SegmentRule::Object => body >= 0 && object_bodies.contains(&(body as usize)),
                SegmentRule::Area => body >= 0 && *areas.entry(body).or_insert_with(|| area(body)) <= area_threshold,
            }
        })
        .collect()
}

/// Up to `n` indices of points where `keep` holds, drawn without
/// replacement with `seed`; when fewer pass, all of them, in order.
pub fn sample_points(keep: &[bool], n: usize, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = keep.iter().enumerate().filter(|(_, k)| **k).map(|(i, _)| i).collect();
    if idx.len() > n {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        idx.shuffle(&mut rng);
        idx.truncate(n);
    }
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_scale_with_resolution() {
        let f = FilterConfig { moving_threshold_480: 50.0, segment_rule: SegmentRule::Object, area_threshold_480: 10_000.0, points: 128 };
        assert_eq!(f.moving_threshold(240), 25.0);
        assert_eq!(f.area_threshold(240), 2500.0);
    }

    #[test]
    fn sampling_is_seeded_and_bounded() {
        let keep: Vec<bool> = (0..300).map(|i| i % 2 == 0).collect();
        let a = sample_points(&keep, 128, 5);
        assert_eq!(a.len(), 128);
        assert!(a.iter().all(|i| i % 2 == 0));
        assert_eq!(a, sample_points(&keep, 128, 5));
        assert_ne!(a, sample_points(&keep, 128, 6));
        assert_eq!(sample_points(&keep[..10], 128, 5), vec![0, 2, 4, 6, 8]);
    }
}
