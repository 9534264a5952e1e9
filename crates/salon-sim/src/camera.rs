//! The RGB pinhole camera, rendered by rasterising the world's surface as
//! flat-topped columns (one per cell, coarser with distance) with a z-buffer,
//! textured from the world's albedo. Optical frame: x right, y down, z forward.

use crate::error::{positive, Result};
use crate::world::World;
use rayon::prelude::*;
use salon_core::camera::Pinhole;
use salon_core::image::RgbImage;
use salon_core::transform::{Rigid, Vec3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view (degrees); fx = fy from it.
    pub hfov_deg: f64,
    /// Mounting position in the robot frame (m) and downward tilt (degrees).
    pub position_m: Vec3,
    pub pitch_down_deg: f64,
    pub rate_hz: f64,
    /// Farthest rendered distance (m).
    pub max_range_m: f64,
    /// Standard deviation of per-pixel noise (0–255 scale).
    pub noise: f64,
    /// Distance at which haze has taken 1 − 1/e of a surface's colour towards the horizon's
    /// (m); 0 for clear air.
    #[serde(default = "default_haze_distance")]
    pub haze_distance_m: f64,
    /// Auto-exposure: each frame's gain is `(exposure_target / mean level)^exposure_strength`,
    /// within [1/2, 2]; strength 0 keeps a fixed exposure. A frame in the shade of trees comes out
    /// brighter, one facing open sunny ground darker, as a real camera's does.
    #[serde(default = "default_exposure_strength")]
    pub exposure_strength: f64,
    /// Mean level (0–255) auto-exposure aims at.
    #[serde(default = "default_exposure_target")]
    pub exposure_target: f64,
}

fn default_haze_distance() -> f64 {
    150.0
}

fn default_exposure_strength() -> f64 {
    0.5
}

fn default_exposure_target() -> f64 {
    110.0
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 320,
            height: 240,
            hfov_deg: 90.0,
            position_m: [1.0, 0.0, 1.6],
            pitch_down_deg: 12.0,
            rate_hz: 10.0,
            max_range_m: 80.0,
            noise: 2.0,
            haze_distance_m: default_haze_distance(),
            exposure_strength: default_exposure_strength(),
            exposure_target: default_exposure_target(),
        }
    }
}

impl CameraConfig {
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 4096 || self.height > 4096 {
            return Err(crate::error::config_error("camera.width", "image sides must lie in 1..=4096"));
        }
        if !(self.hfov_deg > 1.0 && self.hfov_deg < 170.0) {
            return Err(crate::error::config_error("camera.hfov_deg", "must lie in (1, 170)"));
        }
        positive("camera.rate_hz", self.rate_hz)?;
        positive("camera.max_range_m", self.max_range_m)?;
        if !(self.haze_distance_m >= 0.0 && self.haze_distance_m.is_finite()) {
            return Err(crate::error::config_error("camera.haze_distance_m", "must be ≥ 0 (0: clear air)"));
        }
        if !(0.0..=2.0).contains(&self.exposure_strength) {
            return Err(crate::error::config_error("camera.exposure_strength", "must lie in [0, 2]"));
        }
        if !(self.exposure_target > 0.0 && self.exposure_target < 255.0) {
            return Err(crate::error::config_error("camera.exposure_target", "must lie in (0, 255)"));
        }
        Ok(())
    }

    /// The camera as the shared pinhole model (pixel centres at integers). The principal
    /// point is the image's centre: (w − 1) / 2, (h − 1) / 2.
    pub fn intrinsics(&self) -> Pinhole {
        let fx = (self.width as f64 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
        Pinhole {
            fx,
            fy: fx,
            cx: self.width as f64 / 2.0 - 0.5,
            cy: self.height as f64 / 2.0 - 0.5,
            width: self.width,
            height: self.height,
        }
    }

    /// `robot_from_camera`: optical axes expressed in the robot frame.
    pub fn robot_from_camera(&self) -> Rigid {
        let p = self.pitch_down_deg.to_radians();
        let (s, c) = p.sin_cos();
        // Columns: camera x (right), y (down), z (forward) in robot coordinates.
        let x = [0.0, -1.0, 0.0];
        let y = [-s, 0.0, -c];
        let z = [c, 0.0, -s];
        Rigid { rotation: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]], translation: self.position_m }
    }
}

