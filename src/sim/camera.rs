//! Pinhole camera model of a MuJoCo camera: intrinsics from fovy and the
//! image size, extrinsics from the camera's pose, world-to-pixel projection
//! and visibility by a depth test.
//!
//! Pixel coordinates: (u, v) with u to the right and v down, origin at the
//! top-left corner of the image; pixel (i, j) covers [j, j+1) x [i, i+1),
//! so its centre is at (j + 0.5, i + 0.5).

use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use super::{Frame, World};

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// MuJoCo's cameras have square pixels and a vertical field of view.
    pub fn from_fovy(fovy_deg: f64, width: usize, height: usize) -> Self {
        let f = 0.5 * height as f64 / (0.5 * fovy_deg.to_radians()).tan();
        Self { fx: f, fy: f, cx: 0.5 * width as f64, cy: 0.5 * height as f64, width, height }
    }

    /// The 3x3 matrix K, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
    }
}

/// A camera's intrinsics and its pose in the world at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    /// Camera position in the world.
    pub position: Point3<f64>,
    /// Columns: the camera's x (right), y (up) and z (backwards) axes in
    /// world coordinates, MuJoCo's convention (it looks along -z).
    pub rotation: Matrix3<f64>,
}

impl Camera {
    /// The model camera `camera` as it is in the world's current state.
    pub fn of(world: &World, camera: usize, width: usize, height: usize) -> Self {
        let fovy = world.model().cam_fovy()[camera];
        let d = world.data();
        let p = d.cam_xpos()[camera];
        let m = d.cam_xmat()[camera];
        Self {
            intrinsics: Intrinsics::from_fovy(fovy, width, height),
            position: Point3::new(p[0], p[1], p[2]),
            rotation: Matrix3::from_row_slice(&m),
        }
    }

    /// World-to-camera transform as a 4x4 row-major matrix in the OpenCV
    /// convention (x right, y down, z forward), for use with [`Intrinsics::matrix`].
    pub fn extrinsics_opencv(&self) -> [[f64; 4]; 4] {
        let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let r = flip * self.rotation.transpose();
        let t = -(r * self.position.coords);
        let mut out = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                out[i][j] = r[(i, j)];
            }
            out[i][3] = t[i];
        }
        out[3][3] = 1.0;
        out
    }

    /// Projects a world point to (u, v, depth); depth is the distance along
    /// the view axis (what the depth image holds). None behind the camera.
    pub fn project(&self, point: [f64; 3]) -> Option<[f64; 3]> {
        let pc = self.rotation.transpose() * (Point3::from(point) - self.position);
        let depth = -pc.z;
        if depth <= 1e-9 {
            return None;
        }
        let k = &self.intrinsics;
        Some([k.cx + k.fx * pc.x / depth, k.cy - k.fy * pc.y / depth, depth])
    }

    /// Lifts pixel (u, v) at view depth `depth` back to a world point.
    pub fn unproject(&self, u: f64, v: f64, depth: f64) -> [f64; 3] {
        let k = &self.intrinsics;
        let pc = Vector3::new((u - k.cx) / k.fx * depth, -(v - k.cy) / k.fy * depth, -depth);
        let p = self.position + self.rotation * pc;
        [p.x, p.y, p.z]
    }

    /// Whether a world point is in the image and not hidden behind another
    /// surface: its depth is at most the rendered depth at its pixel plus
    /// `tolerance` metres.
    pub fn is_visible(&self, point: [f64; 3], frame: &Frame, tolerance: f64) -> bool {
        let Some([u, v, z]) = self.project(point) else { return false };
        if u < 0.0 || v < 0.0 || u >= frame.width as f64 || v >= frame.height as f64 {
            return false;
        }
        match frame.depth_at(u as usize, v as usize) {
            Some(d) => z <= d as f64 + tolerance,
            None => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_follow_fovy() {
        let k = Intrinsics::from_fovy(90.0, 200, 100);
        assert!((k.fy - 50.0).abs() < 1e-9);
        assert_eq!((k.cx, k.cy), (100.0, 50.0));
    }

    #[test]
    fn project_then_unproject_round_trips() {
        let cam = Camera {
            intrinsics: Intrinsics::from_fovy(45.0, 64, 48),
            position: Point3::new(1.0, 2.0, 3.0),
            rotation: nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.9).into_inner(),
        };
        let p = cam.unproject(10.5, 40.25, 2.5);
        let q = cam.project(p).unwrap();
        assert!((q[0] - 10.5).abs() < 1e-9 && (q[1] - 40.25).abs() < 1e-9 && (q[2] - 2.5).abs() < 1e-9);
        // The OpenCV extrinsics agree with the projection.
        let e = cam.extrinsics_opencv();
        let pc: Vec<f64> = (0..3).map(|i| e[i][0] * p[0] + e[i][1] * p[1] + e[i][2] * p[2] + e[i][3]).collect();
        let k = cam.intrinsics;
        assert!((k.fx * pc[0] / pc[2] + k.cx - 10.5).abs() < 1e-9);
        assert!((k.fy * pc[1] / pc[2] + k.cy - 40.25).abs() < 1e-9);
    }
}
