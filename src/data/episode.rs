//! One episode's arrays and the `.npz` file that holds them. Names and
//! shapes (S: image size, L: actions, T x H x W: flow, N = H*W):
//!
//! | array | dtype | shape |
//! |---|---|---|
//! | first_frame | uint8 | [S, S, 3] |
//! | first_depth | float32 | [S, S] (metres along the view axis) |
//! | first_segmentation | int64 | [S, S] (body id, -1 none) |
//! | frames | uint8 | [F, S, S, 3] (every k-th step; F = 0 when not stored) |
//! | frames_index | int64 | [F] (step of each stored frame) |
//! | flow | float32 | [3, T, H, W] (u, v pixels; visibility 0/1) |
//! | flow_frame_index | int64 | [T] (step of each flow frame) |
//! | keypoints | float32 | [N, 2] (first-frame u, v of the grid) |
//! | tracks | float32 | [L+1, N, 3] (every step; absent when not stored) |
//! | moving_mask, segment_mask | bool | [N] |
//! | filtered_indices | int64 | [P] (points that passed both filters, sampled) |
//! | bbox | float32 | [4] (x0, y0, x1, y1) |
//! | actions | float64 | [L, A] |
//! | proprio | float64 | [L+1, D] |
//! | object_poses | float64 | [L+1, K, 7] (x, y, z, qw, qx, qy, qz) |
//! | success | bool | [L+1] |
//! | intrinsics | float64 | [3, 3] |
//! | extrinsics | float64 | [4, 4] (world to camera, OpenCV axes) |

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::flow::Flow;
use crate::io::{Npz, NpzReader};

#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeArrays {
    pub size: usize,
    pub first_frame: Vec<u8>,
    pub first_depth: Vec<f32>,
    pub first_segmentation: Vec<i64>,
    pub frames: Vec<u8>,
    pub frames_index: Vec<i64>,
    pub flow: Flow,
    pub flow_frame_index: Vec<i64>,
    pub keypoints: Vec<f32>,
    pub tracks: Option<Vec<f32>>,
    pub moving_mask: Vec<bool>,
    pub segment_mask: Vec<bool>,
    pub filtered_indices: Vec<i64>,
    pub bbox: [f32; 4],
    pub actions: Vec<f64>,
    pub action_dim: usize,
    pub proprio: Vec<f64>,
    pub proprio_dim: usize,
    pub object_poses: Vec<f64>,
    pub objects: usize,
    pub success: Vec<bool>,
    pub intrinsics: [[f64; 3]; 3],
    pub extrinsics: [[f64; 4]; 4],
}

