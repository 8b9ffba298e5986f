//! Animated GIFs from RGB frames.

use anyhow::{bail, Context, Result};
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame as GifFrame, RgbImage, RgbaImage};
use std::path::Path;

use super::AtomicFile;

/// Writes RGB frames (`width` x `height` x 3 bytes each) as a looping GIF
/// at `fps` frames per second, atomically.
pub fn write_gif(path: impl AsRef<Path>, frames: &[Vec<u8>], width: usize, height: usize, fps: f64) -> Result<()> {
    let path = path.as_ref();
    if frames.is_empty() {
        bail!("no frames to write to {}", path.display());
    }
    let mut out = AtomicFile::create(path)?;
    {
        let mut enc = GifEncoder::new_with_speed(out.file(), 10);
        enc.set_repeat(Repeat::Infinite)?;
        let delay = Delay::from_numer_denom_ms((1000.0 / fps).round() as u32, 1);
        for rgb in frames {
            let img = RgbImage::from_raw(width as u32, height as u32, rgb.clone())
                .context("frame size does not match width x height x 3")?;
            let rgba: RgbaImage = image::DynamicImage::ImageRgb8(img).to_rgba8();
            enc.encode_frame(GifFrame::from_parts(rgba, 0, 0, delay))
                .with_context(|| format!("cannot encode {}", path.display()))?;
        }
    }
    out.commit()
}
