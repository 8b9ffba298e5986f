//! The object detector: a bounding box of the task's object in the first
//! frame. In simulation it comes from segmentation; the trait lets a
//! learned detector (the paper uses Grounding DINO) take its place.

use serde::{Deserialize, Serialize};

use crate::sim::{Frame, Segmentation};

/// A box in pixels: [x0, x1) x [y0, y1), top-left origin.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl BBox {
    pub fn to_array(self) -> [f32; 4] {
        [self.x0, self.y0, self.x1, self.y1]
    }
}

pub trait Detector {
    /// The box of the object described by `text` (bodies `object_bodies`
    /// in simulation), or None when it is not in view.
    fn detect(&self, frame: &Frame, segmentation: &Segmentation, object_bodies: &[usize], text: &str) -> Option<BBox>;
}

/// The box around the pixels that show the object's bodies.
pub struct SegmentationDetector {
    /// Fewer pixels than this count as not seen.
    pub min_pixels: usize,
}

impl Default for SegmentationDetector {
    fn default() -> Self {
        Self { min_pixels: 4 }
    }
}

impl Detector for SegmentationDetector {
    fn detect(&self, _frame: &Frame, seg: &Segmentation, object_bodies: &[usize], _text: &str) -> Option<BBox> {
        let mask = seg.mask_of(object_bodies);
        let (mut x0, mut y0, mut x1, mut y1, mut n) = (usize::MAX, usize::MAX, 0, 0, 0);
        for (i, &m) in mask.iter().enumerate() {
            if m {
                let (x, y) = (i % seg.width, i / seg.width);
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
                n += 1;
            }
        }
        (n >= self.min_pixels).then(|| BBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32, y1: y1 as f32 })
    }
}
