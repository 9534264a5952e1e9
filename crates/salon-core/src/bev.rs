//! Bird's-eye-view fusion of descriptors-on-points into the grid map.
//!
//! Each scan is rasterised to a per-cell mean, then blended into the map with
//! the reference's rule (§1.2 step 8), `ema` being the weight of the new scan:
//!
//! `fused = (ema·new·k_new + (1−ema)·old·k_old) / (ema·k_new + (1−ema)·k_old)`
//!
//! so cells known in one map only take that map's value. Cells persist until
//! they scroll out, or, if `max_age_s > 0`, until they go unobserved that long.

use crate::error::{check_finite, check_unit_interval, CoreError, Result};
use crate::grid_map::{CellRegion, GridMap};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Cell edge in metres. Reference ATV: 0.2.
    pub resolution_m: f64,
    /// Map edge in metres (square). Reference ATV: 50.
    pub length_m: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig { resolution_m: 0.2, length_m: 50.0 }
    }
}

impl MapConfig {
    pub fn cells_per_side(&self) -> Result<usize> {
        crate::error::check_positive("map.resolution_m", self.resolution_m)?;
        crate::error::check_positive("map.length_m", self.length_m)?;
        let n = (self.length_m / self.resolution_m).round();
        if !(1.0..=MAX_CELLS_PER_SIDE as f64).contains(&n) {
            return Err(CoreError::config(
                "map.length_m",
                format!(
                    "gives {n} cells per side; the limit is {MAX_CELLS_PER_SIDE} (each cell holds k + 3 \
                     floats in every map, so a larger grid needs gigabytes)"
                ),
            ));
        }
        Ok(n as usize)
    }
}

/// The largest map a configuration may ask for, in cells per side (4096² cells of 11 floats
/// are 740 MB; the ATV's reference map is 250).
pub const MAX_CELLS_PER_SIDE: usize = 4096;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Weight of the new scan in the EMA. Reference: ATV 0.15, wheelchair 0.2, ANYmal 0.4.
    pub ema_new_weight: f64,
    /// Forget a cell not re-observed for this long (seconds); 0 keeps cells until they scroll out (reference).
    pub max_age_s: f64,
    /// Points higher than this above the robot base are ignored (metres). Reference: 10 (ANYmal 1.5).
    pub max_point_height_m: f64,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig { ema_new_weight: 0.15, max_age_s: 0.0, max_point_height_m: 10.0 }
    }
}

impl FusionConfig {
    pub fn validate(&self) -> Result<()> {
        check_unit_interval("fusion.ema_new_weight", self.ema_new_weight)?;
        if self.ema_new_weight == 0.0 {
            return Err(CoreError::config("fusion.ema_new_weight", "0 would never take in a scan"));
        }
        if !(self.max_age_s >= 0.0 && self.max_age_s.is_finite()) {
            return Err(CoreError::config("fusion.max_age_s", "must be ≥ 0"));
        }
        Ok(())
    }
}

pub const KNOWN_LAYER: &str = "known";
pub const ELEVATION_LAYER: &str = "elevation";
pub const LAST_SEEN_LAYER: &str = "last_seen_s";
/// The highest and the lowest point height (m) any scan put in a cell (NaN before one did): the
/// height span of what stands on it, for the tall-obstacle mask ([`crate::maps::MapsConfig::obstacle_step_m`]).
pub const TOP_LAYER: &str = "top_z";
pub const BOTTOM_LAYER: &str = "bottom_z";
/// The height spread (m) of one scan's points in a cell, highest minus lowest, fused over scans
/// as the descriptors are (NaN before a scan): a relief free of the odometry's drift between
/// scans, which `top_z − bottom_z` (kept forever) is not.
pub const SCAN_RELIEF_LAYER: &str = "scan_relief_m";

/// The descriptor map: layers `d0..d{k−1}`, `known` (0 or 1), `elevation`, `last_seen_s`,
/// `top_z`, `bottom_z`, `scan_relief_m`.
#[derive(Debug, Clone)]
pub struct BevMap {
    grid: GridMap,
    k: usize,
    config: FusionConfig,
    // Scratch reused across scans: per-cell sums and counts of the current scan.
    sums: Vec<f64>,
    height_sums: Vec<f64>,
    scan_top: Vec<f32>,
    scan_bottom: Vec<f32>,
    counts: Vec<u32>,
}

