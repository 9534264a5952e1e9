//! Range sensors: a spinning lidar, and for the wheelchair a depth image whose
//! noise grows with range like stereo. Both ray-march the sensors' surface
//! height with steps that shrink near the surface.

use crate::camera::CameraConfig;
use crate::error::{config_error, positive, Result};
use crate::frame::{Frame, Vec3};
use crate::world::{boundary_distance, World};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarConfig {
    pub beams: usize,
    pub min_elevation_deg: f64,
    pub max_elevation_deg: f64,
    pub azimuth_steps: usize,
    pub max_range_m: f64,
    pub range_noise_m: f64,
    pub position_m: Vec3,
    pub rate_hz: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 32,
            min_elevation_deg: -25.0,
            max_elevation_deg: 10.0,
            azimuth_steps: 360,
            max_range_m: 50.0,
            range_noise_m: 0.02,
            position_m: [1.0, 0.0, 1.8],
            rate_hz: 10.0,
        }
    }
}

impl LidarConfig {
    pub fn validate(&self) -> Result<()> {
        if self.beams == 0 || self.azimuth_steps == 0 {
            return Err(config_error("lidar.beams", "beams and azimuth_steps must be at least 1"));
        }
        if !(self.min_elevation_deg <= self.max_elevation_deg) {
            return Err(config_error("lidar.min_elevation_deg", "must not exceed max_elevation_deg"));
        }
        positive("lidar.max_range_m", self.max_range_m)?;
        positive("lidar.rate_hz", self.rate_hz)?;
        if !(self.range_noise_m >= 0.0) {
            return Err(config_error("lidar.range_noise_m", "must be ≥ 0"));
        }
        Ok(())
    }
}

/// Distance along `dir` (unit) from `origin` to the first surface hit, if within `max_range`.
///
/// The sensors see the surface as columns, one per cell (objects keep sharp edges), so near the
/// surface the ray walks exactly one cell at a time (a 2-D DDA) and meets a column either on its
/// wall (the ray enters the cell below its top) or on its top (the ray descends below it inside the
/// cell). Far above the surface it skips whole blocks of the world's height pyramid.
pub fn ray_cast(world: &World, origin: Vec3, dir: Vec3, max_range: f64, ceiling: f64) -> Option<f64> {
    let mut t = 0.0;
    let inv = [1.0 / dir[0], 1.0 / dir[1]];
    let cell = world.config.resolution_m;
    // Cells walked since the last block skip: the pyramid test is tried again every few cells.
    let mut walked = usize::MAX;
    while t < max_range {
        let p = [origin[0] + t * dir[0], origin[1] + t * dir[1], origin[2] + t * dir[2]];
        if p[2] > ceiling && dir[2] >= 0.0 {
            return None;
        }
        if walked >= CELLS_BETWEEN_SKIPS {
            let free = world.free_step_inv(p, dir, inv);
            if free > cell {
                t += free;
                walked = usize::MAX;
                continue;
            }
            walked = 0;
        }
        let (top, exit) = match world.column(p[0], p[1]) {
            Some((i, j, top)) => {
                // Distance along the ray to where it leaves cell (i, j).
                let leave = boundary_distance(p[0], dir[0], inv[0], i, cell)
                    .min(boundary_distance(p[1], dir[1], inv[1], j, cell));
                (top, t + leave.max(0.0))
            }
            // Outside the world the ground continues smoothly: step by a cell.
            None => (world.surface_height(p[0], p[1]), t + cell),
        };
        if p[2] <= top {
            return Some(t);
        }
        if dir[2] < 0.0 {
            let down = t + (p[2] - top) / -dir[2];
            if down <= exit {
                return (down < max_range).then_some(down);
            }
        }
        // A tiny push past the boundary so that the next cell is the neighbour.
        t = exit + 1e-9 * (1.0 + exit);
        walked += 1;
    }
    None
}

