//! PNG output of frames and representations, written atomically.
//!
//! Polarity images are white where nothing happened, red for ON and blue for OFF, the
//! colour's strength growing with the event count (saturating at the 99th percentile of
//! non-zero counts); reconstructions and other signed maps are gray, zero mapped to mid
//! gray and ±(99th percentile of |value|) to black and white.

use crate::atomic::write_file;
use crate::error::{Error, Result};
use image::ImageEncoder;
use ndarray::{Array2, ArrayView2, ArrayView3};
use std::path::Path;

fn encode(path: &Path, w: u32, h: u32, data: &[u8], color: image::ExtendedColorType) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, w, h, color)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    write_file(path, |f| std::io::Write::write_all(f, &bytes))
}

/// Saves an 8-bit RGB image (`data` row-major, 3 bytes a pixel).
pub fn save_rgb(path: &Path, width: u32, height: u32, data: &[u8]) -> Result<()> {
    if data.len() != width as usize * height as usize * 3 {
        return Err(Error::InvalidArgument(format!(
            "RGB image of {width} x {height} needs {} bytes, got {}",
            width as usize * height as usize * 3,
            data.len()
        )));
    }
    encode(path, width, height, data, image::ExtendedColorType::Rgb8)
}

/// Saves an 8-bit gray image of shape (height, width).
pub fn save_gray8(path: &Path, img: &Array2<u8>) -> Result<()> {
    let (h, w) = img.dim();
    let data: Vec<u8> = img.iter().copied().collect();
    encode(
        path,
        w as u32,
        h as u32,
        &data,
        image::ExtendedColorType::L8,
    )
}

/// The `q` quantile (0..=1) of the values `v` (copied and partially sorted).
fn quantile(mut v: Vec<f32>, q: f32) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f32 * q).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    *x
}

/// Saves a signed map (e.g. a high-pass reconstruction) as gray: 0 is mid gray.
pub fn save_signed_gray(path: &Path, img: ArrayView2<'_, f32>) -> Result<()> {
    let (h, w) = img.dim();
    let mags: Vec<f32> = img
        .iter()
        .filter(|v| v.is_finite() && **v != 0.0)
        .map(|v| v.abs())
        .collect();
    let s = quantile(mags, 0.99).max(f32::MIN_POSITIVE);
    let data: Vec<u8> = img
        .iter()
        .map(|&v| {
            let v = if v.is_finite() { v } else { 0.0 };
            (127.5 + 127.5 * (v / s).clamp(-1.0, 1.0)).round() as u8
        })
        .collect();
    encode(
        path,
        w as u32,
        h as u32,
        &data,
        image::ExtendedColorType::L8,
    )
}

/// Saves a non-negative map (counts, a virtual frame) as gray: 0 is black.
pub fn save_magnitude_gray(path: &Path, img: ArrayView2<'_, f32>) -> Result<()> {
    let (h, w) = img.dim();
    let vals: Vec<f32> = img
        .iter()
        .filter(|v| v.is_finite() && **v > 0.0)
        .copied()
        .collect();
    let s = quantile(vals, 0.99).max(f32::MIN_POSITIVE);
    let data: Vec<u8> = img
        .iter()
        .map(|&v| (255.0 * (v / s).clamp(0.0, 1.0)).round() as u8)
        .collect();
    encode(
        path,
        w as u32,
        h as u32,
        &data,
        image::ExtendedColorType::L8,
    )
}

/// Saves a two-channel polarity image `[2, H, W]` (channel 0 ON, 1 OFF) in red and blue.
pub fn save_polarity(path: &Path, img: ArrayView3<'_, f32>) -> Result<()> {
    let (c, h, w) = img.dim();
    if c != 2 {
        return Err(Error::InvalidArgument(format!(
            "polarity image must have 2 channels, got shape [{c}, {h}, {w}]"
        )));
    }
    let vals: Vec<f32> = img.iter().filter(|v| **v > 0.0).copied().collect();
    let s = quantile(vals, 0.99).max(f32::MIN_POSITIVE);
    let mut data = Vec::with_capacity(h * w * 3);
    for y in 0..h {
        for x in 0..w {
            let on = (img[[0, y, x]] / s).clamp(0.0, 1.0);
            let off = (img[[1, y, x]] / s).clamp(0.0, 1.0);
            // Start from white, remove the colours that the events do not carry.
            let r = 255.0 * (1.0 - off);
            let g = 255.0 * (1.0 - on.max(off));
            let b = 255.0 * (1.0 - on);
            data.extend_from_slice(&[r.round() as u8, g.round() as u8, b.round() as u8]);
        }
    }
    encode(
        path,
        w as u32,
        h as u32,
        &data,
        image::ExtendedColorType::Rgb8,
    )
}