impl BevMap {
    pub fn new(map: &MapConfig, fusion: &FusionConfig, k: usize, centre: [f64; 2]) -> Result<BevMap> {
        fusion.validate()?;
        if k == 0 {
            return Err(CoreError::config("codebook.k", "descriptor length must be at least 1"));
        }
        let n = map.cells_per_side()?;
        let mut grid = GridMap::new(map.resolution_m, n, n, centre)?;
        for c in 0..k {
            grid.add_layer(&format!("d{c}"), 0.0);
        }
        grid.add_layer(KNOWN_LAYER, 0.0);
        grid.add_layer(ELEVATION_LAYER, f32::NAN);
        grid.add_layer(LAST_SEEN_LAYER, f32::NEG_INFINITY);
        grid.add_layer(TOP_LAYER, f32::NAN);
        grid.add_layer(BOTTOM_LAYER, f32::NAN);
        grid.add_layer(SCAN_RELIEF_LAYER, f32::NAN);
        let cells = grid.cell_count();
        Ok(BevMap {
            grid,
            k,
            config: fusion.clone(),
            sums: vec![0.0; cells * k],
            height_sums: vec![0.0; cells],
            scan_top: vec![f32::NEG_INFINITY; cells],
            scan_bottom: vec![f32::INFINITY; cells],
            counts: vec![0; cells],
        })
    }

    pub fn grid(&self) -> &GridMap {
        &self.grid
    }
    pub fn descriptor_len(&self) -> usize {
        self.k
    }
    fn known_layer(&self) -> usize {
        self.k
    }

    pub fn move_to(&mut self, position: [f64; 2]) -> Result<Vec<CellRegion>> {
        self.grid.move_to(position)
    }

    pub fn is_known(&self, cell: [usize; 2]) -> bool {
        self.grid.get(self.known_layer(), cell) > 0.5
    }

    /// The descriptor of a known cell.
    pub fn descriptor_at(&self, cell: [usize; 2]) -> Option<Vec<f32>> {
        if !self.is_known(cell) {
            return None;
        }
        Some((0..self.k).map(|c| self.grid.get(c, cell)).collect())
    }

    /// Fuses one scan: `points_in_world` (x, y, z) with `descriptors` (`n × k`).
    /// `base_height_m` is the robot base height, for the point-height filter.
    /// Returns how many points landed in the map.
    pub fn fuse(
        &mut self,
        stamp_s: f64,
        points_in_world: &[[f64; 3]],
        descriptors: &[f32],
        base_height_m: f64,
    ) -> Result<usize> {
        if descriptors.len() != points_in_world.len() * self.k {
            return Err(CoreError::Dimension {
                what: "descriptors for the points (n × k)".into(),
                expected: points_in_world.len() * self.k,
                got: descriptors.len(),
            });
        }
        check_finite("point descriptors", descriptors.iter().map(|&x| x as f64))?;
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.height_sums.iter_mut().for_each(|s| *s = 0.0);
        self.scan_top.iter_mut().for_each(|s| *s = f32::NEG_INFINITY);
        self.scan_bottom.iter_mut().for_each(|s| *s = f32::INFINITY);
        self.counts.iter_mut().for_each(|c| *c = 0);
        let mut used = 0;
        for (p, d) in points_in_world.iter().zip(descriptors.chunks_exact(self.k)) {
            if !p[2].is_finite() || p[2] - base_height_m > self.config.max_point_height_m {
                continue;
            }
            let Some(cell) = self.grid.cell_of([p[0], p[1]]) else { continue };
            let b = self.grid.buffer_index(cell);
            for (s, &x) in self.sums[b * self.k..(b + 1) * self.k].iter_mut().zip(d) {
                *s += x as f64;
            }
            self.height_sums[b] += p[2];
            self.scan_top[b] = self.scan_top[b].max(p[2] as f32);
            self.scan_bottom[b] = self.scan_bottom[b].min(p[2] as f32);
            self.counts[b] += 1;
            used += 1;
        }
        let ema = self.config.ema_new_weight as f32;
        let known = self.known_layer();
        for b in 0..self.counts.len() {
            if self.counts[b] == 0 {
                continue;
            }
            let n = self.counts[b] as f64;
            let was_known = self.grid.raw(known)[b] > 0.5;
            for c in 0..self.k {
                let new = (self.sums[b * self.k + c] / n) as f32;
                let layer = self.grid.raw_mut(c);
                layer[b] = if was_known { ema * new + (1.0 - ema) * layer[b] } else { new };
            }
            let height = (self.height_sums[b] / n) as f32;
            let elevation = self.grid.raw_mut(known + 1);
            elevation[b] = if was_known { ema * height + (1.0 - ema) * elevation[b] } else { height };
            self.grid.raw_mut(known)[b] = 1.0;
            self.grid.raw_mut(known + 2)[b] = stamp_s as f32;
            // f32::max and min take the other value over NaN (a cell's first scan).
            let top = self.grid.raw_mut(known + 3);
            top[b] = top[b].max(self.scan_top[b]);
            let bottom = self.grid.raw_mut(known + 4);
            bottom[b] = bottom[b].min(self.scan_bottom[b]);
            let spread = self.scan_top[b] - self.scan_bottom[b];
            let relief = self.grid.raw_mut(known + 5);
            relief[b] =
                if was_known && relief[b].is_finite() { ema * spread + (1.0 - ema) * relief[b] } else { spread };
        }
        if self.config.max_age_s > 0.0 {
            self.forget_older_than(stamp_s - self.config.max_age_s);
        }
        Ok(used)
    }

