//! `genflow render --dataset`: a stored episode drawn with its filtered
//! keypoints, as a PNG of the tracks or a GIF of the stored frames.

use anyhow::Result;
use serde::Serialize;
use std::path::Path;

use crate::io::write_gif;

/// What was drawn.
#[derive(Clone, Debug, Serialize)]
pub struct DrawnEpisode {
    pub dataset: String,
    pub episode: usize,
    pub points: usize,
    pub frames: usize,
    pub out: String,
}

/// Draws episode `index` of a dataset: a `.png` of the first frame with
/// the filtered tracks over it (coloured by time), or a `.gif` of the stored
/// frames with the filtered keypoints moving.
pub fn draw_episode(dir: &Path, index: usize, out: &Path) -> Result<DrawnEpisode> {
    let ds = super::Dataset::open(dir)?;
    let ep = ds.episode(index)?;
    let s = ep.size;
    let n = ep.points();
    let radius = (s as i32 / 128).max(1);
    let kind = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    let frames_written = match kind {
        "png" => {
            let mut img = image::RgbImage::from_raw(s as u32, s as u32, ep.first_frame.clone()).expect("first frame is S x S x 3");
            let tracks: Vec<Vec<(f32, f32)>> = ep.filtered_indices.iter().map(|&p| (0..ep.flow.t).map(|k| { let (u, v, _) = ep.flow.at(k, p as usize); (u, v) }).collect()).collect();
            crate::flow::draw_tracks(&mut img, &tracks, radius);
            let mut buf = std::io::Cursor::new(Vec::new());
            img.write_to(&mut buf, image::ImageFormat::Png)?;
            crate::io::write_atomic(out, buf.get_ref())?;
            1
        }
        "gif" => {
            let Some(tracks) = ep.tracks.as_ref() else { anyhow::bail!("{}: episode {index} has no full-rate tracks (collect.store_tracks)", dir.display()) };
            if ep.frames_index.is_empty() {
                anyhow::bail!("{}: episode {index} stores no frames (collect.frames_every = 0); draw a .png instead", dir.display());
            }
            let frames: Vec<Vec<u8>> = ep.frames_index.iter().enumerate().map(|(f, &step)| {
                let mut img = image::RgbImage::from_raw(s as u32, s as u32, ep.frames[f * s * s * 3..(f + 1) * s * s * 3].to_vec()).expect("frame is S x S x 3");
                let t = step as usize;
                let at = |p: i64| {
                    let o = (t * n + p as usize) * 3;
                    (tracks[o], tracks[o + 1], tracks[o + 2] > 0.5)
                };
                crate::flow::draw_keypoints(&mut img, ep.filtered_indices.iter().map(|&p| at(p)), radius);
                img.into_raw()
            }).collect();
            write_gif(out, &frames, s, s, 10.0)?;
            frames.len()
        }
        _ => anyhow::bail!("{}: expected a .png or .gif output", out.display()),
    };
    Ok(DrawnEpisode { dataset: dir.display().to_string(), episode: index, points: ep.filtered_indices.len(), frames: frames_written, out: out.display().to_string() })
}
