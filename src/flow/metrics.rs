//! Flow-versus-flow errors over a set of points: average and final
//! displacement error (ADE, FDE) in pixels, the delta-flow error (centroid
//! translation in pixels and rotation, averaged over the frames, and the
//! centroid's error at the last frame: where the reward's flow leads the
//! object), and visibility accuracy.

use serde::Serialize;

use super::Flow;

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FlowErrors {
    pub ade: f64,
    pub fde: f64,
    pub translation_error: f64,
    /// The centroid translation's error at the last frame, pixels.
    pub end_translation_error: f64,
    /// The predicted last-frame centroid translation projected on the true
    /// one, as a share of it (1: as far as the truth; below 1: short of it).
    pub end_reach: f64,
    pub rotation_error: f64,
    pub visibility_accuracy: f64,
}

/// The centroid of a point set.
pub fn centroid(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len().max(1) as f64;
    points.iter().fold([0.0; 2], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n])
}

/// The delta-flow of a point set (docs/design/tasks.md), from its first positions to
/// its current ones: centroid translation c(k) - c(0), and rotation
/// mean_i cross(P_i(k) - c(k), P_i(0) - c(0)) (pixels squared).
pub fn delta_flow_points(first: &[[f64; 2]], now: &[[f64; 2]]) -> ([f64; 2], f64) {
    assert_eq!(first.len(), now.len(), "delta-flow of two point sets of different sizes");
    let n = first.len().max(1) as f64;
    let (c0, ck) = (centroid(first), centroid(now));
    let rot = first.iter().zip(now).map(|(p0, p)| ((p[0] - ck[0]) * (p0[1] - c0[1]) - (p[1] - ck[1]) * (p0[0] - c0[0])) / n).sum();
    ([ck[0] - c0[0], ck[1] - c0[1]], rot)
}

/// Positions of `points` of `flow` at frame k.
pub fn positions(flow: &Flow, points: &[usize], k: usize) -> Vec<[f64; 2]> {
    points.iter().map(|&p| { let (u, v, _) = flow.at(k, p); [u as f64, v as f64] }).collect()
}

/// The delta-flow of points at frame k (docs/design/tasks.md): centroid translation
/// c(k) - c(0) and rotation mean_i cross(P_i(k) - c(k), P_i(0) - c(0)).
pub fn delta_flow(flow: &Flow, points: &[usize], k: usize) -> ([f64; 2], f64) {
    delta_flow_points(&positions(flow, points, 0), &positions(flow, points, k))
}

/// Errors of `predicted` against `truth` on `points` (same T, H, W).
pub fn flow_errors(predicted: &Flow, truth: &Flow, points: &[usize]) -> FlowErrors {
    assert_eq!((predicted.t, predicted.h, predicted.w), (truth.t, truth.h, truth.w));
    let t = truth.t;
    let (mut ade, mut fde, mut vis_ok, mut n) = (0.0, 0.0, 0usize, 0usize);
    for &p in points {
        for k in 0..t {
            let (pu, pv, pvis) = predicted.at(k, p);
            let (tu, tv, tvis) = truth.at(k, p);
            let d = (((pu - tu) as f64).powi(2) + ((pv - tv) as f64).powi(2)).sqrt();
            ade += d;
            if k == t - 1 {
                fde += d;
            }
            vis_ok += (pvis == tvis) as usize;
            n += 1;
        }
    }
    let (mut te, mut re, mut end, mut reach) = (0.0, 0.0, 0.0, 1.0);
    for k in 0..t {
        let (pt, pr) = delta_flow(predicted, points, k);
        let (tt, tr) = delta_flow(truth, points, k);
        let e = ((pt[0] - tt[0]).powi(2) + (pt[1] - tt[1]).powi(2)).sqrt();
        te += e / t as f64;
        re += (pr - tr).abs() / t as f64;
        if k == t - 1 {
            end = e;
            let len2 = tt[0] * tt[0] + tt[1] * tt[1];
            if len2 > 1e-9 {
                reach = (pt[0] * tt[0] + pt[1] * tt[1]) / len2;
            }
        }
    }
    let m = points.len().max(1) as f64;
    FlowErrors {
        ade: ade / n.max(1) as f64,
        fde: fde / m,
        translation_error: te,
        end_translation_error: end,
        end_reach: reach,
        rotation_error: re,
        visibility_accuracy: vis_ok as f64 / n.max(1) as f64,
    }
}

