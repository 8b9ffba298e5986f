//! Summaries of the training commands.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use super::emit;
use crate::diffusion::MetricRow;

#[derive(Serialize)]
struct StageSummary {
    stage: &'static str,
    steps: usize,
    final_loss: f64,
    final_val_loss: Option<f64>,
    steps_per_s: f64,
}

pub fn summarise(rows: &[MetricRow], out: &Path, json: bool) -> Result<()> {
    let mut stages: Vec<StageSummary> = Vec::new();
    for r in rows {
        match stages.iter_mut().find(|s| s.stage == r.stage.name()) {
            Some(s) => {
                s.steps = r.step;
                s.final_loss = r.loss;
                s.final_val_loss = r.val_loss;
                s.steps_per_s = r.steps_per_s;
            }
            None => stages.push(StageSummary { stage: r.stage.name(), steps: r.step, final_loss: r.loss, final_val_loss: r.val_loss, steps_per_s: r.steps_per_s }),
        }
    }
    emit(&stages, json, |s| {
        let lines: Vec<String> = s
            .iter()
            .map(|s| format!("  {:<8} {:>6} steps  loss {:.5}  val {}  {:.2} steps/s", s.stage, s.steps, s.final_loss, s.final_val_loss.map_or("-".into(), |v| format!("{v:.5}")), s.steps_per_s))
            .collect();
        format!("trained into {} (metrics.csv, loss.png, *.safetensors):\n{}", out.display(), lines.join("\n"))
    })
}
