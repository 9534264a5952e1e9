//! RGB images and PNG decoding.

use crate::error::{invalid, Result, VisionError};

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl RgbImage {
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> Result<RgbImage> {
        if width == 0 || height == 0 {
            return Err(invalid("image", format!("zero-size image ({width} × {height})")));
        }
        if rgb.len() != width * height * 3 {
            return Err(invalid("image", format!("{} bytes for a {width} × {height} RGB image", rgb.len())));
        }
        Ok(RgbImage { width, height, rgb })
    }

    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// Decodes a PNG (RGB, RGBA, grey, grey + alpha; 8 or 16 bits; palettes expanded) to RGB.
pub fn decode_png(bytes: &[u8], what: &str) -> Result<RgbImage> {
    let err = |reason: String| VisionError::Image { what: what.to_string(), reason };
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
    RgbImage::new(w, h, rgb)
}

pub fn read_png(path: &std::path::Path) -> Result<RgbImage> {
    let what = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| VisionError::Image { what: what.clone(), reason: e.to_string() })?;
    decode_png(&bytes, &what)
}
