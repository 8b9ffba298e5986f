//! A uniform H x W grid of keypoints inside a box.

use super::BBox;

/// Row-major H x W points (u, v) at the centres of an H x W split of the box.
pub fn grid_in_box(b: &BBox, h: usize, w: usize) -> Vec<[f32; 2]> {
    let mut out = Vec::with_capacity(h * w);
    for i in 0..h {
        for j in 0..w {
            let u = b.x0 + (b.x1 - b.x0) * (j as f32 + 0.5) / w as f32;
            let v = b.y0 + (b.y1 - b.y0) * (i as f32 + 0.5) / h as f32;
            out.push([u, v]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn grid_is_row_major_and_inside() {
        let b = super::BBox { x0: 10.0, y0: 20.0, x1: 30.0, y1: 60.0 };
        let g = super::grid_in_box(&b, 2, 4);
        assert_eq!(g.len(), 8);
        assert_eq!(g[0], [12.5, 30.0]);
        assert_eq!(g[3], [27.5, 30.0]);
        assert_eq!(g[4], [12.5, 50.0]);
    }
}
