//! PNG output: camera frames, the top-down world picture with the path, and map figures a
//! person can read (`figure.rs`: colour bar with units, scale bar, legend, robot and planned
//! path; `text.rs`: the font their labels are written in).

use anyhow::{Context, Result};
use std::path::Path;

pub mod animation;
pub mod figure;
pub mod overlay;
pub mod text;

/// Writes an 8-bit greyscale PNG atomically (class-id images).
pub fn write_grey_png(path: &Path, width: usize, height: usize, grey: &[u8]) -> Result<()> {
    write_png(path, width, height, png::ColorType::Grayscale, grey)
}

/// Writes an 8-bit RGB PNG atomically.
pub fn write_rgb_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    write_png(path, width, height, png::ColorType::Rgb, rgb)
}

fn write_png(path: &Path, width: usize, height: usize, colour: png::ColorType, bytes: &[u8]) -> Result<()> {
    let mut file = salon_io::atomic::AtomicFile::create(path)?;
    {
        let mut encoder = png::Encoder::new(&mut file, width as u32, height as u32);
        encoder.set_color(colour);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().with_context(|| format!("cannot write {}", path.display()))?;
        writer.write_image_data(bytes).with_context(|| format!("cannot write {}", path.display()))?;
        writer.finish().with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(file.commit()?)
}

/// An RGB canvas with y pointing up in world terms (row 0 is the top of the picture).
#[derive(Clone)]
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize) -> Canvas {
        Canvas { width, height, rgb: vec![0; width * height * 3] }
    }
    pub fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }
    /// A filled disc of radius `r` pixels.
    pub fn dot(&mut self, x: f64, y: f64, r: f64, c: [u8; 3]) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    self.set(x.round() as i64 + dx, y.round() as i64 + dy, c);
                }
            }
        }
    }
    /// A filled rectangle, `w` × `h` pixels from its top-left corner.
    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }
    /// A straight line `width` pixels thick from (`x0`, `y0`) to (`x1`, `y1`).
    pub fn line(&mut self, [x0, y0]: [f64; 2], [x1, y1]: [f64; 2], width: f64, c: [u8; 3]) {
        let steps = ((x1 - x0).hypot(y1 - y0) * 2.0).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            self.dot(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, width / 2.0, c);
        }
    }
    /// A circle outline of radius `r` pixels.
    pub fn ring(&mut self, x: f64, y: f64, r: f64, c: [u8; 3]) {
        let steps = (r * 8.0).ceil() as usize;
        for k in 0..steps {
            let a = std::f64::consts::TAU * k as f64 / steps as f64;
            self.set((x + r * a.cos()).round() as i64, (y + r * a.sin()).round() as i64, c);
        }
    }
    pub fn save(&self, path: &Path) -> Result<()> {
        write_rgb_png(path, self.width, self.height, &self.rgb)
    }
}

/// Colour ramps of the map pictures: cost from dark blue (smooth) to yellow (rough), speed
/// from red (slow) to green (fast).
pub const COST_COLD: [f64; 3] = [0.05, 0.05, 0.2];
pub const COST_HOT: [f64; 3] = [1.0, 0.9, 0.1];
pub const SPEED_SLOW: [f64; 3] = [0.8, 0.1, 0.1];
pub const SPEED_FAST: [f64; 3] = [0.1, 0.8, 0.2];

/// A value on a ramp from `cold` (0) to `hot` (1).
pub fn colour(t: f64, cold: [f64; 3], hot: [f64; 3]) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    std::array::from_fn(|k| (255.0 * (cold[k] + (hot[k] - cold[k]) * t)) as u8)
}
