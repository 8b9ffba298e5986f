//! `genflow track` on any video: what it reads (a folder of PNG frames or a
//! GIF, query points as a `frame,x,y` CSV), the tracking at the tracker's
//! training size, and what it writes (a CSV of tracks or a GIF with them drawn).

use anyhow::{bail, Context, Result};
use image::{Rgb, RgbImage};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::eval::with_stride;
use super::{track_offline, track_online, Query, TrackPoint, TrackerRun};
use crate::nn::ComputeDevice;

/// A video as RGB frames of one size: a folder of PNG frames (sorted by
/// name) or an animated GIF.
pub fn read_video(path: &Path) -> Result<(Vec<Vec<u8>>, usize, usize)> {
    let images: Vec<RgbImage> = if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        files.iter().map(|f| image::open(f).map(|i| i.to_rgb8()).with_context(|| format!("cannot read frame {}", f.display()))).collect::<Result<_>>()?
    } else {
        use image::AnimationDecoder;
        let file = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(file)).with_context(|| format!("{}: not a GIF (give a GIF or a folder of PNG frames)", path.display()))?;
        decoder
            .into_frames()
            .map(|f| f.map(|f| image::DynamicImage::ImageRgba8(f.into_buffer()).to_rgb8()))
            .collect::<std::result::Result<_, _>>()
            .with_context(|| format!("{}: cannot decode its frames", path.display()))?
    };
    let Some(first) = images.first() else { bail!("{}: no frames (PNG files in a folder, or a GIF)", path.display()) };
    let (w, h) = first.dimensions();
    if let Some((k, _)) = images.iter().enumerate().find(|(_, i)| i.dimensions() != (w, h)) {
        bail!("{}: frame {k} is {:?}, frame 0 is {w}x{h}; every frame must have one size", path.display(), images[k].dimensions());
    }
    Ok((images.into_iter().map(|i| i.into_raw()).collect(), w as usize, h as usize))
}

/// Queries from a CSV of `frame,x,y` rows (a header line is allowed).
pub fn read_queries(path: &Path, frames: usize, w: usize, h: usize) -> Result<Vec<Query>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read queries {}", path.display()))?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (n == 0 && line.chars().next().is_some_and(|c| c.is_alphabetic())) {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = || anyhow::anyhow!("{} line {}: expected `frame,x,y` (a frame index and pixel coordinates), got '{line}'", path.display(), n + 1);
        if f.len() != 3 {
            return Err(bad());
        }
        let frame: usize = f[0].parse().map_err(|_| bad())?;
        let (x, y): (f32, f32) = (f[1].parse().map_err(|_| bad())?, f[2].parse().map_err(|_| bad())?);
        if frame >= frames {
            bail!("{} line {}: frame {frame}, but the video has {frames} frames", path.display(), n + 1);
        }
        if !(x >= 0.0 && y >= 0.0 && x < w as f32 && y < h as f32) {
            bail!("{} line {}: ({x}, {y}) is outside the {w}x{h} frames", path.display(), n + 1);
        }
        out.push(Query { frame, xy: [x, y] });
    }
    if out.is_empty() {
        bail!("{}: no queries (rows of frame,x,y)", path.display());
    }
    Ok(out)
}

/// The video with each track's last few positions drawn (a hollow dot
/// where the tracker calls the point hidden).
pub fn write_tracks_gif(out: &Path, frames: &[Vec<u8>], w: usize, h: usize, tracks: &[Vec<TrackPoint>], queries: &[Query]) -> Result<()> {
    use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};
    let r = ((w.max(h) as f32 / 128.0).round() as i32).max(1);
    let n = queries.len().max(1);
    let colour = |i: usize| crate::flow::time_colour(i as f32 / n as f32);
    let mut out_frames = Vec::with_capacity(frames.len());
    for (t, f) in frames.iter().enumerate() {
        let mut img = RgbImage::from_raw(w as u32, h as u32, f.clone()).expect("a frame of its own size");
        for (i, q) in queries.iter().enumerate() {
            if t < q.frame {
                continue;
            }
            for k in t.saturating_sub(4).max(q.frame)..t {
                let (a, b) = (tracks[k][i], tracks[k + 1][i]);
                draw_line_segment_mut(&mut img, (a.u, a.v), (b.u, b.v), colour(i));
            }
            let p = tracks[t][i];
            if p.visible {
                draw_filled_circle_mut(&mut img, (p.u as i32, p.v as i32), r, colour(i));
            } else {
                draw_hollow_circle_mut(&mut img, (p.u as i32, p.v as i32), r + 1, Rgb([255, 255, 255]));
            }
        }
        out_frames.push(img.into_raw());
    }
    crate::io::write_gif(out, &out_frames, w, h, 10.0)
}


