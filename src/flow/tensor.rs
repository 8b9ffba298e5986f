//! The flow tensor F in R^{3 x T x H x W}: channel 0 is u, 1 is v (pixels),
//! 2 is visibility (0 or 1), for an H x W grid of points at T frames.

/// One point in one frame: pixel position and visibility (what a tracker reports).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrackPoint {
    pub u: f32,
    pub v: f32,
    pub visible: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Flow {
    pub t: usize,
    pub h: usize,
    pub w: usize,
    /// Row-major [3, T, H, W].
    pub data: Vec<f32>,
}

/// T frame indices spread uniformly over `frames` recorded frames, first and last included.
pub fn resample_indices(frames: usize, t: usize) -> Vec<usize> {
    assert!(frames > 0 && t > 0);
    if t == 1 {
        return vec![0];
    }
    (0..t).map(|k| ((k as f64 * (frames - 1) as f64 / (t - 1) as f64).round()) as usize).collect()
}

impl Flow {
    /// The flow at `indices` of full-rate tracks ([frame][point]).
    pub fn from_tracks(tracks: &[Vec<TrackPoint>], indices: &[usize], h: usize, w: usize) -> Self {
        let t = indices.len();
        let n = h * w;
        let mut data = vec![0f32; 3 * t * n];
        for (k, &f) in indices.iter().enumerate() {
            for (p, tp) in tracks[f].iter().enumerate().take(n) {
                data[k * n + p] = tp.u;
                data[(t + k) * n + p] = tp.v;
                data[(2 * t + k) * n + p] = tp.visible as u8 as f32;
            }
        }
        Self { t, h, w, data }
    }

    /// (u, v, visible) of point `p` at frame `k`.
    pub fn at(&self, k: usize, p: usize) -> (f32, f32, bool) {
        let n = self.h * self.w;
        (self.data[k * n + p], self.data[(self.t + k) * n + p], self.data[(2 * self.t + k) * n + p] > 0.5)
    }

    pub fn shape(&self) -> [usize; 4] {
        [3, self.t, self.h, self.w]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_spans_the_episode() {
        assert_eq!(resample_indices(101, 5), vec![0, 25, 50, 75, 100]);
        assert_eq!(resample_indices(10, 32).len(), 32);
        assert_eq!(*resample_indices(10, 32).last().unwrap(), 9);
    }

    #[test]
    fn flow_layout_is_channel_time_row_col() {
        let tp = |u: f32, v: f32, vis: bool| TrackPoint { u, v, visible: vis };
        let tracks = vec![vec![tp(1.0, 2.0, true), tp(3.0, 4.0, false)], vec![tp(5.0, 6.0, true), tp(7.0, 8.0, true)]];
        let f = Flow::from_tracks(&tracks, &[0, 1], 1, 2);
        assert_eq!(f.shape(), [3, 2, 1, 2]);
        assert_eq!(f.at(0, 1), (3.0, 4.0, false));
        assert_eq!(f.at(1, 0), (5.0, 6.0, true));
        assert_eq!(f.data, vec![1.0, 3.0, 5.0, 7.0, 2.0, 4.0, 6.0, 8.0, 1.0, 0.0, 1.0, 1.0]);
    }
}
