//! Range sensors: a spinning lidar, and for the wheelchair a depth image whose
//! noise grows with range like stereo. Both ray-march the sensors' surface
//! height with steps that shrink near the surface.

use crate::camera::CameraConfig;
use crate::error::{config_error, positive, Result};
use crate::world::{boundary_distance, World};
use rayon::prelude::*;
use salon_core::transform::{Rigid, Vec3};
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

/// The most rays a simulated scan may cast (a 128-beam lidar at 0.1° has 460,800).
pub const MAX_POINTS_PER_SCAN: usize = 1 << 22;

impl LidarConfig {
    pub fn validate(&self) -> Result<()> {
        if self.beams == 0 || self.azimuth_steps == 0 {
            return Err(config_error("lidar.beams", "beams and azimuth_steps must be at least 1"));
        }
        if self.beams.saturating_mul(self.azimuth_steps) > MAX_POINTS_PER_SCAN {
            return Err(config_error(
                "lidar.beams",
                format!("beams × azimuth_steps may be at most {MAX_POINTS_PER_SCAN} points a scan"),
            ));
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
/// surface the ray walks exactly one cell at a time (a 2-D DDA, [`CellWalk`]) and meets a column
/// either on its wall (the ray enters the cell below its top) or on its top (the ray descends below
/// it inside the cell). Far above the surface it skips whole blocks of the world's height pyramid.
/// Many rays from one point are faster through a [`Horizon`].
pub fn ray_cast(world: &World, origin: Vec3, dir: Vec3, max_range: f64, ceiling: f64) -> Option<f64> {
    march(world, &Ray::new(origin, dir, max_range, ceiling), 0.0)
}

/// [`ray_cast`] from distance `t` on.
fn march(world: &World, ray: &Ray, mut t: f64) -> Option<f64> {
    let (cell, dir) = (world.config.resolution_m, ray.dir);
    while t < ray.max_range {
        let p = ray.at(t);
        if p[2] > ray.ceiling && dir[2] >= 0.0 {
            return None;
        }
        let free = world.free_step_inv(p, dir, ray.inv);
        if free > cell {
            t += free;
            continue;
        }
        match world.column(p[0], p[1]) {
            Some((i, j, _)) => match CellWalk::new(world, ray, t, i, j).run::<true>(world, ray, ray.max_range) {
                Walk::Hit(range) => return Some(range),
                Walk::Miss | Walk::Passed => return None,
                Walk::Resume(at) => t = at,
            },
            None => match outside_step(world, ray, t) {
                Ok(next) => t = next,
                Err(hit) => return hit,
            },
        }
    }
    None
}

/// Outside the world the ground continues smoothly (the border's height carried on): one step of a
/// cell from distance `t`. `Err` with the result where the ray meets the ground in it, else `Ok`
/// with the next distance.
fn outside_step(world: &World, ray: &Ray, t: f64) -> std::result::Result<f64, Option<f64>> {
    let cell = world.config.resolution_m;
    let p = ray.at(t);
    let top = world.surface_height(p[0], p[1]);
    if p[2] <= top {
        return Err(Some(t));
    }
    if ray.dir[2] < 0.0 {
        let down = t + (p[2] - top) / -ray.dir[2];
        if down <= t + cell {
            return Err((down < ray.max_range).then_some(down));
        }
    }
    Ok(t + cell)
}

/// A ray with what its walk reuses: the reciprocals of its horizontal direction, its range and the
/// height above which nothing can be hit.
struct Ray {
    origin: Vec3,
    dir: Vec3,
    inv: [f64; 2],
    max_range: f64,
    ceiling: f64,
}

impl Ray {
    fn new(origin: Vec3, dir: Vec3, max_range: f64, ceiling: f64) -> Ray {
        Ray { origin, dir, inv: [1.0 / dir[0], 1.0 / dir[1]], max_range, ceiling }
    }

    fn at(&self, t: f64) -> Vec3 {
        [self.origin[0] + t * self.dir[0], self.origin[1] + t * self.dir[1], self.origin[2] + t * self.dir[2]]
    }
}

enum Walk {
    Hit(f64),
    /// Nothing to hit within the range, or the ray rose above everything.
    Miss,
    /// Nothing hit before `t_end`.
    Passed,
    /// The walk left the world or found a block to skip: go on from this distance.
    Resume(f64),
}

/// A ray's walk cell by cell (Amanatides and Woo's incremental DDA: the distances to the next x
/// and y cell boundaries advance by constant steps), testing each column; it can stop at a distance
/// and go on from there.
struct CellWalk {
    t: f64,
    i: usize,
    j: usize,
    next: [f64; 2],
    delta: [f64; 2],
    step: [isize; 2],
    inv_down: f64,
}

impl CellWalk {
    /// A walk from distance `t`, where the ray is in cell `(i, j)`.
    fn new(world: &World, ray: &Ray, t: f64, i: usize, j: usize) -> CellWalk {
        let cell = world.config.resolution_m;
        let p = ray.at(t);
        let axis = |k: usize, index: usize| {
            let next = t + boundary_distance(p[k], ray.dir[k], ray.inv[k], index, cell).max(0.0);
            let delta = if next.is_finite() { cell * ray.inv[k].abs() } else { f64::INFINITY };
            (next, delta, if ray.dir[k] > 0.0 { 1isize } else { -1 })
        };
        let ((next_x, delta_x, step_i), (next_y, delta_y, step_j)) = (axis(0, i), axis(1, j));
        let inv_down = if ray.dir[2] < 0.0 { -1.0 / ray.dir[2] } else { f64::INFINITY };
        CellWalk { t, i, j, next: [next_x, next_y], delta: [delta_x, delta_y], step: [step_i, step_j], inv_down }
    }

    /// Walks on until the ray hits, or enters a cell beyond `t_end` (`Passed`), or leaves the world.
    /// With `SKIP_BLOCKS`, on entering a new finest pyramid block it asks whether the block can be
    /// skipped (within one block the answer cannot change for a descending ray), and a rising ray
    /// above the ceiling is done.
    fn run<const SKIP_BLOCKS: bool>(&mut self, world: &World, ray: &Ray, t_end: f64) -> Walk {
        let (cell, cells) = (world.config.resolution_m, world.cells);
        let block_cells = crate::world::LEVELS[0];
        let mut block = (self.i / block_cells, self.j / block_cells);
        loop {
            let top = world.surface_m[self.j * cells + self.i] as f64;
            let z = ray.origin[2] + self.t * ray.dir[2];
            if z <= top {
                return Walk::Hit(self.t);
            }
            let exit = self.next[0].min(self.next[1]);
            let down = self.t + (z - top) * self.inv_down;
            if down <= exit {
                return if down < ray.max_range { Walk::Hit(down) } else { Walk::Miss };
            }
            if exit >= t_end {
                return if exit >= ray.max_range { Walk::Miss } else { Walk::Passed };
            }
            self.t = exit;
            // Both boundaries at once (within a nanometre) when the ray passes a cell corner: a
            // sliver of the side cell that thin is no hit (nor would a real beam of some width see it).
            let corner = (self.next[0] - self.next[1]).abs() <= 1e-9 * (1.0 + exit);
            let (cross_x, cross_y) = (corner || self.next[0] < self.next[1], corner || self.next[0] > self.next[1]);
            let (mut ni, mut nj) = (self.i as isize, self.j as isize);
            if cross_x {
                self.next[0] += self.delta[0];
                ni += self.step[0];
            }
            if cross_y {
                self.next[1] += self.delta[1];
                nj += self.step[1];
            }
            // Negative indices wrap to huge ones, so one comparison per axis finds the border.
            if ni as usize >= cells || nj as usize >= cells {
                // A tiny push past the boundary so that the march sees the outside.
                return Walk::Resume(self.t + 1e-9 * (1.0 + self.t));
            }
            (self.i, self.j) = (ni as usize, nj as usize);
            if SKIP_BLOCKS {
                if ray.dir[2] >= 0.0 && ray.origin[2] + self.t * ray.dir[2] > ray.ceiling {
                    return Walk::Miss;
                }
                if (self.i / block_cells, self.j / block_cells) != block {
                    block = (self.i / block_cells, self.j / block_cells);
                    // Queried just inside the new cell, so that the block found is the new one.
                    let inside = self.t + 1e-9 * (1.0 + self.t);
                    let free = world.free_step_inv(ray.at(inside), ray.dir, ray.inv);
                    if free > cell {
                        return Walk::Resume(inside + free);
                    }
                }
            }
        }
    }
}

/// Sectors of bearing around a sensor in a [`Horizon`] (about 1° each; 720 cost the same, 1 440 more).
const HORIZON_SECTORS: usize = 360;
/// Rings per group in a [`Horizon`]'s quick pass.
const RING_GROUP: usize = 8;
/// Width of the rings of horizontal distance in a [`Horizon`] (m).
const HORIZON_RING_M: f64 = 1.0;

/// For many rays from one point (a scan): the highest column top in each sector of bearing and
/// ring of horizontal distance around it, from the world's finest pyramid blocks, kept as the
/// slope a ray needs to pass over each ring. A ray's bearing and slope are fixed, so wherever its
/// slope beats a ring's it cannot hit there, and a rising ray that beats every ring beyond is done.
/// Only the rings it cannot pass are walked cell by cell; the result is the same as [`ray_cast`]'s.
pub struct Horizon {
    origin: Vec3,
    max_range: f64,
    rings: usize,
    /// Sector-major, per (sector, ring): the slope (height gained per horizontal metre) above which
    /// a falling ray stays over every column of the ring, measured at the ring's far edge, rounded
    /// up. Beyond the world's border the ground is at most the border's highest.
    fall: Vec<f32>,
    /// The same for rising rays, measured at the ring's near edge.
    rise: Vec<f32>,
    /// Per (sector, ring): the largest `rise` from that ring outwards.
    rise_beyond: Vec<f32>,
    /// Per sector and group of [`RING_GROUP`] rings: the largest `fall` and `rise` in the group,
    /// so that a ray passes a whole group with one test.
    fall_group: Vec<f32>,
    rise_group: Vec<f32>,
    groups: usize,
}

/// A bearing-like angle in [0, 4) that grows monotonically with the true bearing (the "diamond
/// angle"), without trigonometry. Opposite directions differ by exactly 2.
fn diamond_angle(x: f64, y: f64) -> f64 {
    let d = x.abs() + y.abs();
    if d == 0.0 {
        return 0.0;
    }
    match (x >= 0.0, y >= 0.0) {
        (true, true) => y / d,
        (false, true) => 1.0 - x / d,
        (false, false) => 2.0 - y / d,
        (true, false) => 3.0 + x / d,
    }
}

fn sector_of(angle: f64) -> usize {
    ((angle * (HORIZON_SECTORS as f64 / 4.0)) as usize).min(HORIZON_SECTORS - 1)
}

impl Horizon {
    /// The horizon of a sensor at `origin` for rays up to `max_range` long.
    pub fn new(world: &World, origin: Vec3, max_range: f64) -> Horizon {
        let rings = ((max_range / HORIZON_RING_M).ceil() as usize).max(1);
        let (edge, blocks, block_top) = world.finest_blocks();
        let (size, outside) = (world.config.size_m, world.border_ground_max() as f32);
        let first = |c: f64| ((c - max_range) / edge).floor() as i64;
        let last = |c: f64| ((c + max_range) / edge).ceil() as i64;
        let (bi0, bi1) = (first(origin[0]), last(origin[0]));
        // Rows of blocks in one band per thread, each band raising its own copy of the tops; then
        // the copies' maximum (the same whatever the number of bands).
        let (bj0, bj1) = (first(origin[1]), last(origin[1]));
        let band = (bj1 - bj0).div_euclid(rayon::current_num_threads() as i64) + 1;
        let top = (0..rayon::current_num_threads() as i64)
            .into_par_iter()
            .map(|b| {
                let mut top = vec![f32::NEG_INFINITY; HORIZON_SECTORS * rings];
                for bj in bj0 + b * band..(bj0 + (b + 1) * band).min(bj1) {
                    for bi in bi0..bi1 {
                        let inside_world = bi >= 0 && bj >= 0 && (bi as usize) < blocks && (bj as usize) < blocks;
                        let (x0, y0) = (bi as f64 * edge, bj as f64 * edge);
                        let (x1, y1) = (x0 + edge, y0 + edge);
                        let height = if inside_world && x1 <= size && y1 <= size {
                            block_top[bj as usize * blocks + bi as usize]
                        } else if inside_world {
                            block_top[bj as usize * blocks + bi as usize].max(outside)
                        } else {
                            outside
                        };
                        raise_block(&mut top, rings, origin, max_range, [x0, x1, y0, y1], height);
                    }
                }
                top
            })
            .reduce_with(|mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a = a.max(*b));
                a
            })
            .unwrap_or_else(|| vec![f32::NEG_INFINITY; HORIZON_SECTORS * rings]);
        // Slopes from heights, in double precision: per ring the reciprocal of its far and near
        // edge's distance, and a margin of a part in a million upwards, which also covers the
        // rounding to single precision.
        let inv_far: Vec<f64> = (0..rings).map(|r| 1.0 / ((r + 1) as f64 * HORIZON_RING_M)).collect();
        let inv_near: Vec<f64> = (0..rings).map(|r| 1.0 / (r.max(1) as f64 * HORIZON_RING_M)).collect();
        let at_least = |v: f64| if v.is_finite() { (v + v.abs() * 1e-6 + 1e-9) as f32 } else { v as f32 };
        let mut fall = vec![0.0f32; top.len()];
        let mut rise = vec![0.0f32; top.len()];
        for ((top, fall), rise) in top.chunks(rings).zip(fall.chunks_mut(rings)).zip(rise.chunks_mut(rings)) {
            for r in 0..rings {
                let above = top[r] as f64 - origin[2];
                fall[r] = at_least(above * inv_far[r]);
                rise[r] = at_least(above * inv_near[r]);
            }
            // From the sensor itself (the near edge of ring 0) only the height counts.
            rise[0] = if (top[0] as f64) < origin[2] { f32::NEG_INFINITY } else { f32::INFINITY };
        }
        let mut rise_beyond = rise.clone();
        for sector in rise_beyond.chunks_mut(rings) {
            for r in (0..rings - 1).rev() {
                sector[r] = sector[r].max(sector[r + 1]);
            }
        }
        let groups = rings.div_ceil(RING_GROUP);
        let group_max = |need: &[f32]| -> Vec<f32> {
            need.chunks(rings)
                .flat_map(|sector| {
                    sector.chunks(RING_GROUP).map(|g| g.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)))
                })
                .collect()
        };
        let (fall_group, rise_group) = (group_max(&fall), group_max(&rise));
        Horizon { origin, max_range, rings, fall, rise, rise_beyond, fall_group, rise_group, groups }
    }

    /// Distance along `dir` (unit) from the horizon's origin to the first surface hit, if within
    /// its range: the same as [`ray_cast`].
    pub fn cast(&self, world: &World, dir: Vec3) -> Option<f64> {
        let ray = Ray::new(self.origin, dir, self.max_range, f64::INFINITY);
        let h = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        if h < 1e-9 {
            return march(world, &ray, 0.0);
        }
        let sector = sector_of(diamond_angle(dir[0], dir[1]));
        let row = sector * self.rings..;
        let slope = dir[2] / h;
        let need = if slope < 0.0 { &self.fall[row.clone()] } else { &self.rise[row.clone()] };
        let rise_beyond = &self.rise_beyond[row];
        let group_row = sector * self.groups..;
        let group = if slope < 0.0 { &self.fall_group[group_row] } else { &self.rise_group[group_row] };
        let passes = |r: usize| slope > need[r] as f64;
        // Distance along the ray per horizontal metre.
        let per_m = 1.0 / h;
        let rings = ((self.max_range * h / HORIZON_RING_M).ceil() as usize).min(self.rings);
        // Where the ray is in the current run of rings that cannot be passed: walking the world's
        // cells, or stepping over the ground outside it.
        enum Along {
            Cells(CellWalk),
            Outside(f64),
        }
        let start = |t: f64| {
            let p = ray.at(t);
            match world.column(p[0], p[1]) {
                Some((i, j, _)) => Along::Cells(CellWalk::new(world, &ray, t, i, j)),
                None => Along::Outside(t),
            }
        };
        let mut along: Option<Along> = None;
        let mut r = 0;
        while r < rings {
            if along.is_none() && r % RING_GROUP == 0 && slope > group[r / RING_GROUP] as f64 {
                r += RING_GROUP;
                continue;
            }
            if passes(r) {
                along = None;
                r += 1;
                continue;
            }
            if along.is_none() {
                if slope >= 0.0 && slope > rise_beyond[r] as f64 {
                    return None;
                }
                along = Some(start(r as f64 * HORIZON_RING_M * per_m));
            }
            let t1 = ((r + 1) as f64 * HORIZON_RING_M * per_m).min(self.max_range);
            loop {
                match along.as_mut() {
                    Some(Along::Cells(walk)) => match walk.run::<false>(world, &ray, t1) {
                        Walk::Hit(t) => return Some(t),
                        Walk::Miss => return None,
                        Walk::Passed => break,
                        Walk::Resume(t) => along = Some(Along::Outside(t)),
                    },
                    Some(Along::Outside(t)) => {
                        let next = match outside_step(world, &ray, *t) {
                            Ok(next) if next < self.max_range => next,
                            Ok(_) => return None,
                            Err(hit) => return hit,
                        };
                        along = Some(start(next));
                        if next >= t1 {
                            break;
                        }
                    }
                    None => break,
                }
            }
            r += 1;
        }
        None
    }
}

