//! The `tracker` section of the config: the learned tracker's size, its
//! sliding windows, and how it is trained.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerModelConfig {
    /// Width of the stride-4 feature map (and of the first encoder level, halved).
    pub channels: usize,
    /// Feature-pyramid levels (strides 4, 8, 16, ...).
    pub levels: usize,
    /// Correlation window radius in each level's cells: (2r+1)^2 values per level.
    pub radius: usize,
    /// Token width of the transformer.
    pub dim: usize,
    pub heads: usize,
    /// Blocks, each attention along time then across tracks.
    pub blocks: usize,
    /// Learned virtual tracks that carry attention across the real ones.
    pub virtual_tracks: usize,
    /// Refinement iterations per window.
    pub iterations: usize,
    /// Frames per sliding window, and frames the window moves each time.
    pub window: usize,
    pub stride: usize,
}

/// Colour jitter of training clips (the appearance randomisation done on
/// the images; one draw per clip, so a track keeps its look over time).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AugmentConfig {
    /// Largest brightness offset and contrast change, as fractions.
    pub brightness: f32,
    pub contrast: f32,
    /// Largest per-channel gain change (shifts the hue of every object).
    pub colour: f32,
    /// Std of per-pixel noise, in [0, 1] units.
    pub noise: f32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    pub model: TrackerModelConfig,
    pub steps: usize,
    pub lr: f64,
    pub weight_decay: f32,
    /// Clips (windows) per step and tracks per clip.
    pub batch: usize,
    pub points: usize,
    /// Share of a clip's tracks drawn from the object's moving points (the
    /// rest from the whole keypoint grid, background and robot included).
    pub object_share: f64,
    /// Clips take every k-th frame, k drawn from 1..=max_frame_step (speeds
    /// from the dataset's own up to k times it; RL tracks every action-repeat).
    pub max_frame_step: usize,
    /// Weight of iteration k's position loss: gamma^(iterations - 1 - k).
    pub gamma: f32,
    /// Weight of the position loss on occluded points (visible ones: 1).
    pub occluded_weight: f32,
    pub visibility_weight: f32,
    pub augment: AugmentConfig,
    /// Every k-th episode is held out for validation and `eval tracker`.
    pub holdout_every: usize,
    pub val_every: usize,
    pub checkpoint_every: usize,
}

impl TrackerConfig {
    pub fn validate(&self) -> Result<()> {
        let m = &self.model;
        if m.channels < 8 || m.channels % 2 != 0 {
            bail!("tracker.model.channels: expected an even number >= 8, got {}", m.channels);
        }
        if !(1..=4).contains(&m.levels) {
            bail!("tracker.model.levels: expected 1..=4, got {}", m.levels);
        }
        if m.radius == 0 || m.radius > 8 {
            bail!("tracker.model.radius: expected 1..=8, got {}", m.radius);
        }
        if m.heads == 0 || m.dim % m.heads != 0 {
            bail!("tracker.model.dim: expected a multiple of heads ({}), got {}", m.heads, m.dim);
        }
        if m.iterations == 0 || m.blocks == 0 || m.virtual_tracks == 0 {
            bail!("tracker.model.iterations, blocks and virtual_tracks: expected at least 1");
        }
        if m.window < 2 || m.stride == 0 || m.stride >= m.window {
            bail!("tracker.model: expected window >= 2 and 1 <= stride < window, got window {} stride {}", m.window, m.stride);
        }
        if self.batch == 0 || self.points == 0 || self.max_frame_step == 0 {
            bail!("tracker.batch, points and max_frame_step: expected at least 1");
        }
        if !(0.0..=1.0).contains(&self.object_share) {
            bail!("tracker.object_share: expected 0..=1, got {}", self.object_share);
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            bail!("tracker.lr: expected a positive number, got {}", self.lr);
        }
        if self.val_every == 0 || self.checkpoint_every == 0 {
            bail!("tracker.val_every and checkpoint_every: expected at least 1");
        }
        Ok(())
    }
}