/// A flow where every point stays at its frame-0 position, visible.
pub fn zero_motion(truth: &Flow) -> Flow {
    let n = truth.h * truth.w;
    let mut f = truth.clone();
    for k in 0..truth.t {
        for p in 0..n {
            let (u0, v0, _) = truth.at(0, p);
            f.data[k * n + p] = u0;
            f.data[(truth.t + k) * n + p] = v0;
            f.data[(2 * truth.t + k) * n + p] = 1.0;
        }
    }
    f
}

/// Mean displacement from frame 0 of each grid point over `flows`
/// ([T][N] of (du, dv)) and the fraction of them visible.
pub fn mean_displacement(flows: &[&Flow]) -> Vec<(f32, f32, f32)> {
    let f0 = flows[0];
    let n = f0.h * f0.w;
    let mut acc = vec![(0f32, 0f32, 0f32); f0.t * n];
    for f in flows {
        for k in 0..f.t {
            for p in 0..n {
                let (u0, v0, _) = f.at(0, p);
                let (u, v, vis) = f.at(k, p);
                let a = &mut acc[k * n + p];
                let (du, dv) = if (u - u0).is_finite() && (v - v0).is_finite() { (u - u0, v - v0) } else { (0.0, 0.0) };
                a.0 += du / flows.len() as f32;
                a.1 += dv / flows.len() as f32;
                a.2 += vis as u8 as f32 / flows.len() as f32;
            }
        }
    }
    acc
}

/// The mean-flow baseline: `truth`'s frame-0 points moved by a mean displacement.
pub fn apply_displacement(truth: &Flow, mean: &[(f32, f32, f32)]) -> Flow {
    let n = truth.h * truth.w;
    let mut f = truth.clone();
    for k in 0..truth.t {
        for p in 0..n {
            let (u0, v0, _) = truth.at(0, p);
            let (du, dv, vis) = mean[k * n + p];
            f.data[k * n + p] = u0 + du;
            f.data[(truth.t + k) * n + p] = v0 + dv;
            f.data[(2 * truth.t + k) * n + p] = (vis >= 0.5) as u8 as f32;
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(t: usize, speed: f32) -> Flow {
        // Two points moving right at `speed` px per frame, always visible.
        let n = 2;
        let mut data = vec![0f32; 3 * t * n];
        for k in 0..t {
            for p in 0..n {
                data[k * n + p] = 10.0 * p as f32 + speed * k as f32;
                data[(t + k) * n + p] = 5.0;
                data[(2 * t + k) * n + p] = 1.0;
            }
        }
        Flow { t, h: 1, w: 2, data }
    }

    #[test]
    fn errors_of_a_perfect_and_a_static_prediction() {
        let truth = line(5, 2.0);
        let perfect = flow_errors(&truth, &truth, &[0, 1]);
        assert_eq!((perfect.ade, perfect.fde, perfect.visibility_accuracy), (0.0, 0.0, 1.0));
        let still = flow_errors(&zero_motion(&truth), &truth, &[0, 1]);
        // Displacements 0, 2, 4, 6, 8: ADE 4, FDE 8.
        assert!((still.ade - 4.0).abs() < 1e-9 && (still.fde - 8.0).abs() < 1e-9);
        assert!((still.translation_error - 4.0).abs() < 1e-9);
        assert!((still.end_translation_error - 8.0).abs() < 1e-9 && perfect.end_translation_error == 0.0);
        assert!(still.end_reach.abs() < 1e-9 && (perfect.end_reach - 1.0).abs() < 1e-9);
        let mean = apply_displacement(&truth, &mean_displacement(&[&truth]));
        assert!(flow_errors(&mean, &truth, &[0, 1]).ade < 1e-6);
    }
}
