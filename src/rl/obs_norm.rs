//! Observation normalisation for vector observations: per-dimension mean
//! and standard deviation measured on the seed frames' observations, then
//! frozen, so that metres, radians, image widths and flags reach the
//! networks on one scale (a 1 cm offset of the tool is 0.01 raw, about 0.1
//! normalised). Frozen statistics keep the learner's input fixed, which a
//! running average would not; they are saved beside the networks
//! (`obs_norm.json`) and used by every later act, update and evaluation.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::io::write_atomic;

/// Smallest deviation a dimension is divided by: a quantity that did not
/// move in the seed frames (a constant flag, the held orientation) is
/// centred but not blown up.
pub const MIN_STD: f32 = 1e-2;
/// Normalised values are clipped to this range, as in common RL toolkits.
pub const CLIP: f32 = 10.0;
const FILE: &str = "obs_norm.json";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsNorm {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl ObsNorm {
    /// The statistics of `rows` (each `dim` numbers long).
    pub fn fit<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize) -> Result<Self> {
        let (mut n, mut sum, mut sq) = (0usize, vec![0.0f64; dim], vec![0.0f64; dim]);
        for r in rows {
            if r.len() != dim {
                bail!("observation normalisation: a row of {} numbers, expected {dim}", r.len());
            }
            n += 1;
            for (i, &v) in r.iter().enumerate() {
                sum[i] += v as f64;
                sq[i] += (v as f64) * (v as f64);
            }
        }
        if n == 0 {
            bail!("observation normalisation: no observation to measure");
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let std = sq.iter().zip(&mean).map(|(q, m)| ((q / n as f64 - m * m).max(0.0).sqrt() as f32).max(MIN_STD)).collect();
        Ok(Self { mean: mean.into_iter().map(|m| m as f32).collect(), std })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Normalises `values` in place: one or more rows of `dim` numbers.
    pub fn apply(&self, values: &mut [f32]) {
        let d = self.dim();
        for row in values.chunks_mut(d) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *v = ((*v - m) / s).clamp(-CLIP, CLIP);
            }
        }
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        write_atomic(dir.join(FILE), serde_json::to_string_pretty(self)?.as_bytes())
    }

    /// The statistics saved in `dir`, if any, checked against `dim`.
    pub fn load(dir: &Path, dim: usize) -> Result<Option<Self>> {
        let path = dir.join(FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let n: Self = serde_json::from_str(&text).with_context(|| format!("{}: not observation statistics (mean, std)", path.display()))?;
        if n.mean.len() != dim || n.std.len() != dim {
            bail!("{}: statistics of {} / {} numbers, the policy's observation has {dim}", path.display(), n.mean.len(), n.std.len());
        }
        if n.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) || n.mean.iter().any(|m| !m.is_finite()) {
            bail!("{}: expected finite means and positive deviations", path.display());
        }
        Ok(Some(n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitted_rows_come_out_centred_and_unit_scaled() {
        let rows: Vec<Vec<f32>> = (0..100).map(|i| vec![0.5 + 0.01 * (i % 10) as f32, 3.0, -2.0 + i as f32]).collect();
        let n = ObsNorm::fit(rows.iter().map(|r| r.as_slice()), 3).unwrap();
        assert_eq!(n.std[1], MIN_STD, "a constant dimension is divided by the floor");
        let mut all: Vec<f32> = rows.concat();
        n.apply(&mut all);
        for d in [0, 2] {
            let col: Vec<f32> = all.iter().skip(d).step_by(3).copied().collect();
            let mean = col.iter().sum::<f32>() / col.len() as f32;
            let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / col.len() as f32;
            assert!(mean.abs() < 1e-4 && (var - 1.0).abs() < 1e-3, "dim {d}: mean {mean}, var {var}");
        }
        let mut far = vec![0.5, 3.0, 1e6];
        n.apply(&mut far);
        assert_eq!(far[2], CLIP);
    }

    #[test]
    fn saved_statistics_load_back_and_wrong_sizes_are_refused() {
        let dir = std::env::temp_dir().join(format!("genflow-obs-norm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let n = ObsNorm { mean: vec![1.0, 2.0], std: vec![0.5, 0.25] };
        n.save(&dir).unwrap();
        assert_eq!(ObsNorm::load(&dir, 2).unwrap(), Some(n));
        let err = ObsNorm::load(&dir, 3).unwrap_err().to_string();
        assert!(err.contains("obs_norm.json") && err.contains("3"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(ObsNorm::load(&dir, 2).unwrap(), None);
    }
}
