//! Drawing keypoint tracks over images, coloured by time.

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};

/// A colour for time `t` in [0, 1]: blue at the start through green and
/// yellow to red at the end.
pub fn time_colour(t: f32) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    // Hue from 240 (blue) down to 0 (red), full saturation and value.
    let h = (1.0 - t) * 240.0 / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        _ => (x, 0.0, 1.0),
    };
    Rgb([(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8])
}

/// Draws each track (a sequence of (u, v) over time) as a polyline
/// coloured by time, with a dot where it ends.
pub fn draw_tracks(image: &mut RgbImage, tracks: &[Vec<(f32, f32)>], dot_radius: i32) {
    for track in tracks {
        let n = track.len().max(2) - 1;
        for (k, pair) in track.windows(2).enumerate() {
            draw_line_segment_mut(image, pair[0], pair[1], time_colour(k as f32 / n as f32));
        }
        if let Some(&(u, v)) = track.last() {
            draw_filled_circle_mut(image, (u as i32, v as i32), dot_radius, time_colour(1.0));
        }
    }
}

/// Draws keypoints at one instant: yellow where visible, blue where hidden.
pub fn draw_keypoints(image: &mut RgbImage, points: impl IntoIterator<Item = (f32, f32, bool)>, dot_radius: i32) {
    for (u, v, visible) in points {
        let colour = if visible { Rgb([255, 230, 0]) } else { Rgb([60, 120, 255]) };
        draw_filled_circle_mut(image, (u as i32, v as i32), dot_radius, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_run_from_blue_to_red() {
        assert_eq!(time_colour(0.0), Rgb([0, 0, 255]));
        assert_eq!(time_colour(1.0), Rgb([255, 0, 0]));
    }

    #[test]
    fn tracks_are_drawn_where_they_go() {
        let mut img = RgbImage::new(20, 20);
        draw_tracks(&mut img, &[vec![(2.0, 2.0), (17.0, 2.0)]], 1);
        assert_ne!(img.get_pixel(9, 2), &Rgb([0, 0, 0]));
        assert_eq!(img.get_pixel(9, 12), &Rgb([0, 0, 0]));
    }
}

/// The (u, v) track of each of `points` over every frame of `flow`.
pub fn point_tracks(flow: &super::Flow, points: &[usize]) -> Vec<Vec<(f32, f32)>> {
    points.iter().map(|&p| (0..flow.t).map(|k| { let (u, v, _) = flow.at(k, p); (u, v) }).collect()).collect()
}
