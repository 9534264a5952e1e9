//! Image files in: PNG bytes or files to the shared [`RgbImage`].

use crate::error::{message_error, IoError, Result};
use salon_core::image::RgbImage;

/// Decodes a PNG (RGB, RGBA, grey, grey + alpha; 8 or 16 bits; palettes expanded) to RGB.
/// `what` names the source in errors (a file, a topic).
pub fn decode_png(bytes: &[u8], what: &str) -> Result<RgbImage> {
    let err = |reason: String| message_error(what, reason);
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| err(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    if w == 0 || h == 0 {
        return Err(err("zero-size image".into()));
    }
    let data = &buf[..info.buffer_size()];
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Indexed => return Err(err("palette image was not expanded".into())),
    };
    let mut rgb = Vec::with_capacity(w * h * 3);
    for px in data.chunks_exact(channels) {
        match channels {
            1 | 2 => rgb.extend_from_slice(&[px[0], px[0], px[0]]),
            _ => rgb.extend_from_slice(&px[..3]),
        }
    }
    Ok(RgbImage::new(w, h, rgb)?)
}

/// Reads a PNG file.
pub fn read_png(path: &std::path::Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|source| IoError::File { path: path.display().to_string(), source })?;
    decode_png(&bytes, &path.display().to_string())
}
