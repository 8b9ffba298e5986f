//! Sliding windows along a video, as CoTracker runs: windows of `window`
//! frames, each starting `stride` frames after the one before; a window's
//! frames that an earlier window already estimated start from those
//! estimates, the new ones from the last estimate. The last window ends
//! on the last frame (it starts earlier when the video does not fill the
//! schedule).
//!
//! `OnlineTracks` takes frames one by one and runs a window as soon as its
//! last frame has arrived, so it only ever sees the past (what RL needs);
//! `track_offline` encodes a whole video in batches and runs the same
//! windows. The two agree (tested).

use burn::tensor::{Device, Tensor, TensorData};

use super::model::{TrackerNet, WindowInput};
use super::TrackPoint;

/// A point to track: the frame it is given in and its pixel position there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Query {
    pub frame: usize,
    pub xy: [f32; 2],
}

/// One RGB frame (H x W x 3, u8) as [3, H, W] values in [0, 1].
pub fn planar(rgb: &[u8], h: usize, w: usize) -> Vec<f32> {
    assert_eq!(rgb.len(), h * w * 3, "frame of {} bytes, expected {h} x {w} x 3", rgb.len());
    (0..3).flat_map(|c| (0..h * w).map(move |i| rgb[i * 3 + c] as f32 / 255.0)).collect()
}

/// RGB frames (H x W x 3, u8) as one [B, 3, H, W] tensor in [0, 1].
pub fn frames_tensor(frames: &[&[u8]], h: usize, w: usize, device: &Device) -> Tensor<4> {
    let v: Vec<f32> = frames.iter().flat_map(|f| planar(f, h, w)).collect();
    Tensor::from_data(TensorData::new(v, [frames.len(), 3, h, w]), device)
}

pub struct OnlineTracks {
    window: usize,
    stride: usize,
    queries: Vec<Query>,
    /// Per frame: its pyramid, each level [1, C, h, w].
    features: Vec<Vec<Tensor<4>>>,
    /// Per query: its feature (C values), once its frame has arrived.
    query_features: Vec<Option<Vec<f32>>>,
    /// Per frame, per query: the latest estimate and visibility probability.
    xy: Vec<Vec<[f32; 2]>>,
    vis: Vec<Vec<f32>>,
    /// Frames estimated so far (every frame before this one).
    estimated: usize,
    /// Start of the next window in the schedule.
    next_start: usize,
}

impl OnlineTracks {
    pub fn new(window: usize, stride: usize, queries: Vec<Query>) -> Self {
        let n = queries.len();
        Self { window, stride, queries, features: vec![], query_features: vec![None; n], xy: vec![], vis: vec![], estimated: 0, next_start: 0 }
    }

    /// Adds the next frame's stride-4 features [1, C, h, w] and runs every
    /// window that is now complete.
    pub fn push_features(&mut self, net: &TrackerNet, features: Tensor<4>) {
        let t = self.features.len();
        let here: Vec<usize> = (0..self.queries.len()).filter(|&i| self.queries[i].frame == t).collect();
        if !here.is_empty() {
            let pts: Vec<[f32; 2]> = here.iter().map(|&i| self.queries[i].xy).collect();
            let f = net.query_features(features.clone(), &[pts]).into_data().try_to_vec::<f32>().expect("f32 features");
            let c = f.len() / here.len();
            for (k, &i) in here.iter().enumerate() {
                self.query_features[i] = Some(f[k * c..(k + 1) * c].to_vec());
            }
        }
        self.features.push(net.pyramid(features));
        let n = self.queries.len();
        self.xy.push(self.queries.iter().map(|q| q.xy).collect());
        self.vis.push(vec![0.0; n]);
        while self.next_start + self.window <= self.features.len() {
            self.run(net, self.next_start, self.next_start + self.window);
            self.next_start += self.stride;
        }
    }

    /// Encodes and adds one RGB frame.
    pub fn push_frame(&mut self, net: &TrackerNet, rgb: &[u8], h: usize, w: usize, device: &Device) {
        let x = frames_tensor(&[rgb], h, w, device);
        self.push_features(net, net.encoder.forward(x));
    }

