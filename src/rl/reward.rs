//! The phase reward (docs/design/tasks.md), with the delta-flow term of GenFlowRL.
//!
//! | phase | reward |
//! |---|---|
//! | approach | alpha * (1 - tanh(tau * d_grip)), times the gripper's opening with `reach_open` |
//! | sub-goal holds (grasp or contact) | alpha + beta * R_delta(t) |
//! | task complete | `success` (1.0) |
//!
//! R_delta(t) = 1 - clip(|T_R(t) - T_G(t)|^2 / C, 0, 1). The delta-flow
//! T = (translation, rotation) is made resolution-free: the centroid
//! translation is in image widths, and the rotation (the mean 2-D cross
//! product, pixels squared) is divided by the first frame's mean squared
//! distance of the points from their centroid, which makes it the sine of
//! the rotation angle for a rigid turn. C is not published: R_delta falls
//! to 0 sqrt(C) image widths from the generated delta-flow. The quickstart's
//! C = 0.1 (0.32 widths) still shapes most of the carry (pick-n-place moves
//! the mug 0.3 to 0.5 widths) and is sharp enough near the flow's end that
//! following it there pays; the paper config's 0.25 is nearly flat there
//! (0.96 a tenth of the width off), and C = 0.01 pays almost nothing to a
//! policy that grasps later than the expert (docs/design/reward.md).

use serde::Serialize;

use super::config::{RewardConfig, RewardKind};
use crate::flow::delta_flow_points;
use crate::tasks::Phase;

/// A resolution-free delta-flow (see the module comment).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DeltaFlow {
    pub translation: [f64; 2],
    pub rotation: f64,
}

impl DeltaFlow {
    /// The delta-flow of points from `first` to `now` (pixels) in an image `size` wide.
    pub fn of(first: &[[f64; 2]], now: &[[f64; 2]], size: f64) -> Self {
        let (t, rot) = delta_flow_points(first, now);
        let c0 = crate::flow::centroid(first);
        let n = first.len().max(1) as f64;
        let spread = first.iter().map(|p| (p[0] - c0[0]).powi(2) + (p[1] - c0[1]).powi(2)).sum::<f64>() / n;
        Self { translation: [t[0] / size, t[1] / size], rotation: rot / spread.max(1e-9) }
    }

    pub fn squared_distance(&self, other: &DeltaFlow) -> f64 {
        (self.translation[0] - other.translation[0]).powi(2) + (self.translation[1] - other.translation[1]).powi(2) + (self.rotation - other.rotation).powi(2)
    }

    pub fn to_vec(self) -> [f64; 3] {
        [self.translation[0], self.translation[1], self.rotation]
    }
}

/// R_delta of an observed against a generated delta-flow.
pub fn r_delta(observed: &DeltaFlow, generated: &DeltaFlow, c: f64) -> f64 {
    1.0 - (observed.squared_distance(generated) / c).clamp(0.0, 1.0)
}

/// One step's reward and the parts it is made of (for the curves).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    pub reach: f64,
    pub subgoal: f64,
    pub flow: f64,
    pub success: f64,
    pub total: f64,
}

impl RewardTerms {
    pub fn add(&mut self, o: &RewardTerms) {
        self.reach += o.reach;
        self.subgoal += o.subgoal;
        self.flow += o.flow;
        self.success += o.success;
        self.total += o.total;
    }
}

