//! Object-centric flow: keypoint grids in a detected box, the flow tensor
//! F in R^{3 x T x H x W} (u, v in pixels, visibility), the moving and
//! segment filters, and drawing flow over images.

mod detector;
mod draw;
mod filters;
mod grid;
mod metrics;
mod tensor;

pub use detector::{BBox, Detector, SegmentationDetector};
pub use draw::{draw_keypoints, draw_tracks, point_tracks, time_colour};
pub use filters::{moving_mask, sample_points, segment_mask, FilterConfig, SegmentRule};
pub use grid::grid_in_box;
pub use metrics::{apply_displacement, centroid, delta_flow, delta_flow_points, flow_errors, mean_displacement, positions, zero_motion, FlowErrors};
pub use tensor::{resample_indices, Flow, TrackPoint};
