//! Image files in: PNG and JPEG bytes, or PNG files, to the shared [`RgbImage`].

use crate::error::{message_error, IoError, Result};
use salon_core::image::RgbImage;

/// Decodes a PNG (RGB, RGBA, grey, grey + alpha; 8 or 16 bits; palettes expanded) to RGB.
/// `what` names the source in errors (a file, a topic).
pub fn decode_png(bytes: &[u8], what: &str) -> Result<RgbImage> {
    decode_png_within(bytes, what, MAX_IMAGE_PIXELS)
}

/// [`decode_png`], refusing images of more than `max_pixels`.
pub fn decode_png_within(bytes: &[u8], what: &str, max_pixels: usize) -> Result<RgbImage> {
    let err = |reason: String| message_error(what, reason);
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
    check_size(reader.info().width as usize, reader.info().height as usize, what, max_pixels)?;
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

/// Decodes a baseline or progressive JPEG (RGB or grey) to RGB.
pub fn decode_jpeg(bytes: &[u8], what: &str) -> Result<RgbImage> {
    decode_jpeg_within(bytes, what, MAX_IMAGE_PIXELS)
}

/// [`decode_jpeg`], refusing images of more than `max_pixels`.
pub fn decode_jpeg_within(bytes: &[u8], what: &str, max_pixels: usize) -> Result<RgbImage> {
    let mut decoder = jpeg_decoder::Decoder::new(bytes);
    decoder.read_info().map_err(|e| message_error(what, format!("JPEG: {e}")))?;
    let header = decoder.info().ok_or_else(|| message_error(what, "JPEG without a header"))?;
    check_size(header.width as usize, header.height as usize, what, max_pixels)?;
    let pixels = decoder.decode().map_err(|e| message_error(what, format!("JPEG: {e}")))?;
    let info = decoder.info().ok_or_else(|| message_error(what, "JPEG without a header"))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let rgb = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
        other => return Err(message_error(what, format!("JPEG pixel format {other:?} is not supported"))),
    };
    RgbImage::new(w, h, rgb).map_err(|e| message_error(what, e.to_string()))
}

/// The largest image decoded, in pixels (8192 × 8192): a header cannot make us allocate more.
pub const MAX_IMAGE_PIXELS: usize = 1 << 26;

/// Refuses an image header larger than `max_pixels` before anything is allocated.
fn check_size(width: usize, height: usize, what: &str, max_pixels: usize) -> Result<()> {
    if width.saturating_mul(height) > max_pixels {
        return Err(message_error(
            what,
            format!("{width} × {height} pixels is more than the limit of {max_pixels} pixels"),
        ));
    }
    Ok(())
}

/// Reads a PNG file.
pub fn read_png(path: &std::path::Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|source| IoError::File { path: path.display().to_string(), source })?;
    decode_png(&bytes, &path.display().to_string())
}
