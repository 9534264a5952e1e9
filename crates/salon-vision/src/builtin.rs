//! The built-in backbone: colour (CIE Lab) and texture statistics at several scales,
//! which needs no weights and runs on any machine.

use crate::backbone::Backbone;
use crate::error::{invalid, Result};
use crate::features::FeatureImage;
use rayon::prelude::*;
use salon_core::image::RgbImage;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BuiltinConfig {
    /// Input pixels per feature pixel.
    pub stride: usize,
    /// Box-filter radii (input pixels) of the local statistics, finest first.
    pub scales_px: Vec<usize>,
}

impl Default for BuiltinConfig {
    fn default() -> Self {
        BuiltinConfig { stride: 4, scales_px: vec![2, 4, 8] }
    }
}

/// Colour and texture features: per scale r, the local mean of L, a, b, the
/// local standard deviation of L, a, b, and the mean absolute horizontal and
/// vertical gradients of L; plus the pixel's own Lab (the finest colour).
/// 8 channels per scale + 3: 27 with the default three scales.
#[derive(Debug, Clone)]
pub struct BuiltinBackbone {
    config: BuiltinConfig,
}

impl BuiltinBackbone {
    pub fn new(config: BuiltinConfig) -> Result<BuiltinBackbone> {
        if config.stride == 0 || config.stride > 64 {
            return Err(invalid("backbone.stride", "must lie in 1..=64"));
        }
        if config.scales_px.is_empty() || config.scales_px.iter().any(|&r| r == 0 || r > 256) {
            return Err(invalid("backbone.scales_px", "need one or more radii in 1..=256"));
        }
        Ok(BuiltinBackbone { config })
    }
}

/// sRGB (0–255) to CIE Lab (D65), scaled so that each channel is roughly in [−1, 1].
fn lab(p: [u8; 3]) -> [f32; 3] {
    let lin = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    let (r, g, b) = (lin(p[0]), lin(p[1]), lin(p[2]));
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    let f = |t: f64| if t > 216.0 / 24389.0 { t.cbrt() } else { (24389.0 / 27.0 * t + 16.0) / 116.0 };
    let (fx, fy, fz) = (f(x), f(y), f(z));
    [((116.0 * fy - 16.0) / 100.0) as f32, (500.0 * (fx - fy) / 100.0) as f32, (200.0 * (fy - fz) / 100.0) as f32]
}

/// Summed-area table of a plane (one row and column of zeros in front).
fn integral(plane: &[f32], w: usize, h: usize) -> Vec<f64> {
    let mut s = vec![0.0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            row += plane[y * w + x] as f64;
            s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + row;
        }
    }
    s
}

/// Mean over the box of radius r around (x, y), clipped to the image.
fn box_mean(s: &[f64], w: usize, h: usize, x: usize, y: usize, r: usize) -> f64 {
    let (x0, y0) = (x.saturating_sub(r), y.saturating_sub(r));
    let (x1, y1) = ((x + r + 1).min(w), (y + r + 1).min(h));
    let sum = s[y1 * (w + 1) + x1] - s[y0 * (w + 1) + x1] - s[y1 * (w + 1) + x0] + s[y0 * (w + 1) + x0];
    sum / ((x1 - x0) * (y1 - y0)) as f64
}

impl Backbone for BuiltinBackbone {
    fn id(&self) -> String {
        format!("builtin-v1 stride={} scales_px={:?}", self.config.stride, self.config.scales_px)
    }

    fn channels(&self) -> usize {
        3 + 8 * self.config.scales_px.len()
    }

    fn features(&self, image: &RgbImage) -> Result<FeatureImage> {
        let (w, h) = (image.width, image.height);
        if w == 0 || h == 0 {
            return Err(invalid("image", "zero-size image"));
        }
        let stride = self.config.stride;
        let (fw, fh) = (w.div_ceil(stride), h.div_ceil(stride));
        // Planes: L, a, b, their squares, |∂L/∂x|, |∂L/∂y|.
        let n = w * h;
        let mut planes = vec![vec![0.0f32; n]; 8];
        for y in 0..h {
            for x in 0..w {
                let c = lab(image.pixel(x, y));
                let i = y * w + x;
                for k in 0..3 {
                    planes[k][i] = c[k];
                    planes[3 + k][i] = c[k] * c[k];
                }
            }
        }
        let l = planes[0].clone();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                planes[6][i] = if x + 1 < w { (l[i + 1] - l[i]).abs() } else { 0.0 };
                planes[7][i] = if y + 1 < h { (l[i + w] - l[i]).abs() } else { 0.0 };
            }
        }
        let tables: Vec<Vec<f64>> = planes.par_iter().map(|p| integral(p, w, h)).collect();
        let channels = self.channels();
        let mut data = vec![0.0f32; channels * fh * fw];
        let per_pixel: Vec<Vec<f32>> = (0..fw * fh)
            .into_par_iter()
            .map(|i| {
                let (fx, fy) = (i % fw, i / fw);
                // The centre of the feature pixel's block of input pixels.
                let (x, y) = ((fx * stride + stride / 2).min(w - 1), (fy * stride + stride / 2).min(h - 1));
                let mut v = Vec::with_capacity(channels);
                let own = box_mean(&tables[0], w, h, x, y, stride / 2);
                v.push(own as f32);
                v.push(box_mean(&tables[1], w, h, x, y, stride / 2) as f32);
                v.push(box_mean(&tables[2], w, h, x, y, stride / 2) as f32);
                for &r in &self.config.scales_px {
                    let means: Vec<f64> = (0..3).map(|k| box_mean(&tables[k], w, h, x, y, r)).collect();
                    for m in &means {
                        v.push(*m as f32);
                    }
                    for k in 0..3 {
                        let var = (box_mean(&tables[3 + k], w, h, x, y, r) - means[k] * means[k]).max(0.0);
                        v.push((4.0 * var.sqrt()) as f32);
                    }
                    v.push((8.0 * box_mean(&tables[6], w, h, x, y, r)) as f32);
                    v.push((8.0 * box_mean(&tables[7], w, h, x, y, r)) as f32);
                }
                v
            })
            .collect();
        for (i, v) in per_pixel.iter().enumerate() {
            for (c, &x) in v.iter().enumerate() {
                data[c * fh * fw + i] = x;
            }
        }
        Ok(FeatureImage { channels, height: fh, width: fw, stride: [stride as f64; 2], data })
    }
}
