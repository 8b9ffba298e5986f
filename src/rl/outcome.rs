//! How an evaluation episode ended, read from the task's phase signals
//! alone, so that a failing policy says which phase it fails in (never
//! reaching the sub-goal, holding on to the end, letting go short of
//! the goal) without a task-specific test.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::tasks::Phase;

/// The end of one episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpisodeOutcome {
    /// The sub-goal (grasp or contact) never held.
    NoSubgoal,
    /// The sub-goal still held at the last step, the task not complete
    /// (for pick-n-place: the mug still in the gripper).
    HeldToEnd,
    /// The sub-goal held at some step and was left, the task not complete
    /// (for pick-n-place: released off the plate, tipped, or dropped).
    LeftIncomplete,
    /// Complete at the last step.
    Complete,
    /// Complete at some step, not at the last one.
    CompleteUndone,
}

impl EpisodeOutcome {
    /// The outcome of an episode from whether the task was complete and
    /// the sub-goal held at any of its steps, and its phase at the end.
    pub fn of(success_seen: bool, subgoal_seen: bool, last: &Phase) -> Self {
        match (success_seen, last.success, subgoal_seen, last.subgoal) {
            (true, true, _, _) => Self::Complete,
            (true, false, _, _) => Self::CompleteUndone,
            (false, _, false, _) => Self::NoSubgoal,
            (false, _, true, true) => Self::HeldToEnd,
            (false, _, true, false) => Self::LeftIncomplete,
        }
    }

    pub fn is_success(self) -> bool {
        matches!(self, Self::Complete | Self::CompleteUndone)
    }
}

/// How one episode ended: its outcome and, if it was not complete at
/// the end, the parts of the task's success test that failed then.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeEnd {
    pub outcome: EpisodeOutcome,
    pub unmet: Vec<&'static str>,
    /// Whether the robot had let go of the task's objects at the last step
    /// (`Task::released`).
    pub released: bool,
    /// Pixels between the tracked centroid's translation at the last step
    /// and the generated flow's last frame (None without a flow).
    pub gap_to_flow_end: Option<f64>,
}

/// Episodes by outcome (`genflow eval`'s breakdown, also in heldout.json).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OutcomeCounts {
    pub no_subgoal: usize,
    pub held_to_end: usize,
    pub left_incomplete: usize,
    pub complete: usize,
    pub complete_undone: usize,
    /// Of the episodes complete at the end, those with the objects released
    /// (the stricter test of `rl.require_release`).
    #[serde(default)]
    pub complete_released: usize,
    /// Among the episodes not complete at the end: how many failed each
    /// part of the success test at the last step.
    #[serde(default)]
    pub unmet: BTreeMap<String, usize>,
    /// Mean pixels from the generated flow's last frame at the last step,
    /// over the successes and over the rest (None: no such episode, or no flow).
    #[serde(default)]
    pub gap_to_flow_end_success: Option<f64>,
    #[serde(default)]
    pub gap_to_flow_end_failure: Option<f64>,
}

impl OutcomeCounts {
    pub fn of(ends: &[EpisodeEnd]) -> Self {
        let mut c = Self::default();
        let mean = |success: bool| {
            let gaps: Vec<f64> = ends.iter().filter(|e| e.outcome.is_success() == success).filter_map(|e| e.gap_to_flow_end).collect();
            (!gaps.is_empty()).then(|| gaps.iter().sum::<f64>() / gaps.len() as f64)
        };
        c.gap_to_flow_end_success = mean(true);
        c.gap_to_flow_end_failure = mean(false);
        for e in ends {
            c.complete_released += (e.outcome == EpisodeOutcome::Complete && e.released) as usize;
            for u in &e.unmet {
                *c.unmet.entry(u.to_string()).or_default() += 1;
            }
            *match e.outcome {
                EpisodeOutcome::NoSubgoal => &mut c.no_subgoal,
                EpisodeOutcome::HeldToEnd => &mut c.held_to_end,
                EpisodeOutcome::LeftIncomplete => &mut c.left_incomplete,
                EpisodeOutcome::Complete => &mut c.complete,
                EpisodeOutcome::CompleteUndone => &mut c.complete_undone,
            } += 1;
        }
        c
    }