const SKY_TOP: [f64; 3] = [120.0, 160.0, 220.0];
const SKY_HORIZON: [f64; 3] = [200.0, 215.0, 230.0];

/// One horizontal band of the image: rows `[row0, row0 + height)`.
struct Raster<'a> {
    width: usize,
    row0: usize,
    height: usize,
    /// 1/z of the nearest surface drawn at each pixel (0 where none): nearer is larger, and the
    /// depth test needs no division.
    inverse_depth: Vec<f32>,
    rgb: &'a mut [u8],
    /// Terrain class per pixel, when asked for (ground truth for vision tests).
    classes: Option<&'a mut [u8]>,
    haze: &'a Haze,
}

/// Haze as a table over depth: the share of a surface's own colour left (1/256 fixed point) in
/// `HAZE_STEPS` steps up to the camera's range; the rest is the horizon's colour.
struct Haze {
    kept_256: Vec<u32>,
    steps_per_m: f64,
    horizon: [u32; 3],
}

const HAZE_STEPS: usize = 1024;

impl Haze {
    fn new(config: &CameraConfig) -> Haze {
        let steps_per_m = HAZE_STEPS as f64 / config.max_range_m;
        let kept_256 = (0..HAZE_STEPS)
            .map(|k| {
                if config.haze_distance_m == 0.0 {
                    return 256;
                }
                let z = (k as f64 + 0.5) / steps_per_m;
                ((-z / config.haze_distance_m).exp() * 256.0).round() as u32
            })
            .collect();
        Haze { kept_256, steps_per_m, horizon: SKY_HORIZON.map(|c| c as u32) }
    }

    fn kept(&self, z: f64) -> u32 {
        self.kept_256[((z * self.steps_per_m) as usize).min(HAZE_STEPS - 1)]
    }
}

/// A planar convex quad (a column's top or a wall) and its shade.
type Quad = ([Vertex; 4], f32);

/// A projected corner as stored (single precision keeps a frame's quads small): pixel
/// position, depth along the optical axis, and world x, y for the texture.
#[derive(Clone, Copy)]
struct Vertex {
    px: [f32; 2],
    z: f32,
    world: [f32; 2],
}

/// A [`Vertex`] in double precision, as the rasteriser works.
#[derive(Clone, Copy)]
struct Corner {
    px: [f64; 2],
    z: f64,
    world: [f64; 2],
}

impl From<&Vertex> for Corner {
    fn from(v: &Vertex) -> Corner {
        Corner { px: [v.px[0] as f64, v.px[1] as f64], z: v.z as f64, world: [v.world[0] as f64, v.world[1] as f64] }
    }
}

/// The affine functions `a·x + b·y + c` of the pixel through three points, each a pixel (x, y)
/// and the values of three functions there.
fn planes(p: [([f64; 2], [f64; 3]); 3]) -> [[f64; 3]; 3] {
    let ([x0, y0], f0) = p[0];
    let (d1, d2) = ([p[1].0[0] - x0, p[1].0[1] - y0], [p[2].0[0] - x0, p[2].0[1] - y0]);
    let inv_det = 1.0 / (d1[0] * d2[1] - d2[0] * d1[1]);
    std::array::from_fn(|k| {
        let (f1, f2) = (p[1].1[k] - f0[k], p[2].1[k] - f0[k]);
        let a = (f1 * d2[1] - f2 * d1[1]) * inv_det;
        let b = (d1[0] * f2 - d2[0] * f1) * inv_det;
        [a, b, f0[k] - a * x0 - b * y0]
    })
}