impl EpisodeArrays {
    /// Actions in the episode (L).
    pub fn len(&self) -> usize {
        self.actions.len() / self.action_dim.max(1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn points(&self) -> usize {
        self.flow.h * self.flow.w
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let (s, l, n) = (self.size, self.len(), self.points());
        let f = self.frames_index.len();
        let mut z = Npz::new();
        z.u8("first_frame", &[s, s, 3], self.first_frame.clone())
            .f32("first_depth", &[s, s], self.first_depth.clone())
            .i64("first_segmentation", &[s, s], self.first_segmentation.clone())
            .u8("frames", &[f, s, s, 3], self.frames.clone())
            .i64("frames_index", &[f], self.frames_index.clone())
            .f32("flow", &self.flow.shape(), self.flow.data.clone())
            .i64("flow_frame_index", &[self.flow.t], self.flow_frame_index.clone())
            .f32("keypoints", &[n, 2], self.keypoints.clone())
            .bool("moving_mask", &[n], self.moving_mask.clone())
            .bool("segment_mask", &[n], self.segment_mask.clone())
            .i64("filtered_indices", &[self.filtered_indices.len()], self.filtered_indices.clone())
            .f32("bbox", &[4], self.bbox.to_vec())
            .f64("actions", &[l, self.action_dim], self.actions.clone())
            .f64("proprio", &[l + 1, self.proprio_dim], self.proprio.clone())
            .f64("object_poses", &[l + 1, self.objects, 7], self.object_poses.clone())
            .bool("success", &[l + 1], self.success.clone())
            .f64("intrinsics", &[3, 3], self.intrinsics.concat())
            .f64("extrinsics", &[4, 4], self.extrinsics.concat());
        if let Some(t) = &self.tracks {
            z.f32("tracks", &[l + 1, n, 3], t.clone());
        }
        z.save(path)
    }

    /// Reads an episode file, checking every array's presence and shape.
    pub fn load(path: &Path) -> Result<Self> {
        if !path.is_file() {
            bail!("episode file {} does not exist", path.display());
        }
        let mut z = NpzReader::open(path)?;
        let (ff, fshape) = z.f64("first_frame")?;
        if fshape.len() != 3 || fshape[0] != fshape[1] || fshape[2] != 3 {
            bail!("{}: array 'first_frame' has shape {fshape:?}, expected [S, S, 3]", path.display());
        }
        let s = fshape[0];
        let (flow, flow_shape) = z.f64("flow")?;
        if flow_shape.len() != 4 || flow_shape[0] != 3 {
            bail!("{}: array 'flow' has shape {flow_shape:?}, expected [3, T, H, W]", path.display());
        }
        let (t, h, w) = (flow_shape[1], flow_shape[2], flow_shape[3]);
        let n = h * w;
        let (actions, ashape) = z.f64("actions")?;
        if ashape.len() != 2 {
            bail!("{}: array 'actions' has shape {ashape:?}, expected [L, A]", path.display());
        }
        let (l, a) = (ashape[0], ashape[1]);
        let (proprio, pshape) = z.f64("proprio")?;
        if pshape.len() != 2 || pshape[0] != l + 1 {
            bail!("{}: array 'proprio' has shape {pshape:?}, expected [{}, D]", path.display(), l + 1);
        }
        let (poses, oshape) = z.f64("object_poses")?;
        if oshape.len() != 3 || oshape[0] != l + 1 || oshape[2] != 7 {
            bail!("{}: array 'object_poses' has shape {oshape:?}, expected [{}, K, 7]", path.display(), l + 1);
        }
        let (fi, fishape) = z.f64("frames_index")?;
        let frames = z.f64_shaped("frames", &[fishape[0], s, s, 3])?;
        let filtered = z.f64("filtered_indices")?.0;
        let tracks = if z.has("tracks") { Some(z.f64_shaped("tracks", &[l + 1, n, 3])?) } else { None };
        let k = z.f64_shaped("intrinsics", &[3, 3])?;
        let e = z.f64_shaped("extrinsics", &[4, 4])?;
        let to_bool = |v: Vec<f64>| v.into_iter().map(|x| x != 0.0).collect::<Vec<bool>>();
        let bbox = z.f64_shaped("bbox", &[4])?;
        Ok(Self {
            size: s,
            first_frame: ff.iter().map(|&x| x as u8).collect(),
            first_depth: z.f64_shaped("first_depth", &[s, s])?.into_iter().map(|x| x as f32).collect(),
            first_segmentation: z.f64_shaped("first_segmentation", &[s, s])?.into_iter().map(|x| x as i64).collect(),
            frames: frames.into_iter().map(|x| x as u8).collect(),
            frames_index: fi.into_iter().map(|x| x as i64).collect(),
            flow: Flow { t, h, w, data: flow.into_iter().map(|x| x as f32).collect() },
            flow_frame_index: z.f64_shaped("flow_frame_index", &[t])?.into_iter().map(|x| x as i64).collect(),
            keypoints: z.f64_shaped("keypoints", &[n, 2])?.into_iter().map(|x| x as f32).collect(),
            tracks: tracks.map(|t| t.into_iter().map(|x| x as f32).collect()),
            moving_mask: to_bool(z.f64_shaped("moving_mask", &[n])?),
            segment_mask: to_bool(z.f64_shaped("segment_mask", &[n])?),
            filtered_indices: filtered.into_iter().map(|x| x as i64).collect(),
            bbox: [bbox[0] as f32, bbox[1] as f32, bbox[2] as f32, bbox[3] as f32],
            actions,
            action_dim: a,
            proprio,
            proprio_dim: pshape[1],
            object_poses: poses,
            objects: oshape[1],
            success: to_bool(z.f64_shaped("success", &[l + 1])?),
            intrinsics: [[k[0], k[1], k[2]], [k[3], k[4], k[5]], [k[6], k[7], k[8]]],
            extrinsics: [[e[0], e[1], e[2], e[3]], [e[4], e[5], e[6], e[7]], [e[8], e[9], e[10], e[11]], [e[12], e[13], e[14], e[15]]],
        })
    }
}

/// What `collect` knows of one planned episode once it is done: written
/// atomically beside the episode file, so that a resumed run skips it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRecord {
    pub task: String,
    pub robot: String,
    pub index: usize,
    pub seed: u64,
    pub success: bool,
    /// Whether the episode is in the dataset (its file exists).
    pub kept: bool,
    /// Why it was dropped, when it was.
    pub reason: Option<String>,
    pub length: usize,
    /// Points that passed both filters.
    pub points_passed: usize,
    pub file: Option<String>,
    pub sha256: Option<String>,
}