/// Raises the tops of the (sector, ring) pairs that the block `[x0, x1] × [y0, y1]` touches, as
/// seen from `origin`, to `height`.
fn raise_block(top: &mut [f32], rings: usize, origin: Vec3, max_range: f64, block: [f64; 4], height: f32) {
    let [x0, x1, y0, y1] = block;
    let (dx0, dx1, dy0, dy1) = (x0 - origin[0], x1 - origin[0], y0 - origin[1], y1 - origin[1]);
    // Nearest and farthest horizontal distance of the block from the sensor, a little widened.
    let near = [dx0.max(-dx1).max(0.0), dy0.max(-dy1).max(0.0)];
    let near = (near[0] * near[0] + near[1] * near[1]).sqrt() - 1e-6;
    if near >= max_range {
        return;
    }
    let far = [dx0.abs().max(dx1.abs()), dy0.abs().max(dy1.abs())];
    let far = (far[0] * far[0] + far[1] * far[1]).sqrt() + 1e-6;
    let (r0, r1) = ((near.max(0.0) / HORIZON_RING_M) as usize, ((far / HORIZON_RING_M) as usize).min(rings - 1));
    let mut raise = |sector: usize| {
        for t in &mut top[sector * rings + r0..=sector * rings + r1] {
            *t = t.max(height);
        }
    };
    if near <= 0.0 {
        // The block holds the sensor (or nearly): every bearing.
        (0..HORIZON_SECTORS).for_each(&mut raise);
        return;
    }
    // The block spans less than a half turn, between the bearings of its corners.
    const EPS: f64 = 1e-9;
    let n = HORIZON_SECTORS as isize;
    let corners = [(dx0, dy0), (dx1, dy0), (dx0, dy1), (dx1, dy1)].map(|(x, y)| diamond_angle(x, y));
    let (lo, hi) = corners.iter().fold((4.0f64, 0.0f64), |(lo, hi), &a| (lo.min(a), hi.max(a)));
    let (from, to) = if hi - lo > 2.0 {
        // Across the +x axis, where the angle wraps from 4 to 0.
        let small = corners.iter().filter(|&&a| a < 2.0).fold(0.0f64, |m, &a| m.max(a));
        let large = corners.iter().filter(|&&a| a >= 2.0).fold(4.0f64, |m, &a| m.min(a));
        (sector_of(large - EPS) as isize, sector_of(small + EPS) as isize + n)
    } else {
        (sector_of((lo - EPS).max(0.0)) as isize, sector_of(hi + EPS) as isize)
    };
    for s in from..=to {
        raise(if s >= n { s - n } else { s } as usize);
    }
}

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
pub fn scan(world: &World, config: &LidarConfig, world_from_lidar: &Rigid, noise_seed: u64) -> Vec<[f32; 3]> {
    scan_directions(world, config, &beam_directions(config), world_from_lidar, noise_seed)
}

