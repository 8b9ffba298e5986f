//! TAP-Vid's metrics of predicted against true tracks (the "first" query
//! mode: each point is judged on the frames after its query frame):
//! - delta_avg: the share of truly visible points within 1, 2, 4, 8 and 16
//!   pixels (distances scaled to a 256 x 256 image), averaged over the five;
//! - occlusion accuracy: the share of (point, frame) pairs whose predicted
//!   visibility is right;
//! - average Jaccard: per threshold, true positives (visible, predicted
//!   visible, within the threshold) over true positives + false positives
//!   + false negatives, averaged over the five.
//!
//! All in percent. Frames where the truth is undefined (NaN, a point behind
//! the camera) are skipped.

use serde::Serialize;

use super::TrackPoint;

pub const THRESHOLDS_256: [f32; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// Counts over (point, frame) pairs, summed over videos.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TapVidCounts {
    pub pairs: usize,
    pub occlusion_right: usize,
    pub visible: usize,
    pub within: [usize; 5],
    pub true_positive: [usize; 5],
    pub false_positive: [usize; 5],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TapVidMetrics {
    pub delta_avg: f64,
    pub occlusion_accuracy: f64,
    pub average_jaccard: f64,
    /// Per threshold (1, 2, 4, 8, 16 px at 256).
    pub delta: [f64; 5],
    pub jaccard: [f64; 5],
    pub pairs: usize,
}

impl TapVidCounts {
    /// Adds another set of counts (another group of videos) to these.
    pub fn merge(&mut self, o: &TapVidCounts) {
        self.pairs += o.pairs;
        self.occlusion_right += o.occlusion_right;
        self.visible += o.visible;
        for k in 0..5 {
            self.within[k] += o.within[k];
            self.true_positive[k] += o.true_positive[k];
            self.false_positive[k] += o.false_positive[k];
        }
    }

    /// Adds one video: `truth` and `pred` are [frame][point]; `query_frames`
    /// per point; `size` the image side the pixels are in.
    pub fn add(&mut self, truth: &[Vec<TrackPoint>], pred: &[Vec<TrackPoint>], query_frames: &[usize], size: f32) {
        assert_eq!(truth.len(), pred.len(), "truth and prediction cover the same frames");
        let scale = 256.0 / size;
        for (t, (gt_t, pr_t)) in truth.iter().zip(pred).enumerate() {
            for (i, (g, p)) in gt_t.iter().zip(pr_t).enumerate() {
                if t <= query_frames[i] || !(g.u.is_finite() && g.v.is_finite()) {
                    continue;
                }
                self.pairs += 1;
                if g.visible == p.visible {
                    self.occlusion_right += 1;
                }
                let d = if p.u.is_finite() && p.v.is_finite() { ((p.u - g.u).powi(2) + (p.v - g.v).powi(2)).sqrt() * scale } else { f32::INFINITY };
                if g.visible {
                    self.visible += 1;
                }
                for (k, &th) in THRESHOLDS_256.iter().enumerate() {
                    let within = d < th;
                    if g.visible && within {
                        self.within[k] += 1;
                    }
                    if p.visible && g.visible && within {
                        self.true_positive[k] += 1;
                    } else if p.visible {
                        self.false_positive[k] += 1;
                    }
                }
            }
        }
    }

    pub fn metrics(&self) -> TapVidMetrics {
        let pct = |a: usize, b: usize| if b == 0 { 0.0 } else { 100.0 * a as f64 / b as f64 };
        let delta: [f64; 5] = std::array::from_fn(|k| pct(self.within[k], self.visible));
        // TP + FN = visible points; so TP + FP + FN = visible + FP.
        let jaccard: [f64; 5] = std::array::from_fn(|k| pct(self.true_positive[k], self.visible + self.false_positive[k]));
        TapVidMetrics {
            delta_avg: delta.iter().sum::<f64>() / 5.0,
            occlusion_accuracy: pct(self.occlusion_right, self.pairs),
            average_jaccard: jaccard.iter().sum::<f64>() / 5.0,
            delta,
            jaccard,
            pairs: self.pairs,
        }
    }
}

/// The zero-motion baseline: every point stays at its query, always visible.
pub fn zero_motion_tracks(truth: &[Vec<TrackPoint>], query_xy: &[[f32; 2]]) -> Vec<Vec<TrackPoint>> {
    truth.iter().map(|_| query_xy.iter().map(|&[u, v]| TrackPoint { u, v, visible: true }).collect()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten frames of three points moving right, the second hidden in frames 4..7.
    fn truth() -> Vec<Vec<TrackPoint>> {
        (0..10)
            .map(|t| (0..3).map(|i| TrackPoint { u: 20.0 + 3.0 * t as f32 + 40.0 * i as f32, v: 50.0, visible: !(i == 1 && (4..7).contains(&t)) }).collect())
            .collect()
    }

    fn score(pred: &[Vec<TrackPoint>], size: f32) -> TapVidMetrics {
        let mut c = TapVidCounts::default();
        c.add(&truth(), pred, &[0, 0, 0], size);
        c.metrics()
    }

    #[test]
    fn a_perfect_prediction_scores_one_hundred() {
        let m = score(&truth(), 256.0);
        assert_eq!((m.delta_avg, m.occlusion_accuracy, m.average_jaccard), (100.0, 100.0, 100.0));
        assert_eq!(m.pairs, 27, "the query frame is not judged");
    }

    #[test]
    fn a_shifted_prediction_loses_the_thresholds_it_misses() {
        // 3 px off at 256 px: outside 1 and 2, inside 4, 8 and 16.
        let shifted: Vec<Vec<TrackPoint>> = truth().iter().map(|f| f.iter().map(|p| TrackPoint { u: p.u + 3.0, ..*p }).collect()).collect();
        let m = score(&shifted, 256.0);
        assert!((m.delta_avg - 60.0).abs() < 1e-9, "{m:?}");
        assert_eq!(m.occlusion_accuracy, 100.0);
        assert!((m.average_jaccard - 60.0).abs() < 1e-9, "{m:?}");
        // The same shift in a 128 px video is 6 px at 256: only 8 and 16 hold.
        let m = score(&shifted, 128.0);
        assert!((m.delta_avg - 40.0).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn calling_hidden_points_visible_costs_occlusion_accuracy_and_jaccard() {
        let all_visible: Vec<Vec<TrackPoint>> = truth().iter().map(|f| f.iter().map(|p| TrackPoint { visible: true, ..*p }).collect()).collect();
        let m = score(&all_visible, 256.0);
        assert_eq!(m.delta_avg, 100.0, "positions are right");
        // 3 of the 27 judged pairs are hidden but called visible.
        assert!((m.occlusion_accuracy - 100.0 * 24.0 / 27.0).abs() < 1e-9);
        assert!((m.average_jaccard - 100.0 * 24.0 / 27.0).abs() < 1e-9);
    }

    #[test]
    fn zero_motion_scores_only_the_frames_before_the_points_move_away() {
        let q: Vec<[f32; 2]> = truth()[0].iter().map(|p| [p.u, p.v]).collect();
        let m = score(&zero_motion_tracks(&truth(), &q), 256.0);
        assert!(m.delta_avg < 50.0 && m.delta_avg > 0.0, "{m:?}");
    }
}
