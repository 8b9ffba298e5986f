//! Bilinear sampling of feature maps at sub-cell positions, and the local
//! correlation windows a track reads at every pyramid level.
//!
//! Coordinates are image pixels with pixel x covering [x, x+1); a feature
//! cell j at stride s covers [s j, s (j+1)), so image u sits at cell
//! coordinate u / s - 0.5. Taps outside the map read zero.
//! The sample positions come from the current track estimates, which are
//! not differentiated through (as in RAFT and CoTracker), so the taps are
//! worked out on the host and only the sampled values carry gradients.

use burn::tensor::{Int, Tensor, TensorData};

/// The four bilinear taps (flat index into an h x w map, weight) of the
/// cell coordinate (x, y); taps off the map get index 0 and weight 0.
pub fn bilinear_taps(x: f32, y: f32, h: usize, w: usize) -> [(i64, f32); 4] {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let mut taps = [(0i64, 0f32); 4];
    let corners = [(0.0, 0.0, (1.0 - fx) * (1.0 - fy)), (1.0, 0.0, fx * (1.0 - fy)), (0.0, 1.0, (1.0 - fx) * fy), (1.0, 1.0, fx * fy)];
    for (k, (dx, dy, wt)) in corners.into_iter().enumerate() {
        let (cx, cy) = (x0 + dx, y0 + dy);
        if cx >= 0.0 && cy >= 0.0 && (cx as usize) < w && (cy as usize) < h && wt.is_finite() {
            taps[k] = ((cy as usize * w + cx as usize) as i64, wt);
        }
    }
    taps
}

/// Image pixel -> cell coordinate at `stride`.
pub fn to_cell(p: f32, stride: f32) -> f32 {
    p / stride - 0.5
}

/// Features [B, N, C] of `points[b][n]` (image pixels) on maps [B, C, H, W]
/// at `stride`.
pub fn sample_at_points(maps: Tensor<4>, points: &[Vec<[f32; 2]>], stride: f32) -> Tensor<3> {
    let [b, c, h, w] = maps.dims();
    let n = points.first().map_or(0, |p| p.len());
    assert_eq!(points.len(), b, "one point list per map");
    let device = maps.device();
    let mut idx = Vec::with_capacity(b * n * 4);
    let mut wts = Vec::with_capacity(b * n * 4);
    for pts in points {
        assert_eq!(pts.len(), n, "the same number of points per map");
        for &[u, v] in pts {
            for (i, wt) in bilinear_taps(to_cell(u, stride), to_cell(v, stride), h, w) {
                idx.push(i);
                wts.push(wt);
            }
        }
    }
    let flat = maps.reshape([b, c, h * w]);
    let index = Tensor::<1, Int>::from_data(TensorData::new(idx, [b * n * 4]), &device).reshape([b, 1, n * 4]).repeat_dim(1, c);
    let picked = flat.gather(2, index).reshape([b, c, n, 4]);
    let weights = Tensor::<4>::from_data(TensorData::new(wts, [b, 1, n, 4]), &device);
    (picked * weights).sum_dim(3).reshape([b, c, n]).swap_dims(1, 2)
}

/// Offsets of a (2r+1) x (2r+1) window, row by row.
pub fn window_offsets(radius: usize) -> Vec<(f32, f32)> {
    let r = radius as i32;
    (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (dx as f32, dy as f32))).collect()
}

/// Local correlation of each track's query feature with the frames of a
/// window at one pyramid level.
///
/// `queries`: [B, N, C]; `maps`: [B, S, C, H, W] (the window's frames at
/// this level, stride `stride`); `coords[(b * N + n) * S + t]`: the track's
/// current estimate in frame t (image pixels). Returns [B, N, S, (2r+1)^2],
/// scaled by 1/sqrt(C).
pub fn local_correlation(queries: Tensor<3>, maps: Tensor<5>, coords: &[[f32; 2]], stride: f32, radius: usize) -> Tensor<4> {
    let [b, s, c, h, w] = maps.dims();
    let n = queries.dims()[1];
    assert_eq!(coords.len(), b * n * s, "one coordinate per track and frame");
    let device = queries.device();
    let offsets = window_offsets(radius);
    let k = offsets.len();
    let hw = h * w;
    // [B, C, S*H*W]: every frame's cells side by side.
    let flat = maps.reshape([b, s, c, hw]).swap_dims(1, 2).reshape([b, c, s * hw]);
    let corr = queries.matmul(flat).mul_scalar(1.0 / (c as f32).sqrt()); // [B, N, S*H*W]
    let mut idx = Vec::with_capacity(b * n * s * k * 4);
    let mut wts = Vec::with_capacity(b * n * s * k * 4);
    for bi in 0..b {
        for ni in 0..n {
            for t in 0..s {
                let [u, v] = coords[(bi * n + ni) * s + t];
                let (cx, cy) = (to_cell(u, stride), to_cell(v, stride));
                for &(dx, dy) in &offsets {
                    for (i, wt) in bilinear_taps(cx + dx, cy + dy, h, w) {
                        idx.push(i + (t * hw) as i64);
                        wts.push(wt);
                    }
                }
            }
        }
    }
    let index = Tensor::<1, Int>::from_data(TensorData::new(idx, [b * n * s * k * 4]), &device).reshape([b, n, s * k * 4]);
    let picked = corr.gather(2, index).reshape([b * n * s * k, 4]);
    let weights = Tensor::<2>::from_data(TensorData::new(wts, [b * n * s * k, 4]), &device);
    (picked * weights).sum_dim(1).reshape([b, n, s, k])
}