    fn forget_older_than(&mut self, limit_s: f64) {
        let known = self.known_layer();
        for b in 0..self.grid.cell_count() {
            if self.grid.raw(known)[b] > 0.5 && (self.grid.raw(known + 2)[b] as f64) < limit_s {
                for c in 0..self.k {
                    self.grid.raw_mut(c)[b] = 0.0;
                }
                self.grid.raw_mut(known)[b] = 0.0;
                self.grid.raw_mut(known + 1)[b] = f32::NAN;
                self.grid.raw_mut(known + 3)[b] = f32::NAN;
                self.grid.raw_mut(known + 4)[b] = f32::NAN;
                self.grid.raw_mut(known + 5)[b] = f32::NAN;
            }
        }
    }

    /// All known cells, in map order, with their descriptors flattened (`n × k`).
    pub fn known_cells(&self) -> (Vec<[usize; 2]>, Vec<f32>) {
        let [nx, ny] = self.grid.size();
        let mut cells = vec![];
        let mut descriptors = vec![];
        for j in 0..ny {
            for i in 0..nx {
                if self.is_known([i, j]) {
                    cells.push([i, j]);
                    descriptors.extend((0..self.k).map(|c| self.grid.get(c, [i, j])));
                }
            }
        }
        (cells, descriptors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> BevMap {
        BevMap::new(&MapConfig { resolution_m: 1.0, length_m: 10.0 }, &FusionConfig::default(), 2, [0.0, 0.0]).unwrap()
    }

    #[test]
    fn first_scan_takes_the_per_cell_mean() {
        let mut m = map();
        let pts = [[0.2, 0.2, 0.0], [0.7, 0.9, 1.0], [3.5, 3.5, 0.0]];
        let d = [1.0, 2.0, 3.0, 4.0, 9.0, 9.0];
        assert_eq!(m.fuse(0.0, &pts, &d, 0.0).unwrap(), 3);
        let c = m.grid().cell_of([0.5, 0.5]).unwrap();
        assert_eq!(m.descriptor_at(c).unwrap(), vec![2.0, 3.0]);
        assert_eq!(m.grid().get(m.grid().layer_index(ELEVATION_LAYER).unwrap(), c), 0.5);
        assert!(m.descriptor_at(m.grid().cell_of([-2.5, 0.5]).unwrap()).is_none());
    }

    #[test]
    fn known_cells_blend_with_the_new_scan_weight() {
        let mut m = map();
        m.fuse(0.0, &[[0.5, 0.5, 0.0]], &[10.0, 0.0], 0.0).unwrap();
        m.fuse(0.1, &[[0.5, 0.5, 0.0], [1.5, 0.5, 0.0]], &[0.0, 10.0, 4.0, 4.0], 0.0).unwrap();
        let c = m.grid().cell_of([0.5, 0.5]).unwrap();
        let d = m.descriptor_at(c).unwrap();
        // 0.15 · new + 0.85 · old
        assert!((d[0] - 8.5).abs() < 1e-5 && (d[1] - 1.5).abs() < 1e-5, "{d:?}");
        // A cell known only in the new scan takes its value unchanged.
        assert_eq!(m.descriptor_at(m.grid().cell_of([1.5, 0.5]).unwrap()).unwrap(), vec![4.0, 4.0]);
    }

    #[test]
    fn cells_persist_until_they_scroll_out_or_age_out() {
        let mut m = map();
        m.fuse(0.0, &[[0.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        m.move_to([3.0, 0.0]).unwrap();
        assert!(m.descriptor_at(m.grid().cell_of([0.5, 0.5]).unwrap()).is_some());
        m.move_to([30.0, 0.0]).unwrap();
        assert_eq!(m.known_cells().0.len(), 0);

        let fusion = FusionConfig { max_age_s: 1.0, ..Default::default() };
        let mut aging = BevMap::new(&MapConfig { resolution_m: 1.0, length_m: 10.0 }, &fusion, 2, [0.0, 0.0]).unwrap();
        aging.fuse(0.0, &[[0.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        aging.fuse(0.5, &[[2.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        assert_eq!(aging.known_cells().0.len(), 2);
        aging.fuse(1.2, &[[2.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        assert_eq!(aging.known_cells().0.len(), 1);
    }

    #[test]
    fn a_cell_keeps_the_highest_and_lowest_point_of_every_scan() {
        let mut m = map();
        let (top, bottom) = (m.grid().layer_index(TOP_LAYER).unwrap(), m.grid().layer_index(BOTTOM_LAYER).unwrap());
        let c = m.grid().cell_of([0.5, 0.5]).unwrap();
        assert!(m.grid().get(top, c).is_nan());
        m.fuse(0.0, &[[0.5, 0.5, 0.2], [0.6, 0.6, 3.0]], &[1.0; 4], 0.0).unwrap();
        m.fuse(0.1, &[[0.5, 0.5, -0.1], [0.6, 0.6, 1.0]], &[1.0; 4], 0.0).unwrap();
        assert_eq!((m.grid().get(top, c), m.grid().get(bottom, c)), (3.0, -0.1));
        let fusion = FusionConfig { max_age_s: 1.0, ..Default::default() };
        let mut aging = BevMap::new(&MapConfig { resolution_m: 1.0, length_m: 10.0 }, &fusion, 2, [0.0, 0.0]).unwrap();
        aging.fuse(0.0, &[[0.5, 0.5, 3.0]], &[1.0, 1.0], 0.0).unwrap();
        aging.fuse(2.0, &[[2.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        assert!(aging.grid().get(top, c).is_nan() && aging.grid().get(bottom, c).is_nan());
    }

    #[test]
    fn a_cell_s_scan_relief_is_each_scan_s_spread_fused_as_the_descriptors() {
        let mut m = map();
        let relief = m.grid().layer_index(SCAN_RELIEF_LAYER).unwrap();
        let c = m.grid().cell_of([0.5, 0.5]).unwrap();
        assert!(m.grid().get(relief, c).is_nan());
        // A spread of 0.3 m, then one of 0.1 m a metre higher (drift): the EMA of the spreads,
        // where the kept-forever heights span 1.3 m.
        m.fuse(0.0, &[[0.5, 0.5, 0.0], [0.6, 0.6, 0.3]], &[1.0; 4], 0.0).unwrap();
        assert!((m.grid().get(relief, c) - 0.3).abs() < 1e-6);
        m.fuse(0.1, &[[0.5, 0.5, 1.2], [0.6, 0.6, 1.3]], &[1.0; 4], 0.0).unwrap();
        let ema = FusionConfig::default().ema_new_weight as f32;
        let want = ema * 0.1 + (1.0 - ema) * 0.3;
        assert!((m.grid().get(relief, c) - want).abs() < 1e-6, "{} vs {want}", m.grid().get(relief, c));
        let top = m.grid().layer_index(TOP_LAYER).unwrap();
        assert!((m.grid().get(top, c) - 1.3).abs() < 1e-6);
    }

    #[test]
    fn bad_scans_are_refused_without_touching_the_map() {
        let mut m = map();
        m.fuse(0.0, &[[0.5, 0.5, 0.0]], &[1.0, 1.0], 0.0).unwrap();
        assert!(m.fuse(0.1, &[[0.5, 0.5, 0.0]], &[1.0], 0.0).is_err());
        assert!(m.fuse(0.1, &[[0.5, 0.5, 0.0]], &[f32::NAN, 1.0], 0.0).is_err());
        assert_eq!(m.descriptor_at(m.grid().cell_of([0.5, 0.5]).unwrap()).unwrap(), vec![1.0, 1.0]);
        // Points too high above the base and points outside are ignored.
        assert_eq!(m.fuse(0.2, &[[0.5, 0.5, 50.0], [100.0, 0.0, 0.0]], &[0.0; 4], 0.0).unwrap(), 0);
    }
}