impl Raster<'_> {
    /// Draws one planar convex quad with perspective-correct world coordinates; `shade` scales the
    /// albedo. On a plane, 1/z and world/z are affine in the pixel, so they are set up once per
    /// quad (from its widest corner triangle) and the four edges bound each row's span.
    fn quad(&mut self, world: &World, corners: &[Vertex; 4], shade: f32) {
        let v: [Corner; 4] = std::array::from_fn(|k| Corner::from(&corners[k]));
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for p in v {
            (x0, x1, y0, y1) = (x0.min(p.px[0]), x1.max(p.px[0]), y0.min(p.px[1]), y1.max(p.px[1]));
        }
        let (top, bottom) = (self.row0 as f64, (self.row0 + self.height) as f64);
        if x1 < 0.0 || y1 < top || x0 >= self.width as f64 || y0 >= bottom {
            return;
        }
        // Twice the signed area (shoelace); each edge function divided by it is positive inside,
        // whichever way round the corners go.
        let cross = |a: &Corner, b: &Corner| a.px[0] * b.px[1] - b.px[0] * a.px[1];
        let area2 = cross(&v[0], &v[1]) + cross(&v[1], &v[2]) + cross(&v[2], &v[3]) + cross(&v[3], &v[0]);
        if area2.abs() < 1e-9 {
            return;
        }
        // x1 ≥ 0 and y1 ≥ top here, so the non-negative floor and ceiling apply.
        let (ix0, ix1) = (x0.max(0.0) as usize, ceil_non_negative(x1).min(self.width - 1));
        let (iy0, iy1) = (y0.max(top) as usize, ceil_non_negative(y1).min(self.row0 + self.height - 1));
        // Each edge bounds the row's span on one side: where its edge function (divided by the
        // area, so positive inside) reaches -EPS, at x = a·y + b. Horizontal edges bound rows.
        const EPS: f64 = 1e-6;
        let inv_area = 1.0 / area2;
        let (mut left, mut right, mut flat) = ([(0.0, 0.0); 4], [(0.0, 0.0); 4], [(0.0, 0.0); 4]);
        let (mut n_left, mut n_right, mut n_flat) = (0, 0, 0);
        for k in 0..4 {
            let (a, b) = (&v[k], &v[(k + 1) % 4]);
            let slope = -(b.px[1] - a.px[1]) * inv_area;
            let row = (b.px[0] - a.px[0]) * inv_area;
            let constant = ((b.px[1] - a.px[1]) * a.px[0] - (b.px[0] - a.px[0]) * a.px[1]) * inv_area;
            if slope == 0.0 {
                flat[n_flat] = (row, constant);
                n_flat += 1;
                continue;
            }
            let crossing = (-row / slope, (-EPS - constant) / slope);
            if slope > 0.0 {
                left[n_left] = crossing;
                n_left += 1;
            } else {
                right[n_right] = crossing;
                n_right += 1;
            }
        }
        // The attribute planes from the corner triangle of larger area (the other may be a sliver).
        let tri_area = |i: usize, j: usize, k: usize| {
            ((v[j].px[0] - v[i].px[0]) * (v[k].px[1] - v[i].px[1])
                - (v[k].px[0] - v[i].px[0]) * (v[j].px[1] - v[i].px[1]))
                .abs()
        };
        let basis = if tri_area(0, 1, 2) >= tri_area(0, 2, 3) { [0, 1, 2] } else { [0, 2, 3] };
        let [iz, wx, wy] = planes(basis.map(|i| {
            let p = &v[i];
            let inv_z = 1.0 / p.z;
            ([p.px[0], p.px[1]], [inv_z, p.world[0] * inv_z, p.world[1] * inv_z])
        }));
        // The shade in fixed point (1/256); tops are unshaded and copy the albedo.
        let shade_256 = (shade * 256.0 + 0.5) as u32;
        for py in iy0..=iy1 {
            let sy = py as f64 + 0.5;
            if flat[..n_flat].iter().any(|&(row, constant)| row * sy + constant < -EPS) {
                continue;
            }
            let lo = left[..n_left].iter().fold(ix0 as f64 + 0.5, |lo, &(a, b)| lo.max(a * sy + b));
            let hi = right[..n_right].iter().fold(ix1 as f64 + 0.5, |hi, &(a, b)| hi.min(a * sy + b));
            if hi < lo {
                continue;
            }
            let start = ceil_non_negative((lo - 0.5).max(ix0 as f64));
            let end = hi - 0.5;
            if end < start as f64 {
                continue;
            }
            // end ≥ start ≥ 0: truncation is the floor.
            let end = (end as usize).min(ix1);
            // The three planes at the span's first pixel centre, then one step per pixel.
            let sx = start as f64 + 0.5;
            let at_start = |p: &[f64; 3]| p[0] * sx + p[1] * sy + p[2];
            let (mut inverse_z, mut wx_z, mut wy_z) = (at_start(&iz), at_start(&wx), at_start(&wy));
            let row_start = (py - self.row0) * self.width;
            for px in start..=end {
                let (this_inverse_z, this_wx_z, this_wy_z) = (inverse_z, wx_z, wy_z);
                (inverse_z, wx_z, wy_z) = (inverse_z + iz[0], wx_z + wx[0], wy_z + wy[0]);
                let idx = row_start + px;
                if this_inverse_z as f32 <= self.inverse_depth[idx] {
                    continue;
                }
                self.inverse_depth[idx] = this_inverse_z as f32;
                let z = 1.0 / this_inverse_z;
                let (x, y) = (this_wx_z * z, this_wy_z * z);
                let a = world.albedo_at(x, y);
                let out = &mut self.rgb[idx * 3..idx * 3 + 3];
                let kept = self.haze.kept(z);
                if shade_256 == 256 && kept == 256 {
                    out.copy_from_slice(&a);
                } else {
                    // Shade, then haze: kept·shaded + (1 − kept)·horizon, in 1/65536.
                    for ((o, a), horizon) in out.iter_mut().zip(a).zip(self.haze.horizon) {
                        let shaded = a as u32 * shade_256;
                        *o = ((shaded * kept + horizon * 256 * (256 - kept) + 32768) >> 16).min(255) as u8;
                    }
                }
                if let Some(classes) = self.classes.as_deref_mut() {
                    classes[idx] = world.class_at(x, y) as u8;
                }
            }
        }
    }
}

