//! The built-in backbone: colour (CIE Lab) and texture statistics at several scales,
//! which needs no weights and runs on any machine.
//!
//! The scales are windows of pixels (`scales_px`), or windows of metres on the ground
//! (`scales_m`): a pixel's window then shrinks with the distance of the ground it sees (from
//! the camera's height and pitch over flat ground), so that a terrain gives the same texture
//! statistics near and far. In pixel windows a terrain's features move with range as far as
//! two terrains lie apart (issue 33, `docs/drive.md`).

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
    /// Box-filter radii (input pixels) of the local statistics, finest first (when `scales_m`
    /// is empty).
    pub scales_px: Vec<usize>,
    /// Box-filter radii in metres on the ground, finest first; empty: `scales_px`. A pixel's
    /// radius is `f · r / depth` (at least one pixel), the depth that of flat ground under
    /// `ground`.
    pub scales_m: Vec<f64>,
    /// The mean absolute horizontal and vertical gradients of L per window. A gradient between
    /// neighbouring pixels spans more ground the farther it looks, so it grows with range
    /// whatever the window; off, a window holds colour means and spreads only.
    pub gradients: bool,
    /// How the camera sees the ground, for `scales_m`.
    pub ground: GroundView,
}

impl Default for BuiltinConfig {
    fn default() -> Self {
        BuiltinConfig {
            stride: 4,
            scales_px: vec![2, 4, 8],
            scales_m: vec![],
            gradients: true,
            ground: GroundView::default(),
        }
    }
}

/// The camera over flat ground: the depth of the ground each image row sees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundView {
    /// The camera's height above the ground (m).
    pub camera_height_m: f64,
    /// The optical axis's pitch below the horizontal (degrees).
    pub pitch_down_deg: f64,
    /// The horizontal field of view (degrees): the focal length in pixels with the image width.
    pub hfov_deg: f64,
    /// Rows at or above the horizon, and ground farther than this, count as this far (m).
    pub max_depth_m: f64,
}

impl Default for GroundView {
    /// The simulated ATV's camera (1.6 m over a base 0.6 m high, 12° down, 90° wide).
    fn default() -> Self {
        GroundView { camera_height_m: 2.2, pitch_down_deg: 12.0, hfov_deg: 90.0, max_depth_m: 40.0 }
    }
}

impl GroundView {
    /// The depth along the optical axis (m) of the flat ground seen by input row `y` of an image
    /// `width × height` (the principal point at its centre).
    pub fn depth_of_row(&self, y: usize, width: usize, height: usize) -> f64 {
        let f = self.focal_px(width);
        let below_axis = ((y as f64 - (height as f64 / 2.0 - 0.5)) / f).atan();
        let below_horizon = self.pitch_down_deg.to_radians() + below_axis;
        if below_horizon <= 0.0 {
            return self.max_depth_m;
        }
        let along_ray = self.camera_height_m / below_horizon.sin();
        (along_ray * below_axis.cos()).min(self.max_depth_m)
    }