/// What `track` did.
#[derive(Clone, Debug, Serialize)]
pub struct TrackSummary {
    pub out: String,
    pub frames: usize,
    pub points: usize,
    pub online: bool,
    pub frames_per_s: f64,
}

/// Tracks queries through any video; writes a CSV (point, frame, x, y,
/// visible), or a GIF with the tracks drawn when `out` ends in .gif.
/// Frames are scaled so that their longer side is the tracker's training
/// size, and positions scaled back.
pub fn track_video(checkpoint: &Path, video: &Path, queries: &Path, out: &Path, online: bool, stride: Option<usize>, device: ComputeDevice) -> Result<TrackSummary> {
    let run = TrackerRun::open(checkpoint)?;
    let dev = crate::nn::device(device, 0)?;
    let net = run.load(&dev)?;
    let (frames, w, h) = read_video(video)?;
    let qs = read_queries(queries, frames.len(), w, h)?;
    let scale = run.state.size as f32 / w.max(h) as f32;
    let (sw, sh) = (((w as f32 * scale).round() as usize).max(8), ((h as f32 * scale).round() as usize).max(8));
    let scaled: Vec<Vec<u8>> = if (sw, sh) == (w, h) {
        frames.clone()
    } else {
        frames
            .iter()
            .map(|f| {
                let img = RgbImage::from_raw(w as u32, h as u32, f.clone()).expect("a frame of its own size");
                image::imageops::resize(&img, sw as u32, sh as u32, image::imageops::FilterType::Triangle).into_raw()
            })
            .collect()
    };
    let (kx, ky) = (sw as f32 / w as f32, sh as f32 / h as f32);
    let sq: Vec<Query> = qs.iter().map(|q| Query { frame: q.frame, xy: [q.xy[0] * kx, q.xy[1] * ky] }).collect();
    let m = &with_stride(&run, stride)?;
    let t0 = Instant::now();
    let refs: Vec<&[u8]> = scaled.iter().map(|f| f.as_slice()).collect();
    let tracks = if online {
        track_online(&net, m.window, m.stride, &refs, sh, sw, sq, &dev)
    } else {
        track_offline(&net, m.window, m.stride, &refs, sh, sw, sq, &dev)
    };
    let seconds = t0.elapsed().as_secs_f64();
    let tracks: Vec<Vec<TrackPoint>> = tracks.into_iter().map(|f| f.into_iter().map(|p| TrackPoint { u: p.u / kx, v: p.v / ky, ..p }).collect()).collect();
    if out.extension().is_some_and(|x| x.eq_ignore_ascii_case("gif")) {
        write_tracks_gif(out, &frames, w, h, &tracks, &qs)?;
    } else {
        let mut text = String::from("point,frame,x,y,visible\n");
        for i in 0..qs.len() {
            for (t, f) in tracks.iter().enumerate() {
                let p = f[i];
                text.push_str(&format!("{i},{t},{:.3},{:.3},{}\n", p.u, p.v, p.visible as u8));
            }
        }
        crate::io::write_atomic(out, text.as_bytes())?;
    }
    Ok(TrackSummary { out: out.display().to_string(), frames: frames.len(), points: qs.len(), online, frames_per_s: frames.len() as f64 / seconds.max(1e-9) })
}
