//! The oracle tracker: lifts each query pixel to 3-D with the first frame's
//! depth, attaches it to the body it lands on (the world, for pixels on
//! nothing), and projects it into every later frame. Visibility is a depth
//! test against the frame's rendered depth. (Points on a flex, for cloth,
//! will follow the flex vertices around them; the cloth task brings that.)

use anyhow::{bail, Result};
use nalgebra::{Point3, Vector3};

use super::{Observation, PointTracker, TrackPoint};
use crate::sim::{Camera, World};

/// Depth slack of the visibility test: a fixed part plus a part growing
/// with distance (depth-buffer resolution and pixel footprint).
const DEPTH_TOLERANCE_M: f64 = 0.01;
const DEPTH_TOLERANCE_REL: f64 = 0.01;

#[derive(Clone, Default)]
pub struct OracleTracker {
    /// Per query: body it is attached to (None = world) and its position in that body's frame.
    points: Vec<(Option<usize>, Vector3<f64>)>,
}

impl OracleTracker {
    pub fn new() -> Self {
        Self::default()
    }

    /// The world position of point `i` in the world's current state.
    pub fn world_point(&self, world: &World, i: usize) -> [f64; 3] {
        let (body, local) = self.points[i];
        match body {
            None => local.into(),
            Some(b) => {
                let p = Vector3::from(world.body_pos(b)) + world.body_rotation(b) * local;
                p.into()
            }
        }
    }

    /// Pixel positions of every point, without a rendered frame (so with
    /// no visibility): what the RL reward needs every step, cheaply.
    pub fn project(&self, world: &World, camera: &Camera) -> Vec<Option<[f64; 2]>> {
        (0..self.points.len()).map(|i| camera.project(self.world_point(world, i)).map(|[u, v, _]| [u, v])).collect()
    }
}

impl PointTracker for OracleTracker {
    fn start(&mut self, first: &Observation, queries: &[[f32; 2]]) -> Result<()> {
        let Some(seg) = first.segmentation else { bail!("the oracle tracker needs the first frame's segmentation") };
        let Some(depth) = first.frame.depth.as_ref() else { bail!("the oracle tracker needs the first frame's depth") };
        let (w, h) = (first.frame.width, first.frame.height);
        self.points = queries
            .iter()
            .map(|&[u, v]| {
                let x = (u.floor() as usize).min(w - 1);
                let y = (v.floor() as usize).min(h - 1);
                let z = depth[y * w + x] as f64;
                let p = first.camera.unproject(u as f64, v as f64, z);
                let body = seg.body_at(x, y);
                if body > 0 {
                    let b = body as usize;
                    let local = first.world.body_rotation(b).inverse() * (Vector3::from(p) - Vector3::from(first.world.body_pos(b)));
                    (Some(b), local)
                } else {
                    (None, Point3::from(p).coords)
                }
            })
            .collect();
        Ok(())
    }

    fn step(&mut self, obs: &Observation) -> Result<Vec<TrackPoint>> {
        let frame = obs.frame;
        if frame.depth.is_none() {
            bail!("the oracle tracker needs depth in every frame");
        }
        Ok((0..self.points.len())
            .map(|i| {
                let p = self.world_point(obs.world, i);
                match obs.camera.project(p) {
                    Some([u, v, z]) => {
                        let visible = obs.camera.is_visible(p, frame, DEPTH_TOLERANCE_M + DEPTH_TOLERANCE_REL * z);
                        TrackPoint { u: u as f32, v: v as f32, visible }
                    }
                    None => TrackPoint { u: f32::NAN, v: f32::NAN, visible: false },
                }
            })
            .collect())
    }
}