    /// Runs the window that ends on the last frame, if frames are left
    /// unestimated (the end of a video).
    pub fn finish(&mut self, net: &TrackerNet) {
        let f = self.features.len();
        if f > 0 && self.estimated < f {
            self.run(net, f.saturating_sub(self.window), f);
        }
    }

    /// Frames received.
    pub fn frames(&self) -> usize {
        self.features.len()
    }

    /// The tracks in frame t: its own estimate once a window covered it,
    /// else the latest estimate before it (the online lag).
    pub fn points_at(&self, t: usize) -> Vec<TrackPoint> {
        let src = if t < self.estimated { t } else { self.estimated.saturating_sub(1) };
        (0..self.queries.len())
            .map(|i| {
                let q = self.queries[i];
                if t < q.frame {
                    return TrackPoint { u: q.xy[0], v: q.xy[1], visible: false };
                }
                if t == q.frame || self.estimated == 0 || src < q.frame {
                    return TrackPoint { u: q.xy[0], v: q.xy[1], visible: true };
                }
                let [u, v] = self.xy[src][i];
                TrackPoint { u, v, visible: self.vis[src][i] > 0.5 }
            })
            .collect()
    }

    /// Every frame's tracks: [frame][query].
    pub fn tracks(&self) -> Vec<Vec<TrackPoint>> {
        (0..self.features.len()).map(|t| self.points_at(t)).collect()
    }

    fn run(&mut self, net: &TrackerNet, a: usize, e: usize) {
        let (n, s) = (self.queries.len(), e - a);
        if n == 0 {
            self.estimated = self.estimated.max(e);
            return;
        }
        let device = self.features[a][0].device();
        let c = self.features[a][0].dims()[1];
        let last = self.estimated.checked_sub(1);
        let mut init_xy = Vec::with_capacity(n * s);
        let mut init_vis = Vec::with_capacity(n * s);
        let mut active = Vec::with_capacity(n * s);
        let mut qf = Vec::with_capacity(n * c);
        for (i, q) in self.queries.iter().enumerate() {
            qf.extend(self.query_features[i].clone().unwrap_or_else(|| vec![0.0; c]));
            for t in a..e {
                let from = if t < self.estimated { Some(t) } else { last };
                let (xy, vis) = match from {
                    Some(k) if k > q.frame => (self.xy[k][i], self.vis[k][i]),
                    _ => (q.xy, 1.0),
                };
                init_xy.push(xy);
                init_vis.push(vis);
                active.push(if t > q.frame { 1.0 } else { 0.0 });
            }
        }
        let levels = self.features[a].len();
        let pyramid: Vec<Tensor<5>> = (0..levels)
            .map(|l| {
                let maps: Vec<Tensor<4>> = (a..e).map(|t| self.features[t][l].clone()).collect();
                let [_, c, h, w] = maps[0].dims();
                Tensor::cat(maps, 0).reshape([1, s, c, h, w])
            })
            .collect();
        let input = WindowInput {
            queries: Tensor::from_data(TensorData::new(qf, [1, n, c]), &device),
            query_xy: self.queries.iter().map(|q| q.xy).collect(),
            init_xy,
            init_vis,
            active,
            b: 1,
            n,
            s,
        };
        let (xy, vis) = net.forward_window(&pyramid, &input).host();
        for (i, q) in self.queries.iter().enumerate() {
            for (k, t) in (a..e).enumerate() {
                if t > q.frame {
                    self.xy[t][i] = xy[i * s + k];
                    self.vis[t][i] = vis[i * s + k];
                }
            }
        }
        self.estimated = self.estimated.max(e);
    }
}

/// Tracks `queries` through a video frame by frame, as a causal tracker
/// would: [frame][query], each frame's tracks as they stood when it arrived.
#[allow(clippy::too_many_arguments)]
pub fn track_online(net: &TrackerNet, window: usize, stride: usize, frames: &[&[u8]], h: usize, w: usize, queries: Vec<Query>, device: &Device) -> Vec<Vec<TrackPoint>> {
    let mut online = OnlineTracks::new(window, stride, queries);
    frames
        .iter()
        .map(|f| {
            online.push_frame(net, f, h, w, device);
            online.points_at(online.frames() - 1)
        })
        .collect()
}

