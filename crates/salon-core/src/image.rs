//! The one image type every crate shares: 8-bit RGB, row-major. The simulator renders
//! into it, recordings decode into it (salon-io), backbones read it (salon-vision).

use crate::error::{CoreError, Result};

/// An 8-bit RGB image, row-major: pixel (x, y) is `rgb[3 (y · width + x) ..][..3]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl RgbImage {
    /// An image of `width × height` pixels; refuses a zero size or a buffer of the wrong length.
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> Result<RgbImage> {
        if width == 0 || height == 0 {
            return Err(CoreError::config("image", format!("zero-size image ({width} × {height})")));
        }
        if rgb.len() != width * height * 3 {
            return Err(CoreError::config("image", format!("{} bytes for a {width} × {height} RGB image", rgb.len())));
        }
        Ok(RgbImage { width, height, rgb })
    }

    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_buffer_must_match_the_size() {
        let image = RgbImage::new(2, 1, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(image.pixel(1, 0), [4, 5, 6]);
        assert!(RgbImage::new(2, 2, vec![0; 6]).unwrap_err().to_string().contains("6 bytes for a 2 × 2"));
        assert!(RgbImage::new(0, 2, vec![]).is_err());
    }
}