/// A scan over precomputed `directions` (see [`beam_directions`]).
pub fn scan_directions(
    world: &World,
    config: &LidarConfig,
    directions: &[Vec3],
    world_from_lidar: &Rigid,
    noise_seed: u64,
) -> Vec<[f32; 3]> {
    let horizon = Horizon::new(world, world_from_lidar.translation, config.max_range_m);
    directions
        .par_iter()
        .enumerate()
        .filter_map(|(i, local)| {
            let range = horizon.cast(world, world_from_lidar.rotate(*local))?;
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
    world_from_camera: &Rigid,
    noise_seed: u64,
) -> Vec<[f32; 3]> {
    let k = camera.intrinsics();
    let horizon = Horizon::new(world, world_from_camera.translation, depth.max_range_m);
    let (sx, sy) = (k.width as f64 / depth.width as f64, k.height as f64 / depth.height as f64);
    (0..depth.width * depth.height)
        .into_par_iter()
        .filter_map(|i| {
            // Depth pixel centres on the camera's image, corners at integers (as the rasteriser's).
            let (u, v) = (((i % depth.width) as f64 + 0.5) * sx, ((i / depth.width) as f64 + 0.5) * sy);
            let ray = [(u - (k.cx + 0.5)) / k.fx, (v - (k.cy + 0.5)) / k.fy, 1.0];
            let n = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
            let local = [ray[0] / n, ray[1] / n, ray[2] / n];
            let range = horizon.cast(world, world_from_camera.rotate(local))?;
            let r = range + depth.noise_per_m2 * range * range * hash_noise(noise_seed, i);
            Some([(r * local[0]) as f32, (r * local[1]) as f32, (r * local[2]) as f32])
        })
        .collect()
}
