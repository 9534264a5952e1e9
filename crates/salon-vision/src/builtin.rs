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
    /// Frames wider than this (pixels) are shrunk first by the smallest whole factor that
    /// brings them within it (each output pixel the mean of a factor × factor block), so that
    /// a 1280 × 720 camera costs what a 640 × 360 one does and the node keeps its frame rate;
    /// the window radii are then in the shrunk image's pixels. 0: never shrink.
    pub max_width_px: usize,
}

/// [`BuiltinConfig::max_width_px`]'s default.
pub const DEFAULT_MAX_WIDTH_PX: usize = 640;

impl Default for BuiltinConfig {
    fn default() -> Self {
        BuiltinConfig {
            stride: 4,
            scales_px: vec![2, 4, 8],
            scales_m: vec![],
            gradients: true,
            ground: GroundView::default(),
            max_width_px: DEFAULT_MAX_WIDTH_PX,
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

/// The sRGB transfer function undone: an 8-bit value as linear light in [0, 1].
fn srgb_to_linear(c: u8) -> f64 {
    let c = c as f64 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// [`srgb_to_linear`] of every 8-bit value, computed once: the same numbers, without a `powf`
/// per channel per pixel (a 1280 × 720 frame has 2.8 million).
fn linear_table() -> &'static [f64; 256] {
    static TABLE: std::sync::OnceLock<[f64; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|c| srgb_to_linear(c as u8)))
}

/// Linear sRGB to CIE Lab (D65), scaled so that each channel is roughly in [−1, 1].
fn lab_of_linear(r: f64, g: f64, b: f64) -> [f32; 3] {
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
    // Each row's running sums (rows in parallel), then each row added to the one above: the
    // same additions in the same order as one pass, so the same bits.
    s[w + 1..].par_chunks_mut(w + 1).zip(plane.par_chunks(w)).for_each(|(out, row)| {
        let mut sum = 0.0;
        for (o, &v) in out[1..].iter_mut().zip(row) {
            sum += v as f64;
            *o = sum;
        }
    });
    for y in 1..h {
        let (above, rest) = s.split_at_mut((y + 1) * (w + 1));
        let above = &above[y * (w + 1)..];
        for (o, &a) in rest[..w + 1].iter_mut().zip(above) {
            *o += a;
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

/// `image` shrunk by a whole `factor`: each pixel the rounded mean of a `factor` × `factor`
/// block (the blocks at the right and bottom edges cut short).
fn shrink(image: &RgbImage, factor: usize) -> RgbImage {
    let (w, h) = (image.width.div_ceil(factor), image.height.div_ceil(factor));
    let mut rgb = vec![0u8; w * h * 3];
    rgb.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
        let rows = y * factor..((y + 1) * factor).min(image.height);
        for (x, out) in row.chunks_mut(3).enumerate() {
            let columns = x * factor..((x + 1) * factor).min(image.width);
            let mut sum = [0u32; 3];
            for sy in rows.clone() {
                for sx in columns.clone() {
                    let p = image.pixel(sx, sy);
                    for c in 0..3 {
                        sum[c] += p[c] as u32;
                    }
                }
            }
            let n = (rows.len() * columns.len()) as u32;
            for c in 0..3 {
                out[c] = ((sum[c] + n / 2) / n) as u8;
            }
        }
    });
    RgbImage { width: w, height: h, rgb }
}

/// Writes one feature pixel's channels in order into its slot of the output.
struct ChannelWriter<'a> {
    out: &'a mut [f32],
    at: usize,
}

impl ChannelWriter<'_> {
    fn push(&mut self, value: f32) {
        self.out[self.at] = value;
        self.at += 1;
    }
}

impl Backbone for BuiltinBackbone {
    fn id(&self) -> String {
        let c = &self.config;
        // The shrinking is named only where it is not the default, so that the codebooks fitted
        // before it existed (on frames no wider than 640 pixels, which it leaves alone) still fit.
        let shrink = if c.max_width_px == DEFAULT_MAX_WIDTH_PX {
            String::new()
        } else {
            format!(" max_width_px={}", c.max_width_px)
        };
        if c.scales_m.is_empty() && c.gradients {
            return format!("builtin-v1 stride={} scales_px={:?}{shrink}", c.stride, c.scales_px);
        }
        let scales = if c.scales_m.is_empty() {
            format!("scales_px={:?}", c.scales_px)
        } else {
            format!("scales_m={:?} ground={:?}", c.scales_m, c.ground)
        };
        format!("builtin-v2 stride={} {scales} gradients={}{shrink}", c.stride, c.gradients)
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
        let max_width = self.config.max_width_px;
        if max_width > 0 && w > max_width {
            let factor = w.div_ceil(max_width);
            let mut f = self.features(&shrink(image, factor))?;
            f.stride = [f.stride[0] * factor as f64, f.stride[1] * factor as f64];
            return Ok(f);
        }
        let stride = self.config.stride;
        let (fw, fh) = (w.div_ceil(stride), h.div_ceil(stride));
        // Planes: L, a, b, their squares, |∂L/∂x|, |∂L/∂y|.
        let n = w * h;
        let linear = linear_table();
        // Lab, one image row per task.
        let mut lab_rows = vec![[0.0f32; 3]; n];
        lab_rows.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let [r, g, b] = image.pixel(x, y);
                *out = lab_of_linear(linear[r as usize], linear[g as usize], linear[b as usize]);
            }
        });
        let mut planes = vec![vec![0.0f32; n]; 8];
        for (k, plane) in planes.iter_mut().enumerate() {
            let (channel, squared) = (k % 3, (3..6).contains(&k));
            match k {
                0..=5 => plane.par_iter_mut().zip(&lab_rows).for_each(|(p, c)| {
                    *p = if squared { c[channel] * c[channel] } else { c[channel] };
                }),
                6 => plane.par_chunks_mut(w).zip(lab_rows.par_chunks(w)).for_each(|(p, row)| {
                    for x in 0..w - 1 {
                        p[x] = (row[x + 1][0] - row[x][0]).abs();
                    }
                }),
                _ => plane.par_chunks_mut(w).enumerate().take(h - 1).for_each(|(y, p)| {
                    for x in 0..w {
                        p[x] = (lab_rows[(y + 1) * w + x][0] - lab_rows[y * w + x][0]).abs();
                    }
                }),
            }
        }
        drop(lab_rows);
        let tables: Vec<Vec<f64>> = planes.par_iter().map(|p| integral(p, w, h)).collect();
        let channels = self.channels();
        let radii_by_row = self.radii_by_row(w, h);
        let gradients = self.config.gradients;
        let mut data = vec![0.0f32; channels * fh * fw];
        // One feature row per task; each pixel's channels pixel-major, transposed below.
        let mut pixel_major = vec![0.0f32; channels * fh * fw];
        pixel_major.par_chunks_mut(channels * fw).enumerate().for_each(|(fy, row)| {
            for (fx, out) in row.chunks_mut(channels).enumerate() {
                // The centre of the feature pixel's block of input pixels.
                let (x, y) = ((fx * stride + stride / 2).min(w - 1), (fy * stride + stride / 2).min(h - 1));
                let mut v = ChannelWriter { out, at: 0 };
                let own = box_mean(&tables[0], w, h, x, y, stride / 2);
                v.push(own as f32);
                v.push(box_mean(&tables[1], w, h, x, y, stride / 2) as f32);
                v.push(box_mean(&tables[2], w, h, x, y, stride / 2) as f32);
                for &r in &radii_by_row[y] {
                    let means: [f64; 3] = std::array::from_fn(|k| box_mean(&tables[k], w, h, x, y, r));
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
            }
        });
        for (i, v) in pixel_major.chunks(channels).enumerate() {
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

    /// A frame with a value per pixel that no block mean repeats by chance.
    fn noise_image(w: usize, h: usize) -> RgbImage {
        let mut state = 12345u64;
        let rgb = (0..w * h * 3)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 56) as u8
            })
            .collect();
        RgbImage::new(w, h, rgb).unwrap()
    }

    #[test]
    fn summed_area_tables_equal_direct_sums() {
        let (w, h) = (13, 7);
        let plane: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32 * 0.25 - 1.0).collect();
        let s = integral(&plane, w, h);
        for y in 0..=h {
            for x in 0..=w {
                let direct: f64 = (0..y)
                    .flat_map(|yy| (0..x).map(move |xx| (yy, xx)))
                    .map(|(yy, xx)| plane[yy * w + xx] as f64)
                    .sum();
                assert!((s[y * (w + 1) + x] - direct).abs() < 1e-9, "({x}, {y})");
            }
        }
    }

    #[test]
    fn a_frame_wider_than_max_width_is_read_as_its_block_means() {
        let wide = noise_image(1282, 721);
        let shrinking = BuiltinBackbone::new(BuiltinConfig::default()).unwrap();
        let full = BuiltinBackbone::new(BuiltinConfig { max_width_px: 0, ..Default::default() }).unwrap();
        // By hand: 1282 > 640, so a factor of 3 (641 × 241, the last column and row of blocks
        // cut short), each pixel the rounded mean of its block.
        let (w, h) = (428, 241);
        let mut rgb = vec![];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let (mut sum, mut n) = (0u32, 0u32);
                    for sy in 3 * y..(3 * y + 3).min(721) {
                        for sx in 3 * x..(3 * x + 3).min(1282) {
                            sum += wide.pixel(sx, sy)[c] as u32;
                            n += 1;
                        }
                    }
                    rgb.push(((sum as f64 / n as f64) + 0.5).floor() as u8);
                }
            }
        }
        let by_hand = RgbImage::new(w, h, rgb).unwrap();
        let (a, b) = (shrinking.features(&wide).unwrap(), full.features(&by_hand).unwrap());
        assert_eq!((a.width, a.height), (b.width, b.height));
        assert_eq!(a.data, b.data);
        assert_eq!(a.stride, [12.0, 12.0], "feature pixels in the frame's own pixels");
        // A frame within the width is read as it is, and the default keeps the id.
        let small = noise_image(320, 240);
        assert_eq!(shrinking.features(&small).unwrap().data, full.features(&small).unwrap().data);
        assert_eq!(shrinking.id(), "builtin-v1 stride=4 scales_px=[2, 4, 8]");
        assert_eq!(full.id(), "builtin-v1 stride=4 scales_px=[2, 4, 8] max_width_px=0");
    }
}