/// The reward of one environment step in `phase`, with `r_delta` the
/// flow match of this step (ignored by the kinds without the flow term) and
/// `opening` the gripper's opening in [0, 1] (used with `reach_open`).
pub fn reward(kind: RewardKind, p: &RewardConfig, phase: &Phase, r_delta: f64, opening: f64) -> RewardTerms {
    let mut t = RewardTerms::default();
    if phase.success {
        t.success = p.success;
    } else if kind == RewardKind::Sparse {
    } else if phase.subgoal {
        t.subgoal = p.alpha;
        if kind == RewardKind::Genflow {
            t.flow = p.beta * r_delta;
        }
    } else {
        let open = if p.reach_open { opening.clamp(0.0, 1.0) } else { 1.0 };
        t.reach = p.reach * p.alpha * (1.0 - (p.tau * phase.d_grip).tanh()) * open;
    }
    t.total = t.reach + t.subgoal + t.flow + t.success;
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> RewardConfig {
        RewardConfig { alpha: 0.25, beta: 0.75, tau: 10.0, c: 0.01, success: 1.0, reach_open: false, reach: 1.0, latch_subgoal: true, latch_after: 1, subgoal_lift: 0.0 }
    }

    #[test]
    fn the_phases_give_the_papers_values() {
        let p = params();
        let approach = Phase { d_grip: 0.1, subgoal: false, success: false };
        let r = reward(RewardKind::Genflow, &p, &approach, 1.0, 0.0);
        assert!((r.total - 0.25 * (1.0 - 1f64.tanh())).abs() < 1e-12, "the opening counts only with reach_open");
        // With reach_open, a half-closed gripper earns half the reaching term, a closed one none.
        let open = RewardConfig { reach_open: true, ..params() };
        assert!((reward(RewardKind::Genflow, &open, &approach, 1.0, 0.5).total - 0.5 * r.total).abs() < 1e-12);
        assert_eq!(reward(RewardKind::TaskDense, &open, &approach, 1.0, 0.0).total, 0.0);
        let half = RewardConfig { reach: 0.5, ..params() };
        assert!((reward(RewardKind::Genflow, &half, &approach, 1.0, 0.0).reach - 0.5 * r.reach).abs() < 1e-12, "reach weighs the reaching term");
        let none = RewardConfig { reach: 0.0, ..params() };
        assert_eq!(reward(RewardKind::Genflow, &none, &approach, 1.0, 0.0).total, 0.0);
        let grasped = Phase { d_grip: 0.0, subgoal: true, success: false };
        assert!((reward(RewardKind::Genflow, &p, &grasped, 0.5, 0.6).total - (0.25 + 0.375)).abs() < 1e-12);
        assert!((reward(RewardKind::Genflow, &open, &grasped, 0.5, 0.6).total - (0.25 + 0.375)).abs() < 1e-12, "a grasp needs no open gripper");
        assert!((reward(RewardKind::TaskDense, &p, &grasped, 0.5, 0.6).total - 0.25).abs() < 1e-12);
        assert_eq!(reward(RewardKind::Sparse, &p, &grasped, 0.5, 0.6).total, 0.0);
        let done = Phase { d_grip: 0.0, subgoal: false, success: true };
        for k in [RewardKind::Genflow, RewardKind::Sparse, RewardKind::TaskDense] {
            assert_eq!(reward(k, &p, &done, 0.0, 1.0).total, 1.0);
        }
    }

    #[test]
    fn delta_flow_measures_translation_and_rotation() {
        let first: Vec<[f64; 2]> = (0..16).map(|i| { let a = i as f64 * 0.4; [50.0 + 10.0 * a.cos(), 60.0 + 10.0 * a.sin()] }).collect();
        let moved: Vec<[f64; 2]> = first.iter().map(|p| [p[0] + 12.8, p[1]]).collect();
        let d = DeltaFlow::of(&first, &moved, 128.0);
        assert!((d.translation[0] - 0.1).abs() < 1e-12 && d.translation[1].abs() < 1e-12 && d.rotation.abs() < 1e-12);
        // A rigid turn by 0.2 rad about the centroid: the rotation term is its sine.
        let c = crate::flow::centroid(&first);
        let (s, co) = 0.2f64.sin_cos();
        let turned: Vec<[f64; 2]> = first.iter().map(|p| { let (x, y) = (p[0] - c[0], p[1] - c[1]); [c[0] + co * x - s * y, c[1] + s * x + co * y] }).collect();
        let d = DeltaFlow::of(&first, &turned, 128.0);
        assert!((d.rotation.abs() - s).abs() < 1e-9, "{}", d.rotation);
        assert!(d.translation[0].abs() < 1e-9);
        // R_delta: exact match 1, 5% of the width off 0.75, 10% off 0.
        let zero = DeltaFlow::default();
        assert_eq!(r_delta(&zero, &zero, 0.01), 1.0);
        let off = DeltaFlow { translation: [0.05, 0.0], rotation: 0.0 };
        assert!((r_delta(&off, &zero, 0.01) - 0.75).abs() < 1e-12);
        let far = DeltaFlow { translation: [0.1, 0.0], rotation: 0.0 };
        assert_eq!(r_delta(&far, &zero, 0.01), 0.0);
    }
}
