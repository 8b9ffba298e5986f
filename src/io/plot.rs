//! Line plots as PNG (no text: the numbers are in the CSV beside them).
//! Each series gets its own colour; the y range covers all of them.

use anyhow::Result;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use std::path::Path;

const COLOURS: [[u8; 3]; 6] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75]];

/// Plots (x, y) series, y on a log scale when `log_y` (values must be > 0).
pub fn line_plot_png(path: &Path, series: &[Vec<(f64, f64)>], log_y: bool) -> Result<()> {
    plot(path, series, log_y, None)
}

/// Plots (x, y) series on a fixed y range (rates in [0, 1], say), so that
/// plots of different runs compare by eye.
pub fn line_plot_png_fixed(path: &Path, series: &[Vec<(f64, f64)>], y_range: (f64, f64)) -> Result<()> {
    plot(path, series, false, Some(y_range))
}

fn plot(path: &Path, series: &[Vec<(f64, f64)>], log_y: bool, y_range: Option<(f64, f64)>) -> Result<()> {
    let (w, h, m) = (640u32, 400u32, 30i32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let f = |y: f64| if log_y { y.max(1e-12).log10() } else { y };
    let pts: Vec<(f64, f64)> = series.iter().flatten().filter(|p| p.1.is_finite()).map(|&(x, y)| (x, f(y))).collect();
    draw_hollow_rect_mut(&mut img, Rect::at(m, m).of_size(w - 2 * m as u32, h - 2 * m as u32), Rgb([80, 80, 80]));
    if pts.len() >= 2 {
        let (x0, x1) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
        let (y0, y1) = y_range.unwrap_or_else(|| pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1))));
        let sx = |x: f64| m as f32 + ((x - x0) / (x1 - x0).max(1e-12)) as f32 * (w as f32 - 2.0 * m as f32);
        let sy = |y: f64| h as f32 - m as f32 - ((f(y) - y0) / (y1 - y0).max(1e-12)) as f32 * (h as f32 - 2.0 * m as f32);
        for (i, s) in series.iter().enumerate() {
            let c = Rgb(COLOURS[i % COLOURS.len()]);
            for pair in s.windows(2) {
                if pair[0].1.is_finite() && pair[1].1.is_finite() {
                    draw_line_segment_mut(&mut img, (sx(pair[0].0), sy(pair[0].1)), (sx(pair[1].0), sy(pair[1].1)), c);
                }
            }
        }
    }
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)?;
    super::write_atomic(path, buf.get_ref())
}
