//! The oracle point predictor, a floor for `eval flow`: it is told where
//! the task placed its objects and goals (the initial condition the episode's
//! seed draws, which no generator sees) and predicts the moving points'
//! mean displacement at every frame with a ridge regression on those
//! positions, fitted per (task, robot) on the training episodes and applied
//! as a rigid shift of the first frame's points. The data's own spread in
//! timing is what it cannot explain, so no generator needs to beat it; it
//! shows how much of the gap to the truth is left to explain.

use anyhow::{Context, Result};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

use crate::data::{Dataset, EpisodeEntry, FlowSample};
use crate::env::Env;
use crate::flow::{apply_displacement, Flow};
use crate::robots::RobotKind;

/// Ridge strength on standardised features: enough to keep constant and
/// collinear columns (a fixed height, two objects that move together) harmless.
const RIDGE: f64 = 1e-3;

/// A fitted linear map from one group's positions to its displacement path.
struct Fit {
    mean: Vec<f64>,
    scale: Vec<f64>,
    /// [features + 1, 2T]: an intercept row, then one row per feature.
    weights: DMatrix<f64>,
}

pub struct OraclePredictor {
    fits: BTreeMap<(String, String), Fit>,
    /// One environment per (task, robot), loaded once, for the tasks' initial conditions.
    envs: BTreeMap<(String, String), Env>,
}

/// The initial condition's positions, in the name order of the task's map.
fn features(entry: &EpisodeEntry, envs: &mut BTreeMap<(String, String), Env>) -> Result<Vec<f64>> {
    let key = (entry.task.clone(), entry.robot.clone());
    if !envs.contains_key(&key) {
        let robot = RobotKind::parse(&entry.robot).with_context(|| format!("episode {}: unknown robot '{}'", entry.file, entry.robot))?;
        envs.insert(key.clone(), Env::new(&entry.task, robot)?);
    }
    let env = &envs[&key];
    let init = env.task().sample_init(&mut ChaCha8Rng::seed_from_u64(entry.seed));
    Ok(init.positions.values().flatten().copied().collect())
}

/// The mean displacement from frame 0 of `points` at every frame, [u_0.., v_0..].
pub fn mean_path(flow: &Flow, points: &[usize]) -> Vec<f64> {
    let mut path = vec![0f64; 2 * flow.t];
    for k in 0..flow.t {
        let (mut n, mut du, mut dv) = (0usize, 0f64, 0f64);
        for &p in points {
            let (u0, v0, _) = flow.at(0, p);
            let (u, v, _) = flow.at(k, p);
            if (u - u0).is_finite() && (v - v0).is_finite() {
                (n, du, dv) = (n + 1, du + (u - u0) as f64, dv + (v - v0) as f64);
            }
        }
        path[k] = du / n.max(1) as f64;
        path[flow.t + k] = dv / n.max(1) as f64;
    }
    path
}

fn filtered(sample: &FlowSample) -> Vec<usize> {
    sample.filtered_indices.iter().map(|&p| p as usize).collect()
}

impl OraclePredictor {
    /// Fits one map per (task, robot) on the dataset's episodes `train`.
    pub fn fit(ds: &Dataset, train: &[usize]) -> Result<Self> {
        let mut envs = BTreeMap::new();
        let mut groups: BTreeMap<(String, String), (Vec<Vec<f64>>, Vec<Vec<f64>>)> = BTreeMap::new();
        for &i in train {
            let sample = ds.sample(i)?;
            let x = features(&sample.entry, &mut envs)?;
            let y = mean_path(&sample.flow, &filtered(&sample));
            let g = groups.entry((sample.entry.task.clone(), sample.entry.robot.clone())).or_default();
            g.0.push(x);
            g.1.push(y);
        }
        let fits = groups.into_iter().map(|(k, (xs, ys))| (k, Fit::ridge(&xs, &ys))).collect();
        Ok(Self { fits, envs })
    }

