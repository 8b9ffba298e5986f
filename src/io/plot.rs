//! Line plots as PNG, with a title, labelled axes with ticks and a legend
//! (plotters, drawing into a pixel buffer; text in DejaVu Sans, embedded,
//! so that a plot looks the same on every machine and needs no system
//! fonts). The numbers themselves are in the CSV beside each plot.

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

// Ten, so that a figure of up to ten runs gives each its own colour.
const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const SIZE: (u32, u32) = (720, 450);

/// One line of a plot: its legend entry and its (x, y) points.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: &str, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.to_string(), points }
    }
}

/// What a plot shows and how its y axis runs.
pub struct Plot<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    /// y on a log scale (values must be > 0; others are left out).
    pub log_y: bool,
    /// A fixed y range (rates in [0, 1], say), so that plots of different
    /// runs compare by eye; `None`: the range of the data.
    pub y_range: Option<(f64, f64)>,
}

/// Draws `series` as `plot` says into the PNG file `path`.
pub fn line_plot(path: &Path, plot: &Plot, series: &[Series]) -> Result<()> {
    grid_plot(path, 1, &[(plot, series)])
}

/// Draws each (plot, series) panel as `line_plot` would, `columns` to a
/// row, into one PNG file `path`.
pub fn grid_plot(path: &Path, columns: usize, panels: &[(&Plot, &[Series])]) -> Result<()> {
    static FONTS: Once = Once::new();
    FONTS.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let (w, h) = (SIZE.0 * columns as u32, SIZE.1 * rows as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("cannot draw {}: {e}", path.display()))?;
        for (area, (plot, series)) in root.split_evenly((rows, columns)).iter().zip(panels) {
            draw(area, plot, series).map_err(|e| anyhow!("cannot draw {}: {e}", path.display()))?;
        }
        root.present().map_err(|e| anyhow!("cannot draw {}: {e}", path.display()))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).expect("a buffer of the plot's size");
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    super::write_atomic(path, &png)
}

fn draw(root: &DrawingArea<BitMapBackend, plotters::coord::Shift>, plot: &Plot, series: &[Series]) -> Result<(), Box<dyn std::error::Error>> {
    // A log axis is drawn as log10(y) on a linear one, labelled with y
    // itself: plotters' own log axis labels only whole decades.
    let to_axis = |y: f64| if plot.log_y { y.log10() } else { y };
    let keep = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite() && (!plot.log_y || p.1 > 0.0);
    let lines: Vec<Vec<(f64, f64)>> = series.iter().map(|s| s.points.iter().filter(|p| keep(p)).map(|&(x, y)| (x, to_axis(y))).collect()).collect();
    let pts: Vec<(f64, f64)> = lines.iter().flatten().copied().collect();
    let (mut x0, mut x1) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (mut y0, mut y1) = match plot.y_range {
        Some((a, b)) => (to_axis(a), to_axis(b)),
        None => pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1))),
    };
    if pts.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        (x0, x1) = (x0 - 0.5, x0 + 0.5);
    }
    if y1 <= y0 {
        (y0, y1) = (y0 - 0.5, y0 + 0.5);
    }
    let pad = (y1 - y0) * 0.04;
    let mut chart = ChartBuilder::on(&root);
    chart.caption(plot.title, ("sans-serif", 20)).margin(12).x_label_area_size(40).y_label_area_size(70);
    let mut c = chart.build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    let y_text = |v: &f64| {
        let y = if plot.log_y { 10f64.powf(*v) } else { *v };
        if y != 0.0 && (y.abs() < 1e-3 || y.abs() >= 1e5) { format!("{y:.1e}") } else { format!("{}", (y * 1e3).round() / 1e3) }
    };
    let x_text = |v: &f64| if v.abs() >= 1e5 { format!("{v:.1e}") } else { format!("{}", (v * 100.0).round() / 100.0) };
    c.configure_mesh()
        .x_desc(plot.x_label)
        .y_desc(plot.y_label)
        .max_light_lines(1)
        .x_label_formatter(&x_text)
        .y_label_formatter(&y_text)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    for (i, (s, line)) in series.iter().zip(lines).enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        // A lone point draws no line: mark it.
        if line.len() == 1 {
            c.draw_series(line.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        }
        c.draw_series(LineSeries::new(line, colour.stroke_width(2)))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    if series.iter().any(|s| !s.name.is_empty()) {
        c.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(("sans-serif", 13)).position(SeriesLabelPosition::UpperRight).draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plot is drawn (labels and lines put ink on the page) and the same
    /// data gives the same bytes; empty and degenerate data still draw.
    #[test]
    fn plots_draw_with_text_and_repeat_byte_for_byte() {
        let dir = std::env::temp_dir().join(format!("genflow-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let plot = Plot { title: "loss", x_label: "step", y_label: "loss", log_y: true, y_range: None };
        let series = [Series::new("train", (1..50).map(|i| (i as f64, 1.0 / i as f64)).collect()), Series::new("held-out", vec![(10.0, 0.2), (40.0, 0.05)])];
        let (a, b) = (dir.join("a.png"), dir.join("b.png"));
        line_plot(&a, &plot, &series).unwrap();
        line_plot(&b, &plot, &series).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let img = image::open(&a).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), SIZE);
        let ink = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(ink > 2000, "only {ink} pixels drawn");
        // The legend's orange and the line's blue are both on the page.
        assert!(img.pixels().any(|p| p.0 == [255, 127, 14]) && img.pixels().any(|p| p.0 == [31, 119, 180]));
        let flat = Plot { log_y: false, y_range: Some((0.0, 1.0)), ..plot };
        line_plot(&dir.join("c.png"), &flat, &[Series::new("one point", vec![(3.0, 0.5)])]).unwrap();
        line_plot(&dir.join("d.png"), &flat, &[]).unwrap();
        // A grid of three panels, two to a row: two rows of two plots' size.
        let grid = dir.join("grid.png");
        grid_plot(&grid, 2, &[(&plot, &series[..]), (&flat, &series[1..]), (&flat, &[])]).unwrap();
        let g = image::open(&grid).unwrap().to_rgb8();
        assert_eq!(g.dimensions(), (2 * SIZE.0, 2 * SIZE.1));
        let ink_in = |x0: u32, y0: u32| (x0..x0 + SIZE.0).flat_map(|x| (y0..y0 + SIZE.1).map(move |y| (x, y))).filter(|&(x, y)| g.get_pixel(x, y).0 != [255, 255, 255]).count();
        assert!(ink_in(0, 0) > 2000 && ink_in(SIZE.0, 0) > 2000 && ink_in(0, SIZE.1) > 1000, "each panel drawn");
        assert_eq!(ink_in(SIZE.0, SIZE.1), 0, "the fourth place stays empty");
        std::fs::remove_dir_all(&dir).ok();
    }
}
