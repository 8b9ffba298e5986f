//! Where train-rl's wall time goes, measured inside the training loop
//! itself (not a benchmark's stand-in): resets with their flow generation,
//! acting, replay sampling, the environment step and the update (each on
//! its own thread when they overlap, so both are timed), the side-by-side
//! wall, episode bookkeeping, evaluations and checkpoints.
//! Timings only: nothing here feeds back into the run.

use serde::Serialize;
use std::time::Duration;

#[derive(Clone, Debug, Default, Serialize)]
pub struct LoopTimes {
    pub agent_steps: usize,
    pub updates: usize,
    pub episodes: usize,
    pub evaluations: usize,
    /// Seconds of each part, summed over this process's share of the run.
    pub resets_s: f64,
    pub acting_s: f64,
    pub sampling_s: f64,
    /// The environment step (three control periods: IK, physics, tracking, reward, observation).
    pub env_step_s: f64,
    /// The update, timed on the thread that ran it.
    pub update_s: f64,
    /// Wall time of the environment step and the update together (side by
    /// side with `rl.overlap`, else one after the other).
    pub step_and_update_s: f64,
    /// Replay insert, the episode's table row and progress.
    pub bookkeeping_s: f64,
    pub evaluations_s: f64,
    pub checkpoints_s: f64,
    /// The whole loop, wall.
    pub total_s: f64,
}

/// The two halves of one step, each timed where it ran.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepTimes {
    pub env: Duration,
    pub update: Duration,
}

impl LoopTimes {
    pub fn add_step(&mut self, t: StepTimes, wall: f64, updated: bool) {
        self.agent_steps += 1;
        self.updates += updated as usize;
        self.env_step_s += t.env.as_secs_f64();
        self.update_s += t.update.as_secs_f64();
        self.step_and_update_s += wall;
    }

    /// (label, milliseconds per agent step) for the per-step parts, then
    /// (label, seconds) for the per-run ones, in the order a reader wants them.
    pub fn rows(&self) -> Vec<(String, f64, &'static str)> {
        let per = |s: f64| 1e3 * s / self.agent_steps.max(1) as f64;
        let per_update = 1e3 * self.update_s / self.updates.max(1) as f64;
        let accounted = self.resets_s + self.acting_s + self.sampling_s + self.step_and_update_s + self.bookkeeping_s + self.evaluations_s + self.checkpoints_s;
        vec![
            ("env step (3 control periods)".into(), per(self.env_step_s), "ms per agent step"),
            (format!("update ({per_update:.2} ms each, {} updates)", self.updates), per(self.update_s), "ms per agent step"),
            ("env step and update, wall".into(), per(self.step_and_update_s), "ms per agent step"),
            ("acting".into(), per(self.acting_s), "ms per agent step"),
            ("replay sampling".into(), per(self.sampling_s), "ms per agent step"),
            ("replay insert, rows, progress".into(), per(self.bookkeeping_s), "ms per agent step"),
            (format!("resets with flow generation ({} episodes)", self.episodes), self.resets_s, "s"),
            (format!("evaluations ({})", self.evaluations), self.evaluations_s, "s"),
            ("checkpoints".into(), self.checkpoints_s, "s"),
            ("the rest".into(), self.total_s - accounted, "s"),
            ("the loop".into(), self.total_s, "s"),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_step_rows_divide_by_agent_steps_and_the_rest_is_what_no_part_took() {
        let mut t = LoopTimes::default();
        for _ in 0..4 {
            t.add_step(StepTimes { env: Duration::from_millis(6), update: Duration::from_millis(8) }, 0.010, true);
        }
        t.add_step(StepTimes { env: Duration::from_millis(6), update: Duration::ZERO }, 0.006, false);
        t.resets_s = 1.0;
        t.total_s = 2.0;
        let rows = t.rows();
        let get = |label: &str| rows.iter().find(|r| r.0.starts_with(label)).unwrap().1;
        assert!((get("env step (") - 6.0).abs() < 1e-9);
        // 32 ms of updates over 5 agent steps; the label gives the 8 ms each.
        assert!((get("update") - 6.4).abs() < 1e-9);
        assert!(rows.iter().any(|r| r.0.starts_with("update (8.00 ms each, 4 updates)")));
        assert!((get("env step and update, wall") - 9.2).abs() < 1e-9);
        assert!((get("the rest") - (2.0 - 1.0 - 0.046)).abs() < 1e-9);
    }
}