/// ⌈x⌉ for x ≥ 0, without a libm call (the baseline x86-64 target has no rounding instruction, and
/// the rasteriser needs two per row of every quad).
fn ceil_non_negative(x: f64) -> usize {
    let t = x as usize;
    if (t as f64) < x {
        t + 1
    } else {
        t
    }
}

/// Renders the view of a camera at `world_from_camera`.
pub fn render(world: &World, config: &CameraConfig, world_from_camera: &Rigid, noise_seed: u64) -> RgbImage {
    render_inner(world, config, world_from_camera, noise_seed, None)
}

/// Class of sky pixels in [`render_with_classes`].
pub const SKY_CLASS: u8 = 255;

/// Renders and also returns the terrain class seen at each pixel (`SKY_CLASS` for the sky).
pub fn render_with_classes(
    world: &World,
    config: &CameraConfig,
    world_from_camera: &Rigid,
    noise_seed: u64,
) -> (RgbImage, Vec<u8>) {
    let mut classes = vec![SKY_CLASS; config.width * config.height];
    let image = render_inner(world, config, world_from_camera, noise_seed, Some(&mut classes));
    (image, classes)
}

fn render_inner(
    world: &World,
    config: &CameraConfig,
    world_from_camera: &Rigid,
    noise_seed: u64,
    classes: Option<&mut [u8]>,
) -> RgbImage {
    let k = config.intrinsics();
    let (w, h) = (k.width, k.height);
    let quads = visible_quads(world, config, world_from_camera);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth_known = vec![false; w * h];
    // Bands of rows rasterised in parallel; each draws the quads binned to it, in the
    // order they were generated (so the z-buffer's ties resolve the same way every time).
    const BAND: usize = 16;
    let bands = h.div_ceil(BAND);
    let haze = Haze::new(config);
    let mut binned: Vec<Vec<u32>> = vec![vec![]; bands];
    for (t, (v, _)) in quads.iter().enumerate() {
        let (y0, y1) =
            v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.px[1]), hi.max(p.px[1])));
        let (x0, x1) =
            v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.px[0]), hi.max(p.px[0])));
        if y1 < 0.0 || y0 >= h as f32 || x1 < 0.0 || x0 >= w as f32 {
            continue;
        }
        let (b0, b1) = ((y0.max(0.0) as usize) / BAND, ((y1.min(h as f32 - 1.0)) as usize) / BAND);
        for bin in &mut binned[b0..=b1.min(bands - 1)] {
            bin.push(t as u32);
        }
    }
    let class_bands: Vec<Option<&mut [u8]>> = match classes {
        Some(c) => c.chunks_mut(BAND * w).map(Some).collect(),
        None => (0..bands).map(|_| None).collect(),
    };
    rgb.par_chunks_mut(BAND * w * 3)
        .zip(depth_known.par_chunks_mut(BAND * w))
        .zip(binned.par_iter())
        .zip(class_bands.into_par_iter())
        .enumerate()
        .for_each(|(b, (((band_rgb, band_known), bin), band_classes))| {
            let rows = band_known.len() / w;
            let mut raster = Raster {
                width: w,
                row0: b * BAND,
                height: rows,
                inverse_depth: vec![0.0; rows * w],
                rgb: band_rgb,
                classes: band_classes,
                haze: &haze,
            };
            for &t in bin {
                let (v, shade) = &quads[t as usize];
                raster.quad(world, v, *shade);
            }
            for (known, d) in band_known.iter_mut().zip(&raster.inverse_depth) {
                *known = *d > 0.0;
            }
        });
    fill_cracks(&mut rgb, &mut depth_known, w, h);
    // Sky where nothing was drawn, then sensor noise: per row a seeded stream, one 64-bit draw
    // per pixel giving each channel a 12-bit uniform, turned into triangular noise of unit variance
    // (far cheaper than Box–Muller) by a table of its inverse distribution, in fixed point (1/256
    // of a level).
    let noise_table: Vec<i32> = (0..NOISE_LEVELS)
        .map(|k| fixed_point(config.noise * inverse_triangular((k as f64 + 0.5) / NOISE_LEVELS as f64)))
        .collect();
    let noisy = config.noise > 0.0;
    let sky_row = |py: usize| -> [f64; 3] {
        let t = (py as f64 / h as f64).min(1.0);
        std::array::from_fn(|c| SKY_TOP[c] + (SKY_HORIZON[c] - SKY_TOP[c]) * t)
    };
    // Auto-exposure from the frame's mean level, sky included (integer sums: the same gain
    // whatever the threads).
    let total: u64 = rgb
        .par_chunks(w * 3)
        .zip(depth_known.par_chunks(w))
        .enumerate()
        .map(|(py, (row, known))| {
            let sky = sky_row(py).iter().sum::<f64>().round() as u64;
            row.chunks_exact(3)
                .zip(known)
                .map(|(p, &k)| if k { p.iter().map(|&v| v as u64).sum() } else { sky })
                .sum::<u64>()
        })
        .sum();
    let mean_level = total as f64 / (3 * w * h) as f64;
    let gain = if config.exposure_strength > 0.0 && mean_level > 0.0 {
        (config.exposure_target / mean_level).powf(config.exposure_strength).clamp(0.5, 2.0)
    } else {
        1.0
    };
    let gain_256 = (gain * 256.0).round() as i32;
    rgb.par_chunks_mut(w * 3).zip(depth_known.par_chunks(w)).enumerate().for_each(|(py, (row, known))| {
        let mut rng = salon_core::rng::SeededRng::new(noise_seed ^ (py as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let sky: [i32; 3] = sky_row(py).map(fixed_point);
        for (pixel, is_known) in row.chunks_exact_mut(3).zip(known) {
            let level: [i32; 3] = if *is_known { std::array::from_fn(|c| (pixel[c] as i32) << 8) } else { sky };
            let base: [i32; 3] = level.map(|v| (v * gain_256 + 128) >> 8);
            let bits = if noisy { rng.next_u64() } else { 0 };
            for (c, value) in pixel.iter_mut().enumerate() {
                let noise = if noisy { noise_table[(bits >> (12 * c)) as usize & (NOISE_LEVELS - 1)] } else { 0 };
                // Round half up, then clamp to a byte.
                *value = ((base[c] + noise + 128) >> 8).clamp(0, 255) as u8;
            }
        }
    });
    RgbImage { width: w, height: h, rgb }
}

/// Levels of the camera noise's uniform draw (12 bits).
const NOISE_LEVELS: usize = 4096;

/// The inverse distribution function of the triangular distribution on [-√6, √6] (the sum of two
/// uniforms, scaled to unit variance) at `u` in (0, 1).
fn inverse_triangular(u: f64) -> f64 {
    let half_width = 6f64.sqrt();
    if u < 0.5 {
        half_width * ((2.0 * u).sqrt() - 1.0)
    } else {
        half_width * (1.0 - (2.0 * (1.0 - u)).sqrt())
    }
}

/// `x` in fixed point with 8 fractional bits, rounded to nearest.
fn fixed_point(x: f64) -> i32 {
    (x * 256.0 + if x >= 0.0 { 0.5 } else { -0.5 }) as i32
}

/// Column tops at slightly different heights can leave single-pixel cracks
/// where the sky shows through; a pixel with drawn neighbours on both sides
/// (horizontally or vertically) takes their mean colour.
fn fill_cracks(rgb: &mut [u8], known: &mut [bool], w: usize, h: usize) {
    let snapshot = known.to_vec();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            if snapshot[i] {
                continue;
            }
            let pair = if snapshot[i - 1] && snapshot[i + 1] {
                Some((i - 1, i + 1))
            } else if snapshot[i - w] && snapshot[i + w] {
                Some((i - w, i + w))
            } else {
                None
            };
            if let Some((a, b)) = pair {
                for c in 0..3 {
                    rgb[i * 3 + c] = ((rgb[a * 3 + c] as u16 + rgb[b * 3 + c] as u16) / 2) as u8;
                }
                known[i] = true;
            }
        }
    }
}

