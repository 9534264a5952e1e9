//! PNG output: camera frames and the top-down world picture with the path.

use anyhow::{Context, Result};
use std::path::Path;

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

/// A map layer as a picture (north up), unknown cells grey, OOD cells magenta.
pub fn map_picture(maps: &salon_core::Maps, values: &[f32], max: f64, cold: [f64; 3], hot: [f64; 3]) -> Canvas {
    let [nx, ny] = maps.size;
    let scale = (400 / nx.max(ny)).max(1);
    let mut canvas = Canvas::new(nx * scale, ny * scale);
    for j in 0..ny {
        for i in 0..nx {
            let idx = j * nx + i;
            let c = if !maps.known[idx] {
                [90, 90, 90]
            } else if maps.ood[idx] {
                [255, 0, 255]
            } else {
                colour(values[idx] as f64 / max, cold, hot)
            };
            for dy in 0..scale {
                for dx in 0..scale {
                    canvas.set((i * scale + dx) as i64, ((ny - 1 - j) * scale + dy) as i64, c);
                }
            }
        }
    }
    canvas
}