/// Halves a map's resolution by averaging 2 x 2 cells (odd edges dropped).
pub fn pool2(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    let (h2, w2) = (h / 2, w / 2);
    let x = if h % 2 == 1 || w % 2 == 1 { x.slice([0..b, 0..c, 0..h2 * 2, 0..w2 * 2]) } else { x };
    x.reshape([b * c * h2, 2, w2, 2]).mean_dim(1).mean_dim(3).reshape([b, c, h2, w2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn bilinear_taps_weigh_to_one_inside_and_drop_outside() {
        let taps = bilinear_taps(2.25, 3.5, 8, 8);
        let sum: f32 = taps.iter().map(|t| t.1).sum();
        assert!((sum - 1.0).abs() < 1e-6);
        assert_eq!(taps[0], (3 * 8 + 2, 0.75 * 0.5));
        let off = bilinear_taps(-3.0, 2.0, 8, 8);
        assert!(off.iter().all(|t| t.1 == 0.0));
        let edge = bilinear_taps(7.5, 0.0, 8, 8); // the right neighbour is off the map
        assert!((edge.iter().map(|t| t.1).sum::<f32>() - 0.5).abs() < 1e-6);
    }

    #[test]
    fn sampling_at_a_cell_centre_reads_that_cell() {
        let (_seeded, device) = crate::nn::seeded_for_test(11);
        let maps = Tensor::<4>::random([2, 5, 6, 7], Distribution::Normal(0.0, 1.0), &device);
        // Cell (x 3, y 2) at stride 4 has its centre at pixel (14, 10).
        let got = sample_at_points(maps.clone(), &[vec![[14.0, 10.0]], vec![[2.0, 2.0]]], 4.0);
        let want0 = maps.clone().slice([0..1, 0..5, 2..3, 3..4]).reshape([5]);
        let want1 = maps.slice([1..2, 0..5, 0..1, 0..1]).reshape([5]);
        let g = got.into_data().try_to_vec::<f32>().unwrap();
        let (w0, w1) = (want0.into_data().try_to_vec::<f32>().unwrap(), want1.into_data().try_to_vec::<f32>().unwrap());
        for i in 0..5 {
            assert!((g[i] - w0[i]).abs() < 1e-5 && (g[5 + i] - w1[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn a_feature_map_correlated_with_itself_peaks_at_the_query() {
        let (_seeded, device) = crate::nn::seeded_for_test(12);
        let (c, h, w, radius) = (32, 16, 16, 3);
        let map = Tensor::<4>::random([1, c, h, w], Distribution::Normal(0.0, 1.0), &device);
        // Queries at cell centres and between cells, away from the border.
        let points = vec![[22.0f32, 30.0], [41.0, 17.0], [34.0, 46.0]];
        let queries = sample_at_points(map.clone(), &[points.clone()], 4.0);
        let maps = map.reshape([1, 1, c, h, w]);
        let corr = local_correlation(queries, maps, &points, 4.0, radius);
        let k = (2 * radius + 1) * (2 * radius + 1);
        let v = corr.into_data().try_to_vec::<f32>().unwrap();
        for (i, p) in points.iter().enumerate() {
            let row = &v[i * k..(i + 1) * k];
            let best = (0..k).max_by(|&a, &b| row[a].total_cmp(&row[b])).unwrap();
            assert_eq!(best, k / 2, "query {p:?}: the window peaks at offset {best}, not at its centre");
        }
    }

    #[test]
    fn pooling_averages_two_by_two_cells() {
        let (_seeded, device) = crate::nn::seeded_for_test(13);
        let x = Tensor::<4>::from_data(TensorData::new((0..16).map(|i| i as f32).collect::<Vec<_>>(), [1, 1, 4, 4]), &device);
        let y = pool2(x).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(y, vec![2.5, 4.5, 10.5, 12.5]);
    }
}