/// How many cells the walk takes between tries of the block skip (2 was fastest on the offroad
/// world, against 1, 4, 8 and 16; `docs/benchmarks.md`).
const CELLS_BETWEEN_SKIPS: usize = 2;

/// A cheap unit-variance noise draw for ray `i`: a hash of (seed, i) split into two
/// uniforms whose sum is scaled to unit variance (triangular distribution).
fn hash_noise(seed: u64, i: usize) -> f64 {
    let mut z = seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let u = |k: u32| ((z >> k) & 0xFFFF_FFFF) as f64 / 4_294_967_296.0;
    (u(0) + u(32) - 1.0) * 6f64.sqrt()
}

/// Unit ray directions of a lidar in its own frame, beam-major.
pub fn beam_directions(config: &LidarConfig) -> Vec<Vec3> {
    (0..config.beams)
        .flat_map(|b| {
            let el = if config.beams == 1 {
                config.min_elevation_deg
            } else {
                config.min_elevation_deg
                    + (config.max_elevation_deg - config.min_elevation_deg) * b as f64 / (config.beams - 1) as f64
            }
            .to_radians();
            (0..config.azimuth_steps).map(move |a| {
                let az = std::f64::consts::TAU * a as f64 / config.azimuth_steps as f64;
                [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
            })
        })
        .collect()
}

/// One lidar scan: points in the lidar frame (x forward, z up).
pub fn scan(world: &World, config: &LidarConfig, world_from_lidar: &Frame, noise_seed: u64) -> Vec<[f32; 3]> {
    scan_directions(world, config, &beam_directions(config), world_from_lidar, noise_seed)
}

/// A scan over precomputed `directions` (see [`beam_directions`]).
pub fn scan_directions(
    world: &World,
    config: &LidarConfig,
    directions: &[Vec3],
    world_from_lidar: &Frame,
    noise_seed: u64,
) -> Vec<[f32; 3]> {
    let ceiling = world.max_surface_height() + 0.5;
    directions
        .par_iter()
        .enumerate()
        .filter_map(|(i, local)| {
            let dir = world_from_lidar.rotate(*local);
            let range = ray_cast(world, world_from_lidar.t, dir, config.max_range_m, ceiling)?;
            let r = range + config.range_noise_m * hash_noise(noise_seed, i);
            Some([(r * local[0]) as f32, (r * local[1]) as f32, (r * local[2]) as f32])
        })
        .collect()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthConfig {
    pub width: usize,
    pub height: usize,
    pub max_range_m: f64,
    /// Range noise σ = `noise_per_m2 · range²` (stereo-like).
    pub noise_per_m2: f64,
}

impl Default for DepthConfig {
    fn default() -> Self {
        DepthConfig { width: 96, height: 72, max_range_m: 15.0, noise_per_m2: 0.004 }
    }
}

/// A depth image from the camera's viewpoint, returned as points in the camera's optical frame.
pub fn depth_points(
    world: &World,
    camera: &CameraConfig,
    depth: &DepthConfig,
    world_from_camera: &Frame,
    noise_seed: u64,
) -> Vec<[f32; 3]> {
    let k = camera.intrinsics();
    let ceiling = world.max_surface_height() + 0.5;
    let (sx, sy) = (k.width as f64 / depth.width as f64, k.height as f64 / depth.height as f64);
    (0..depth.width * depth.height)
        .into_par_iter()
        .filter_map(|i| {
            let (u, v) = (((i % depth.width) as f64 + 0.5) * sx, ((i / depth.width) as f64 + 0.5) * sy);
            let ray = [(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0];
            let n = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
            let local = [ray[0] / n, ray[1] / n, ray[2] / n];
            let range =
                ray_cast(world, world_from_camera.t, world_from_camera.rotate(local), depth.max_range_m, ceiling)?;
            let r = range + depth.noise_per_m2 * range * range * hash_noise(noise_seed, i);
            Some([(r * local[0]) as f32, (r * local[1]) as f32, (r * local[2]) as f32])
        })
        .collect()
}