/// The surface as quads in view: one flat-topped column per cell, cells
/// coarser with distance, side walls only towards the camera.
fn visible_quads(world: &World, config: &CameraConfig, world_from_camera: &Rigid) -> Vec<Quad> {
    let k = config.intrinsics();
    // The rasteriser's pixel (i, j) covers [i, i + 1) × [j, j + 1): its corners sit at
    // integers, so its principal point lies half a pixel further than the pinhole's.
    let (cx, cy) = (k.cx + 0.5, k.cy + 0.5);
    let camera_from_world = world_from_camera.inverse();
    let origin = world_from_camera.translation;
    let forward = world_from_camera.rotate([0.0, 0.0, 1.0]);
    let heading = forward[1].atan2(forward[0]);
    let heading_xy = [heading.cos(), heading.sin()];
    // Cells within this bearing of the heading are drawn (the field of view, widened for tilt).
    let half_fov = (config.hfov_deg.to_radians() / 2.0) + 0.35;
    let cos_half_fov = if half_fov >= std::f64::consts::PI { -2.0 } else { half_fov.cos() };
    // camera = M·world + b, with M's columns for world x, y and z: per row of cells M_y·y + b is
    // worked out once for each of its two edges, a corner adds M_x·x, and a column's height z·M_z.
    let m = camera_from_world.rotation;
    let column = |c: usize| [m[0][c], m[1][c], m[2][c]];
    let (m_x, m_y, m_z) = (column(0), column(1), column(2));
    let project = |ground: Vec3, height: f64, world: [f64; 2]| -> Option<Vertex> {
        let c = [ground[0] + height * m_z[0], ground[1] + height * m_z[1], ground[2] + height * m_z[2]];
        if c[2] < 0.05 {
            return None;
        }
        let inv = 1.0 / c[2];
        let px = [(k.fx * c[0] * inv + cx) as f32, (k.fy * c[1] * inv + cy) as f32];
        Some(Vertex { px, z: c[2] as f32, world: [world[0] as f32, world[1] as f32] })
    };
    // Rings of coarser cells farther out: (cell size, from, to).
    let rings = [(0.25, 0.0, 8.0), (0.5, 8.0, 16.0), (1.0, 16.0, 32.0), (2.0, 32.0, 64.0), (4.0, 64.0, f64::INFINITY)];
    let mut rows = vec![];
    for &(cell, r0, r1) in &rings {
        if r0 >= config.max_range_m {
            continue;
        }
        let r1 = r1.min(config.max_range_m);
        let reach = r1 + 2.0 * cell;
        let (j0, j1) = (((origin[1] - reach) / cell).floor() as i64, ((origin[1] + reach) / cell).ceil() as i64);
        rows.extend((j0..j1).map(|j| (cell, r0, r1, j)));
    }
    rows.par_iter()
        .flat_map_iter(|&(cell, r0, r1, j)| {
            let mut out: Vec<Quad> = vec![];
            let reach = r1 + 2.0 * cell;
            let (inner, outer) = ((r0 - cell).max(0.0), r1 + 2.0 * cell);
            let (i0, i1) = (((origin[0] - reach) / cell).floor() as i64, ((origin[0] + reach) / cell).ceil() as i64);
            let (ya, yb) = (j as f64 * cell, (j + 1) as f64 * cell);
            // The transform of a grid vertex at height 0; along the row's edges, M_y·y + b is shared.
            let (row_a, row_b): (Vec3, Vec3) = (
                std::array::from_fn(|r| m_y[r] * ya + camera_from_world.translation[r]),
                std::array::from_fn(|r| m_y[r] * yb + camera_from_world.translation[r]),
            );
            let ground = |x: f64, row: &Vec3| -> Vec3 { std::array::from_fn(|r| m_x[r] * x + row[r]) };
            for i in i0..i1 {
                let (x, y) = ((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell);
                let (dx, dy) = (x - origin[0], y - origin[1]);
                let d2 = dx * dx + dy * dy;
                // Rings overlap by a coarse cell, so their jagged borders leave no holes.
                if d2 < inner * inner || d2 >= outer * outer {
                    continue;
                }
                let d = d2.sqrt();
                // Outside the widened field of view: the bearing from the heading exceeds half_fov,
                // that is cos(bearing) = (d · heading) / |d| < cos(half_fov).
                if dx * heading_xy[0] + dy * heading_xy[1] < d * cos_half_fov && d > 2.0 * cell {
                    continue;
                }
                let top = world.surface_height(x, y);
                let min_wall_m = (0.5 * d / k.fy).max(1e-3);
                let (xa, xb) = (i as f64 * cell, (i + 1) as f64 * cell);
                // Corners: (xa, ya), (xb, ya), (xb, yb), (xa, yb), with their grid transforms.
                let grounds = [ground(xa, &row_a), ground(xb, &row_a), ground(xb, &row_b), ground(xa, &row_b)];
                let xy = [[xa, ya], [xb, ya], [xb, yb], [xa, yb]];
                // The top's corners are projected once and shared with the walls' upper edges.
                let corners: [Option<Vertex>; 4] = std::array::from_fn(|c| project(grounds[c], top, xy[c]));
                // `inset` moves the texture lookup off the cell border into the cell, so a wall takes
                // its own column's colour rather than its neighbour's.
                let mut quad = |v: [Option<Vertex>; 4], shade: f32, inset: [f32; 2]| {
                    if let [Some(mut a), Some(mut b), Some(mut c), Some(mut e)] = v {
                        for vertex in [&mut a, &mut b, &mut c, &mut e] {
                            vertex.world = [vertex.world[0] + inset[0], vertex.world[1] + inset[1]];
                        }
                        out.push(([a, b, c, e], shade));
                    }
                };
                quad(corners, 1.0, [0.0, 0.0]);
                // Side walls down to lower neighbours, facing the camera: (upper corners, offset).
                let neighbours = [(0, 3, [-cell, 0.0]), (1, 2, [cell, 0.0]), (0, 1, [0.0, -cell]), (3, 2, [0.0, cell])];
                for (p, q, offset) in neighbours {
                    let toward = (origin[0] - x) * offset[0] + (origin[1] - y) * offset[1];
                    if toward <= 0.0 {
                        continue;
                    }
                    let below = world.surface_height(x + offset[0], y + offset[1]);
                    // Walls thinner than about half a pixel are left out; fill_cracks closes what they leave.
                    if top - below < min_wall_m {
                        continue;
                    }
                    let (Some(upper_p), Some(upper_q)) = (corners[p], corners[q]) else { continue };
                    let shade = if offset[0] != 0.0 { 0.75 } else { 0.85 };
                    let inset = [(-0.02 * offset[0]) as f32, (-0.02 * offset[1]) as f32];
                    let lower = |c: usize| project(grounds[c], below, xy[c]);
                    quad([Some(upper_p), Some(upper_q), lower(q), lower(p)], shade, inset);
                }
            }
            out
        })
        .collect()
}
