//! `genflow generate` and `genflow eval flow`: flows from a trained flow
//! model, and how close they come to the true ones.

use anyhow::Result;
use std::path::Path;

use super::emit;
use crate::diffusion::{EvalFlow, EvalOptions};
use crate::nn::ComputeDevice;

pub use crate::diffusion::Source;

/// `genflow generate`.
pub fn generate(checkpoint: &Path, source: Source, seed: u64, out: &Path, kind: ComputeDevice, json: bool) -> Result<()> {
    let g = crate::diffusion::generate_to(checkpoint, source, seed, out, kind)?;
    emit(&g, json, |g| format!("generated a {}-frame flow ({} points after the filters) in {:.2} s: {}, {}, {}", g.frames, g.points, g.seconds, g.out, g.png, g.gif))
}

/// `eval flow`: the library's evaluation (`diffusion::evaluate`), printed.
pub fn eval(checkpoint: &Path, dataset: &Path, seed: u64, opts: EvalOptions, kind: ComputeDevice, json: bool) -> Result<EvalFlow> {
    let e = crate::diffusion::evaluate(checkpoint, dataset, seed, opts, kind)?;
    emit(&e, json, |e| {
        let mut s = format!(
            "{} held-out episodes, sampling seed {}, {} draw(s) averaged per flow, guidance {}, {} DDIM steps, the {} weights ({:.2} s per generated flow); errors in pixels (end: the centroid at the last frame; reach: how far along the true last-frame translation it gets):\n{:<20} {:>8} {:>8} {:>12} {:>8} {:>7} {:>10} {:>10}\n",
            e.episodes, e.seed, e.samples, e.guidance, e.ddim_steps, e.weights, e.seconds_per_flow, "", "ADE", "FDE", "translation", "end", "reach", "rotation", "visibility"
        );
        for r in &e.rows {
            let f = &r.errors;
            s.push_str(&format!("{:<20} {:>8.2} {:>8.2} {:>12.2} {:>8.2} {:>7.2} {:>10.1} {:>9.1}%\n", r.name, f.ade, f.fde, f.translation_error, f.end_translation_error, f.end_reach, f.rotation_error, 100.0 * f.visibility_accuracy));
        }
        if let Some(px) = e.end_point_error {
            s.push_str(&format!("the end-point head's guess: {px:.2} px from the true end, on average\n"));
        }
        s.push_str(&format!("generated (left) and true (right) tracks: {}", e.picture));
        s
    })?;
    Ok(e)
}