/// Tracks `queries` through a whole video (RGB frames H x W x 3), the
/// frames encoded in batches of 16: [frame][query].
pub fn track_offline(net: &TrackerNet, window: usize, stride: usize, frames: &[&[u8]], h: usize, w: usize, queries: Vec<Query>, device: &Device) -> Vec<Vec<TrackPoint>> {
    let mut online = OnlineTracks::new(window, stride, queries);
    for chunk in frames.chunks(16) {
        let feats = net.encoder.forward(frames_tensor(chunk, h, w, device));
        let [b, c, fh, fw] = feats.dims();
        for k in 0..b {
            online.push_features(net, feats.clone().slice([k..k + 1, 0..c, 0..fh, 0..fw]));
        }
    }
    online.finish(net);
    online.tracks()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracker::TrackerModelConfig;

    fn tiny() -> TrackerModelConfig {
        TrackerModelConfig { channels: 8, levels: 2, radius: 2, dim: 16, heads: 2, blocks: 1, virtual_tracks: 4, iterations: 2, window: 4, stride: 2 }
    }

    /// A bright square moving 1 px a frame over a fixed pattern.
    fn video(frames: usize, size: usize) -> Vec<Vec<u8>> {
        (0..frames)
            .map(|t| {
                let mut f: Vec<u8> = (0..size * size * 3).map(|i| ((i * 37) % 101) as u8).collect();
                for y in 10..18 {
                    for x in (8 + t)..(16 + t) {
                        f[(y * size + x) * 3..(y * size + x) * 3 + 3].copy_from_slice(&[250, 40, 40]);
                    }
                }
                f
            })
            .collect()
    }

    #[test]
    fn online_tracking_equals_offline_and_never_reads_ahead() {
        let (_seeded, device) = crate::nn::seeded_for_test(21);
        let cfg = tiny();
        let net = TrackerNet::new(&cfg, &device);
        let (size, n) = (32, 11); // 11 frames do not fill the 4/2 schedule: the last window starts early
        let frames = video(n, size);
        let queries = vec![Query { frame: 0, xy: [12.0, 14.0] }, Query { frame: 3, xy: [14.5, 12.0] }, Query { frame: 0, xy: [25.0, 25.0] }];
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let offline = track_offline(&net, cfg.window, cfg.stride, &refs, size, size, queries.clone(), &device);
        let mut online = OnlineTracks::new(cfg.window, cfg.stride, queries.clone());
        let mut as_they_came = Vec::new();
        for f in &frames {
            online.push_frame(&net, f, size, size, &device);
            as_they_came.push(online.points_at(online.frames() - 1));
        }
        online.finish(&net);
        let all = online.tracks();
        assert_eq!(all.len(), n);
        for (t, (a, b)) in all.iter().zip(&offline).enumerate() {
            for (i, (p, q)) in a.iter().zip(b).enumerate() {
                assert!((p.u - q.u).abs() < 1e-3 && (p.v - q.v).abs() < 1e-3 && p.visible == q.visible, "frame {t} point {i}: online {p:?} offline {q:?}");
            }
        }
        // The second query is held at its position, hidden, before its frame.
        assert_eq!(all[1][1], TrackPoint { u: 14.5, v: 12.0, visible: false });
        // What the online tracker said at frame t does not change when the
        // frames after t do.
        let mut scrambled = frames.clone();
        for f in scrambled.iter_mut().skip(6) {
            f.iter_mut().for_each(|x| *x = 255 - *x);
        }
        let mut other = OnlineTracks::new(cfg.window, cfg.stride, queries);
        for (t, f) in scrambled.iter().enumerate().take(6) {
            other.push_frame(&net, f, size, size, &device);
            assert_eq!(other.points_at(t), as_they_came[t], "frame {t}");
        }
        // Windows ran: the estimates moved off the queries.
        assert!(all[n - 1][0] != TrackPoint { u: 12.0, v: 14.0, visible: true });
    }
}