    pub fn total(&self) -> usize {
        self.no_subgoal + self.held_to_end + self.left_incomplete + self.complete + self.complete_undone
    }

    /// One line for the eval summary.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{} never reached the sub-goal, {} held it to the end, {} left it incomplete, {} complete at the end ({} of them released), {} complete then undone",
            self.no_subgoal, self.held_to_end, self.left_incomplete, self.complete, self.complete_released, self.complete_undone
        );
        if !self.unmet.is_empty() {
            let parts: Vec<String> = self.unmet.iter().map(|(k, n)| format!("{n} not {k}")).collect();
            s.push_str(&format!("; of those not complete at the end: {}", parts.join(", ")));
        }
        let gap = |g: Option<f64>| g.map_or("-".to_string(), |g| format!("{g:.1} px"));
        if self.gap_to_flow_end_success.is_some() || self.gap_to_flow_end_failure.is_some() {
            s.push_str(&format!("; the object's end from the generated flow's end: {} in successes, {} in failures", gap(self.gap_to_flow_end_success), gap(self.gap_to_flow_end_failure)));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phase(subgoal: bool, success: bool) -> Phase {
        Phase { d_grip: 0.0, subgoal, success }
    }

    #[test]
    fn each_ending_is_told_apart() {
        // An episode's (sub-goal, complete) per step, folded as evaluate does.
        let run = |steps: &[(bool, bool)]| {
            let (g, s) = (steps.iter().any(|p| p.0), steps.iter().any(|p| p.1));
            let &(lg, ls) = steps.last().unwrap();
            EpisodeOutcome::of(s, g, &phase(lg, ls))
        };
        assert_eq!(run(&[(false, false), (false, false)]), EpisodeOutcome::NoSubgoal);
        assert_eq!(run(&[(false, false), (true, false)]), EpisodeOutcome::HeldToEnd);
        assert_eq!(run(&[(true, false), (false, false)]), EpisodeOutcome::LeftIncomplete);
        assert_eq!(run(&[(true, false), (false, true)]), EpisodeOutcome::Complete);
        assert_eq!(run(&[(true, false), (false, true), (true, false)]), EpisodeOutcome::CompleteUndone);
        // Contact tasks may complete while the sub-goal holds.
        assert_eq!(run(&[(true, true)]), EpisodeOutcome::Complete);
        let all = [EpisodeOutcome::NoSubgoal, EpisodeOutcome::HeldToEnd, EpisodeOutcome::HeldToEnd, EpisodeOutcome::Complete, EpisodeOutcome::CompleteUndone];
        let ends: Vec<EpisodeEnd> = all.iter().map(|&outcome| EpisodeEnd { outcome, unmet: if outcome == EpisodeOutcome::HeldToEnd { vec!["released", "near the plate"] } else { vec![] }, released: outcome == EpisodeOutcome::Complete, gap_to_flow_end: Some(if outcome.is_success() { 1.0 } else { 4.0 }) }).collect();
        let c = OutcomeCounts::of(&ends);
        assert_eq!((c.no_subgoal, c.held_to_end, c.left_incomplete, c.complete, c.complete_undone, c.total()), (1, 2, 0, 1, 1, 5));
        assert!(c.describe().contains("1 complete at the end (1 of them released)"), "{}", c.describe());
        assert_eq!((c.unmet["released"], c.unmet["near the plate"], c.unmet.len()), (2, 2, 2));
        assert!(c.describe().contains("2 not near the plate, 2 not released;"), "{}", c.describe());
        assert_eq!((c.gap_to_flow_end_success, c.gap_to_flow_end_failure), (Some(1.0), Some(4.0)));
        assert!(c.describe().ends_with("1.0 px in successes, 4.0 px in failures"), "{}", c.describe());
        assert_eq!(all.iter().filter(|o| o.is_success()).count(), 2);
    }
}