    /// The predicted flow for a held-out sample (`None`: no training episode
    /// of its task and robot): the first frame's points shifted rigidly.
    pub fn predict(&mut self, sample: &FlowSample) -> Result<Option<Flow>> {
        let key = (sample.entry.task.clone(), sample.entry.robot.clone());
        let Some(fit) = self.fits.get(&key) else { return Ok(None) };
        let path = fit.apply(&features(&sample.entry, &mut self.envs)?);
        // Every point takes the same displacement, visible throughout.
        let (t, n) = (sample.flow.t, sample.flow.h * sample.flow.w);
        let shift: Vec<(f32, f32, f32)> = (0..t).flat_map(|k| std::iter::repeat_n((path[k] as f32, path[t + k] as f32, 1.0), n)).collect();
        Ok(Some(apply_displacement(&sample.flow, &shift)))
    }
}

impl Fit {
    fn ridge(xs: &[Vec<f64>], ys: &[Vec<f64>]) -> Self {
        let (n, d, out) = (xs.len(), xs[0].len(), ys[0].len());
        let mean: Vec<f64> = (0..d).map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n as f64).collect();
        let scale: Vec<f64> = (0..d)
            .map(|j| {
                let var = xs.iter().map(|x| (x[j] - mean[j]).powi(2)).sum::<f64>() / n as f64;
                if var > 1e-12 { var.sqrt() } else { 1.0 }
            })
            .collect();
        let design = DMatrix::from_fn(n, d + 1, |i, j| if j == 0 { 1.0 } else { (xs[i][j - 1] - mean[j - 1]) / scale[j - 1] });
        let targets = DMatrix::from_fn(n, out, |i, j| ys[i][j]);
        let mut gram = design.transpose() * &design;
        for j in 1..=d {
            gram[(j, j)] += RIDGE * n as f64;
        }
        gram[(0, 0)] += 1e-9;
        let rhs = design.transpose() * targets;
        let weights = gram.cholesky().map(|c| c.solve(&rhs)).unwrap_or_else(|| DMatrix::zeros(d + 1, out));
        Self { mean, scale, weights }
    }

    fn apply(&self, x: &[f64]) -> Vec<f64> {
        let row = DVector::from_iterator(x.len() + 1, std::iter::once(1.0).chain(x.iter().enumerate().map(|(j, v)| (v - self.mean[j]) / self.scale[j])));
        (self.weights.transpose() * row).iter().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ridge_fit_recovers_a_linear_map_and_ignores_a_constant_feature() {
        // y = [2 + 3 a, -1 + 0.5 b]; feature c is constant.
        let xs: Vec<Vec<f64>> = (0..12).map(|i| vec![i as f64 * 0.1, (i * 7 % 5) as f64, 0.4]).collect();
        let ys: Vec<Vec<f64>> = xs.iter().map(|x| vec![2.0 + 3.0 * x[0], -1.0 + 0.5 * x[1]]).collect();
        let fit = Fit::ridge(&xs, &ys);
        let got = fit.apply(&[0.55, 3.0, 0.4]);
        assert!((got[0] - (2.0 + 3.0 * 0.55)).abs() < 0.02, "{got:?}");
        assert!((got[1] - 0.5).abs() < 0.02, "{got:?}");
    }

    #[test]
    fn the_mean_path_is_the_points_mean_displacement() {
        // Two points over two frames: (0,0)->(2,4) and (10,10)->(14,10).
        let flow = Flow { t: 2, h: 1, w: 2, data: vec![0.0, 10.0, 2.0, 14.0, 0.0, 10.0, 4.0, 10.0, 1.0, 1.0, 1.0, 1.0] };
        assert_eq!(mean_path(&flow, &[0, 1]), vec![0.0, 3.0, 0.0, 2.0]);
        assert_eq!(mean_path(&flow, &[1]), vec![0.0, 4.0, 0.0, 0.0]);
    }
}
