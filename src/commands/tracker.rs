//! `train-tracker`, `track`, `eval tracker` and `bench tracker`.

use anyhow::{bail, Context, Result};
use image::{Rgb, RgbImage};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::emit;
use crate::nn::ComputeDevice;
use crate::tracker::eval::with_stride;
use crate::tracker::metrics::TapVidMetrics;
use crate::tracker::model::TrackerNet;
use crate::tracker::{track_offline, track_online, Query, TrackPoint, TrackerConfig, TrackerRun};

#[derive(Serialize)]
struct TrainSummary {
    out: String,
    steps: usize,
    final_loss: Option<f64>,
    val_epe_px: Option<f64>,
    val_visibility_pct: Option<f64>,
    steps_per_s: Option<f64>,
    train_seconds: f64,
}

pub fn train_tracker(cfg: &TrackerConfig, dataset: &Path, out: &Path, device: ComputeDevice, seed: u64, json: bool) -> Result<()> {
    let rows = crate::tracker::train(cfg, dataset, out, device, seed, super::report_for(json))?;
    let state = TrackerRun::open(out)?.state;
    let last = rows.last();
    let s = TrainSummary {
        out: out.display().to_string(),
        steps: state.step,
        final_loss: last.map(|r| r.loss),
        val_epe_px: last.and_then(|r| r.val_epe),
        val_visibility_pct: last.and_then(|r| r.val_vis),
        steps_per_s: last.map(|r| r.steps_per_s),
        train_seconds: state.seconds,
    };
    emit(&s, json, |s| {
        format!(
            "trained a tracker into {} (tracker.safetensors, metrics.csv, loss.png): {} steps in {:.0} s ({} steps/s), loss {}, held-out end-point error {} px, visibility {} %",
            s.out,
            s.steps,
            s.train_seconds,
            s.steps_per_s.map_or("-".into(), |v| format!("{v:.2}")),
            s.final_loss.map_or("-".into(), |v| format!("{v:.4}")),
            s.val_epe_px.map_or("-".into(), |v| format!("{v:.2}")),
            s.val_visibility_pct.map_or("-".into(), |v| format!("{v:.1}")),
        )
    })
}

/// `eval tracker`: the library's evaluation, printed.
pub fn eval_tracker(checkpoint: &Path, dataset: &Path, frame_step: usize, online: bool, stride: Option<usize>, device: ComputeDevice, json: bool) -> Result<()> {
    let s = crate::tracker::eval::evaluate(checkpoint, dataset, frame_step, online, stride, device, super::report_for(json))?;
    emit(&s, json, |s| {
        let row = |name: &str, m: &TapVidMetrics| format!("  {name:<12} delta_avg {:>5.1}  OA {:>5.1}  AJ {:>5.1}  (delta at 1/2/4/8/16 px@256: {})", m.delta_avg, m.occlusion_accuracy, m.average_jaccard, m.delta.iter().map(|d| format!("{d:.0}")).collect::<Vec<_>>().join("/"));
        format!(
            "tracker {} on {} ({} episodes: {}, {} points, every {} frame(s), {}, window stride {}; {:.1} frames/s; {}):\n{}\n{}",
            s.checkpoint,
            s.dataset,
            s.episodes,
            s.episodes_used,
            s.points,
            s.frame_step,
            if s.online { "online" } else { "offline" },
            s.stride,
            s.frames_per_s,
            s.gif,
            row("learned", &s.learned),
            row("zero motion", &s.zero_motion)
        )
    })
}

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

#[derive(Serialize)]
struct TrackSummary {
    out: String,
    frames: usize,
    points: usize,
    online: bool,
    frames_per_s: f64,
}

/// Tracks queries through any video; writes a CSV (point, frame, x, y,
/// visible), or a GIF with the tracks drawn when `out` ends in .gif.
/// Frames are scaled so that their longer side is the tracker's training
/// size, and positions scaled back.
pub fn track(checkpoint: &Path, video: &Path, queries: &Path, out: &Path, online: bool, stride: Option<usize>, device: ComputeDevice, json: bool) -> Result<()> {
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
    let s = TrackSummary { out: out.display().to_string(), frames: frames.len(), points: qs.len(), online, frames_per_s: frames.len() as f64 / seconds.max(1e-9) };
    emit(&s, json, |s| format!("tracked {} points through {} frames ({}, {:.1} frames/s) into {}", s.points, s.frames, if s.online { "online" } else { "offline" }, s.frames_per_s, s.out))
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

#[derive(Serialize)]
struct BenchRow {
    size: usize,
    mode: &'static str,
    points: usize,
    frames_per_s: f64,
}

/// Frames/s offline, online (the model's stride) and online with a window
/// at every frame (what RL runs), at 128 and 256 px for 128 points. The
/// weights do not change the cost, so an untrained net of the config's
/// size runs on a synthetic video (a textured square moving across noise).
pub fn bench(cfg: &TrackerConfig, frames: usize, json: bool) -> Result<()> {
    let dev = crate::nn::device(ComputeDevice::Flex, 0)?;
    let net = TrackerNet::new(&cfg.model, &dev);
    let m = &cfg.model;
    let mut rows = Vec::new();
    for size in [128usize, 256] {
        let video = synthetic_video(size, frames);
        let refs: Vec<&[u8]> = video.iter().map(|f| f.as_slice()).collect();
        let queries: Vec<Query> = (0..128).map(|i| Query { frame: 0, xy: [(8 + (i % 16) * (size - 16) / 16) as f32, (8 + (i / 16) * (size - 16) / 8) as f32] }).collect();
        let t0 = Instant::now();
        let _ = track_offline(&net, m.window, m.stride, &refs, size, size, queries.clone(), &dev);
        rows.push(BenchRow { size, mode: "offline", points: 128, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
        for (mode, stride) in [("online", m.stride), ("online, stride 1", 1)] {
            let t0 = Instant::now();
            let _ = track_online(&net, m.window, stride, &refs, size, size, queries.clone(), &dev);
            rows.push(BenchRow { size, mode, points: 128, frames_per_s: frames as f64 / t0.elapsed().as_secs_f64() });
        }
    }
    emit(&rows, json, |rows| {
        let lines: Vec<String> = rows.iter().map(|r| format!("  {:>4} px  {:<17} {} points  {:>7.1} frames/s", r.size, r.mode, r.points, r.frames_per_s)).collect();
        format!("tracker (window {}, stride {}, {} iterations), {frames} frames:\n{}", m.window, m.stride, m.iterations, lines.join("\n"))
    })
}

fn synthetic_video(size: usize, frames: usize) -> Vec<Vec<u8>> {
    (0..frames)
        .map(|t| {
            let mut f = vec![0u8; size * size * 3];
            for y in 0..size {
                for x in 0..size {
                    let inside = (x as isize - (size / 4 + t) as isize).unsigned_abs() < size / 8 && (y as isize - (size / 2) as isize).unsigned_abs() < size / 8;
                    let v = if inside { ((x * 7 + y * 13) % 64 + 160) as u8 } else { ((x * 31 + y * 17) % 97) as u8 };
                    f[(y * size + x) * 3..(y * size + x) * 3 + 3].copy_from_slice(&[v, v / 2, 255 - v]);
                }
            }
            f
        })
        .collect()
}