    fn focal_px(&self, width: usize) -> f64 {
        (width as f64 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan()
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
        if config.scales_m.is_empty() {
            if config.scales_px.is_empty() || config.scales_px.iter().any(|&r| r == 0 || r > 256) {
                return Err(invalid("backbone.scales_px", "need one or more radii in 1..=256"));
            }
        } else {
            if config.scales_m.iter().any(|&r| !(r > 0.0 && r <= 10.0)) {
                return Err(invalid("backbone.scales_m", "need radii in (0, 10] m"));
            }
            let g = &config.ground;
            if !(g.camera_height_m > 0.0 && g.camera_height_m.is_finite()) {
                return Err(invalid("backbone.ground.camera_height_m", "must be positive"));
            }
            if !(g.pitch_down_deg > -90.0 && g.pitch_down_deg < 90.0) {
                return Err(invalid("backbone.ground.pitch_down_deg", "must lie in (-90, 90)"));
            }
            if !(g.hfov_deg > 1.0 && g.hfov_deg < 170.0) {
                return Err(invalid("backbone.ground.hfov_deg", "must lie in (1, 170)"));
            }
            if !(g.max_depth_m > 0.0 && g.max_depth_m.is_finite()) {
                return Err(invalid("backbone.ground.max_depth_m", "must be positive"));
            }
        }
        Ok(BuiltinBackbone { config })
    }
    fn scale_count(&self) -> usize {
        if self.config.scales_m.is_empty() {
            self.config.scales_px.len()
        } else {
            self.config.scales_m.len()
        }
    }

    /// The window radii (input pixels) of every image row, scale by scale.
    fn radii_by_row(&self, width: usize, height: usize) -> Vec<Vec<usize>> {
        let c = &self.config;
        if c.scales_m.is_empty() {
            return vec![c.scales_px.clone(); height];
        }
        let f = c.ground.focal_px(width);
        let largest = width.max(height) / 2;
        (0..height)
            .map(|y| {
                let depth = c.ground.depth_of_row(y, width, height);
                c.scales_m.iter().map(|&r| ((f * r / depth).round() as usize).clamp(1, largest.max(1))).collect()
            })
            .collect()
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
        let c = &self.config;
        if c.scales_m.is_empty() && c.gradients {
            return format!("builtin-v1 stride={} scales_px={:?}", c.stride, c.scales_px);
        }
        let scales = if c.scales_m.is_empty() {
            format!("scales_px={:?}", c.scales_px)
        } else {
            format!("scales_m={:?} ground={:?}", c.scales_m, c.ground)
        };
        format!("builtin-v2 stride={} {scales} gradients={}", c.stride, c.gradients)
    }

    fn channels(&self) -> usize {
        let per_scale = if self.config.gradients { 8 } else { 6 };
        3 + per_scale * self.scale_count()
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
        let radii_by_row = self.radii_by_row(w, h);
        let gradients = self.config.gradients;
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
                for &r in &radii_by_row[y] {
                    let means: Vec<f64> = (0..3).map(|k| box_mean(&tables[k], w, h, x, y, r)).collect();
                    for m in &means {
                        v.push(*m as f32);
                    }
                    for k in 0..3 {
                        let var = (box_mean(&tables[3 + k], w, h, x, y, r) - means[k] * means[k]).max(0.0);
                        v.push((4.0 * var.sqrt()) as f32);
                    }
                    if gradients {
                        v.push((8.0 * box_mean(&tables[6], w, h, x, y, r)) as f32);
                        v.push((8.0 * box_mean(&tables[7], w, h, x, y, r)) as f32);
                    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn ground() -> GroundView {
        GroundView { camera_height_m: 2.2, pitch_down_deg: 12.0, hfov_deg: 90.0, max_depth_m: 40.0 }
    }

    #[test]
    fn a_rows_depth_is_where_its_ray_meets_flat_ground() {
        let g = ground();
        let (w, h) = (320, 241);
        let f = 160.0; // 160 / tan(45°)
        let pitch = 12f64.to_radians();
        for y in [121, 150, 200, 240] {
            // The ray (0, u, 1) in camera axes climbs −(sin p + u cos p) per metre of axial depth.
            let u = (y as f64 - 120.0) / f;
            let expected = 2.2 / (pitch.sin() + u * pitch.cos());
            assert!((g.depth_of_row(y, w, h) - expected.min(40.0)).abs() < 1e-9, "row {y}");
        }
        // At and above the horizon the ground is never met.
        let horizon = 120.0 - f * pitch.tan();
        assert_eq!(g.depth_of_row(horizon.floor() as usize - 1, w, h), 40.0);
        assert_eq!(g.depth_of_row(0, w, h), 40.0);
    }

    /// Flat ground striped across the view with a period of `period_m`, seen by `ground()`'s
    /// camera (grey above the horizon).
    fn striped_ground(period_m: f64) -> RgbImage {
        let (w, h) = (320usize, 240usize);
        let g = ground();
        let f = 160.0;
        let mut rgb = vec![128u8; w * h * 3];
        for y in 0..h {
            let depth = g.depth_of_row(y, w, h);
            if depth >= g.max_depth_m {
                continue;
            }
            for x in 0..w {
                let lateral = (x as f64 - (w as f64 / 2.0 - 0.5)) * depth / f;
                let v = if (lateral / period_m).floor() as i64 % 2 == 0 { 255 } else { 0 };
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[v, v, v]);
            }
        }
        RgbImage::new(w, h, rgb).unwrap()
    }

    /// The mean over each feature row of the spread of L (channel 6: the first scale's std of
    /// L), for the feature rows whose ground lies `near_m..far_m` away.
    fn spread_of_l_by_row(backbone: &BuiltinBackbone, image: &RgbImage, near_m: f64, far_m: f64) -> Vec<f64> {
        let f = backbone.features(image).unwrap();
        let g = ground();
        (0..f.height)
            .filter(|&fy| {
                let depth = g.depth_of_row(fy * 4 + 2, image.width, image.height);
                depth >= near_m && depth <= far_m
            })
            .map(|fy| (0..f.width).map(|fx| f.at(fx, fy)[6] as f64).sum::<f64>() / f.width as f64)
            .collect()
    }

    fn relative_range(v: &[f64]) -> f64 {
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        (hi - lo) / (v.iter().sum::<f64>() / v.len() as f64)
    }

    #[test]
    fn windows_in_metres_see_one_texture_alike_near_and_far() {
        let image = striped_ground(0.2);
        let pixels =
            BuiltinBackbone::new(BuiltinConfig { scales_px: vec![1], gradients: false, ..Default::default() }).unwrap();
        let metres = BuiltinBackbone::new(BuiltinConfig {
            scales_m: vec![0.2],
            gradients: false,
            ground: ground(),
            ..Default::default()
        })
        .unwrap();
        // Between 3 and 15 m a stripe spans 5 to 1 pixels: a 3-pixel window sits inside one
        // stripe near (spread near 0) and spans several far (spread near half the contrast, 2
        // in the feature's units); a 0.2 m window spans one period at every depth.
        let by_pixels = spread_of_l_by_row(&pixels, &image, 3.0, 15.0);
        let by_metres = spread_of_l_by_row(&metres, &image, 3.0, 15.0);
        assert!(by_pixels.len() >= 10, "{} rows", by_pixels.len());
        let (p, m) = (relative_range(&by_pixels), relative_range(&by_metres));
        assert!(m < 0.25, "metric windows vary by {m:.2} of their mean: {by_metres:?}");
        assert!(p > 0.6, "pixel windows vary by only {p:.2}: {by_pixels:?}");
        let mean = by_metres.iter().sum::<f64>() / by_metres.len() as f64;
        assert!((mean - 2.0).abs() < 0.4, "a window over a full period spreads by half the contrast: {mean:.2}");
    }

    #[test]
    fn gradients_off_drop_two_channels_per_scale_and_change_the_id() {
        let on = BuiltinBackbone::new(BuiltinConfig::default()).unwrap();
        let off = BuiltinBackbone::new(BuiltinConfig { gradients: false, ..Default::default() }).unwrap();
        assert_eq!((on.channels(), off.channels()), (27, 21));
        assert_ne!(on.id(), off.id());
        assert_eq!(on.id(), "builtin-v1 stride=4 scales_px=[2, 4, 8]", "the default keeps its codebooks' id");
        let image = striped_ground(0.3);
        let (a, b) = (on.features(&image).unwrap(), off.features(&image).unwrap());
        assert_eq!((a.channels, b.channels), (27, 21));
        // Off, a scale holds means and spreads only: the same values as on, gradients left out.
        let (va, vb) = (a.at(40, 50), b.at(40, 50));
        assert_eq!(&va[..9], &vb[..9]);
        assert_eq!(&va[11..17], &vb[9..15]);
    }

    #[test]
    fn bad_metric_settings_are_named() {
        let bad = |c: BuiltinConfig| BuiltinBackbone::new(c).unwrap_err().to_string();
        let metric = BuiltinConfig { scales_m: vec![0.2], ..Default::default() };
        assert!(bad(BuiltinConfig { scales_m: vec![0.0], ..Default::default() }).contains("backbone.scales_m"));
        let g = GroundView { camera_height_m: -1.0, ..ground() };
        assert!(bad(BuiltinConfig { ground: g, ..metric.clone() }).contains("backbone.ground.camera_height_m"));
        let g = GroundView { hfov_deg: 180.0, ..ground() };
        assert!(bad(BuiltinConfig { ground: g, ..metric }).contains("backbone.ground.hfov_deg"));
    }
}
