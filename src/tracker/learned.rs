//! The learned tracker behind the `PointTracker` trait, for RL: frames are
//! pushed as they come and a window ending on the newest frame runs at
//! every frame (online windows at stride 1), so it never looks ahead and
//! never lags. `track_video` (for `collect`) runs offline at the model's
//! own stride.

use anyhow::{bail, Result};
use burn::tensor::Device;
use std::path::Path;

use super::model::TrackerNet;
use super::train::TrackerRun;
use super::window::{track_offline, OnlineTracks, Query};
use super::{Observation, PointTracker, TrackPoint};

pub struct LearnedTracker {
    net: TrackerNet,
    window: usize,
    stride: usize,
    size: usize,
    device: Device,
    tracks: Option<OnlineTracks>,
}

impl LearnedTracker {
    /// Loads a `train-tracker` run folder.
    pub fn open(dir: &Path, device: &Device) -> Result<Self> {
        let run = TrackerRun::open(dir)?;
        let net = run.load(device)?;
        let m = &run.config.model;
        Ok(Self { net, window: m.window, stride: m.stride, size: run.state.size, device: device.clone(), tracks: None })
    }

    /// Windows at every frame for the online `PointTracker` use.
    const ONLINE_STRIDE: usize = 1;

    fn online_stride(&self) -> usize {
        Self::ONLINE_STRIDE.min(self.window - 1).max(1)
    }

    /// The image size it was trained at.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Tracks `queries` (first-frame pixels) through a whole video of
    /// square RGB frames at the training size, offline: [frame][query].
    pub fn track_video(&self, frames: &[&[u8]], queries: &[[f32; 2]]) -> Vec<Vec<TrackPoint>> {
        let qs = queries.iter().map(|&xy| Query { frame: 0, xy }).collect();
        track_offline(&self.net, self.window, self.stride, frames, self.size, self.size, qs, &self.device)
    }

    fn push(&mut self, rgb: &[u8], w: usize, h: usize) -> Result<()> {
        let Some(tracks) = self.tracks.as_mut() else { bail!("the learned tracker was stepped before start") };
        tracks.push_frame(&self.net, rgb, h, w, &self.device);
        Ok(())
    }
}

impl PointTracker for LearnedTracker {
    fn start(&mut self, first: &Observation, queries: &[[f32; 2]]) -> Result<()> {
        if first.frame.width != self.size || first.frame.height != self.size {
            bail!("the learned tracker was trained on {} px frames, got {}x{}", self.size, first.frame.width, first.frame.height);
        }
        let qs = queries.iter().map(|&xy| Query { frame: 0, xy }).collect();
        self.tracks = Some(OnlineTracks::new(self.window, self.online_stride(), qs));
        self.push(&first.frame.rgb, first.frame.width, first.frame.height)
    }

    fn step(&mut self, obs: &Observation) -> Result<Vec<TrackPoint>> {
        self.push(&obs.frame.rgb, obs.frame.width, obs.frame.height)?;
        if obs.frame.width != self.size || obs.frame.height != self.size {
            bail!("the learned tracker was trained on {} px frames, got {}x{}", self.size, obs.frame.width, obs.frame.height);
        }
        let tracks = self.tracks.as_ref().expect("started");
        Ok(tracks.points_at(tracks.frames() - 1))
    }
}
