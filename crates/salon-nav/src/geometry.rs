//! The geometric baseline (the paper's "Geometry": the ALTER training cost):
//! lidar points are binned into a robot-centred height map, and each cell's
//! cost comes from the slope, the step height and the (non-)planarity of its
//! neighbourhood; its speed limit falls with the non-planarity. It sees shape
//! only, so it takes tall grass for a wall and rough gravel for pavement.

use crate::error::{non_negative, positive, Result};
use crate::nav_map::{CellValue, NavMap};
use salon_core::grid_map::GridMap;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryConfig {
    /// Cells are costed over a square of `2 · neighbourhood_cells + 1` cells a side.
    pub neighbourhood_cells: usize,
    /// Cost terms: each feature is divided by its scale, weighted and summed, then clipped to [0, 1].
    pub slope_scale_rad: f64,
    pub slope_weight: f64,
    pub step_scale_m: f64,
    pub step_weight: f64,
    /// RMS residual of the neighbourhood's plane fit.
    pub residual_scale_m: f64,
    pub residual_weight: f64,
    /// A step higher than this, or a slope steeper, is lethal.
    pub lethal_step_m: f64,
    pub lethal_slope_rad: f64,
    /// Speed limit: `max_speed · (1 − min(1, residual / residual_scale))`, at least `min_speed`.
    pub max_speed_mps: f64,
    pub min_speed_mps: f64,
    /// Cost and speed limit of cells without points.
    pub unknown_cost: f64,
    pub unknown_speed_mps: f64,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig {
            neighbourhood_cells: 1,
            slope_scale_rad: 0.35,
            slope_weight: 0.4,
            step_scale_m: 1.0,
            step_weight: 0.4,
            residual_scale_m: 0.1,
            residual_weight: 0.2,
            lethal_step_m: 1.5,
            lethal_slope_rad: 1.0,
            max_speed_mps: 6.0,
            min_speed_mps: 1.0,
            unknown_cost: 0.1,
            unknown_speed_mps: 5.0,
        }
    }
}

impl GeometryConfig {
    pub fn validate(&self) -> Result<()> {
        for (f, v) in [
            ("geometry.slope_scale_rad", self.slope_scale_rad),
            ("geometry.step_scale_m", self.step_scale_m),
            ("geometry.residual_scale_m", self.residual_scale_m),
            ("geometry.lethal_step_m", self.lethal_step_m),
            ("geometry.lethal_slope_rad", self.lethal_slope_rad),
            ("geometry.max_speed_mps", self.max_speed_mps),
        ] {
            positive(f, v)?;
        }
        for (f, v) in [
            ("geometry.slope_weight", self.slope_weight),
            ("geometry.step_weight", self.step_weight),
            ("geometry.residual_weight", self.residual_weight),
            ("geometry.min_speed_mps", self.min_speed_mps),
            ("geometry.unknown_cost", self.unknown_cost),
            ("geometry.unknown_speed_mps", self.unknown_speed_mps),
        ] {
            non_negative(f, v)?;
        }
        Ok(())
    }
}

const COUNT: usize = 0;
const SUM: usize = 1;
const MAX: usize = 2;
const MIN: usize = 3;

/// Per-cell point statistics (count, sum, max and min of z) in a scrolling grid.
pub struct HeightMap {
    grid: GridMap,
    config: GeometryConfig,
}

impl HeightMap {
    pub fn new(resolution_m: f64, size_cells: usize, config: GeometryConfig) -> Result<HeightMap> {
        config.validate()?;
        let mut grid = GridMap::new(resolution_m, size_cells, size_cells, [0.0, 0.0])?;
        grid.add_layer("count", 0.0);
        grid.add_layer("sum_z", 0.0);
        grid.add_layer("max_z", f32::NEG_INFINITY);
        grid.add_layer("min_z", f32::INFINITY);
        Ok(HeightMap { grid, config })
    }

    /// Cells along x and y.
    pub fn size(&self) -> [usize; 2] {
        self.grid.size()
    }

    /// The map-frame centre of a cell.
    pub fn cell_centre(&self, cell: [usize; 2]) -> [f64; 2] {
        self.grid.cell_centre(cell)
    }

    /// Re-centres on the robot; cells that scroll in are emptied.
    pub fn move_to(&mut self, position: [f64; 2]) -> Result<()> {
        self.grid.move_to(position)?;
        Ok(())
    }

    /// Adds world-frame points; non-finite ones and those outside the map are skipped.
    /// Returns how many were added.
    pub fn add_points(&mut self, points_in_world: &[[f64; 3]]) -> usize {
        let mut added = 0;
        for p in points_in_world {
            if !p.iter().all(|v| v.is_finite()) {
                continue;
            }
            let Some(cell) = self.grid.cell_of([p[0], p[1]]) else { continue };
            let z = p[2] as f32;
            let count = self.grid.get(COUNT, cell);
            self.grid.set(COUNT, cell, count + 1.0);
            let sum = self.grid.get(SUM, cell);
            self.grid.set(SUM, cell, sum + z);
            let max = self.grid.get(MAX, cell);
            self.grid.set(MAX, cell, max.max(z));
            let min = self.grid.get(MIN, cell);
            self.grid.set(MIN, cell, min.min(z));
            added += 1;
        }
        added
    }

    /// Slope (rad), step height (m) and plane-fit RMS residual (m) of a cell's neighbourhood,
    /// or `None` when fewer than three cells there have points.
    pub fn features(&self, cell: [usize; 2]) -> Option<[f64; 3]> {
        let [nx, ny] = self.grid.size();
        let r = self.config.neighbourhood_cells as i64;
        let res = self.grid.resolution_m();
        let mut pts = vec![];
        let (mut top, mut bottom) = (f64::NEG_INFINITY, f64::INFINITY);
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (cell[0] as i64 + di, cell[1] as i64 + dj);
                if i < 0 || j < 0 || i >= nx as i64 || j >= ny as i64 {
                    continue;
                }
                let c = [i as usize, j as usize];
                let n = self.grid.get(COUNT, c);
                if n < 1.0 {
                    continue;
                }
                let mean = (self.grid.get(SUM, c) / n) as f64;
                pts.push([di as f64 * res, dj as f64 * res, mean]);
                top = top.max(self.grid.get(MAX, c) as f64);
                bottom = bottom.min(self.grid.get(MIN, c) as f64);
            }
        }
        if pts.len() < 3 {
            return None;
        }
        // Least-squares plane z = a·x + b·y + c through the cell means.
        let n = pts.len() as f64;
        let mean: [f64; 3] = std::array::from_fn(|k| pts.iter().map(|p| p[k]).sum::<f64>() / n);
        let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in &pts {
            let (x, y, z) = (p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]);
            sxx += x * x;
            sxy += x * y;
            syy += y * y;
            sxz += x * z;
            syz += y * z;
        }
        let det = sxx * syy - sxy * sxy;
        let (a, b) =
            if det.abs() > 1e-12 { ((sxz * syy - syz * sxy) / det, (syz * sxx - sxz * sxy) / det) } else { (0.0, 0.0) };
        let residual = (pts
            .iter()
            .map(|p| {
                let e = p[2] - mean[2] - a * (p[0] - mean[0]) - b * (p[1] - mean[1]);
                e * e
            })
            .sum::<f64>()
            / n)
            .sqrt();
        Some([a.hypot(b).atan(), top - bottom, residual])
    }

    /// World position of a cell's centre.
    pub fn centre(&self, cell: [usize; 2]) -> [f64; 2] {
        self.grid.cell_centre(cell)
    }

    /// What the geometric baseline makes of one cell.
    pub fn cell_value(&self, cell: [usize; 2]) -> CellValue {
        let c = &self.config;
        let Some([slope, step, residual]) = self.features(cell) else {
            return CellValue::flat(c.unknown_cost, c.unknown_speed_mps);
        };
        let cost = (c.slope_weight * slope / c.slope_scale_rad
            + c.step_weight * step / c.step_scale_m
            + c.residual_weight * residual / c.residual_scale_m)
            .clamp(0.0, 1.0);
        let speed = (c.max_speed_mps * (1.0 - (residual / c.residual_scale_m).min(1.0))).max(c.min_speed_mps);
        CellValue { lethal: step > c.lethal_step_m || slope > c.lethal_slope_rad, ..CellValue::flat(cost, speed) }
    }

    /// The whole map for the planner (the same cost at every speed).
    pub fn nav_map(&self, cost_speeds_mps: [f64; 2]) -> Result<NavMap> {
        let c = &self.config;
        let unknown = CellValue::flat(c.unknown_cost, c.unknown_speed_mps);
        let size = self.grid.size();
        let mut map =
            NavMap::new(size, self.grid.resolution_m(), self.grid.origin_m(), cost_speeds_mps, unknown, unknown)?;
        for j in 0..size[1] {
            for i in 0..size[0] {
                map.set([i, j], self.cell_value([i, j]))?;
            }
        }
        Ok(map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn surface(h: impl Fn(f64, f64) -> f64) -> HeightMap {
        let mut m = HeightMap::new(0.5, 40, GeometryConfig::default()).unwrap();
        let mut pts = vec![];
        for a in 0..200 {
            for b in 0..200 {
                let (x, y) = (-10.0 + a as f64 * 0.1, -10.0 + b as f64 * 0.1);
                pts.push([x, y, h(x, y)]);
            }
        }
        assert_eq!(m.add_points(&pts), pts.len());
        m
    }

    #[test]
    fn a_tilted_plane_has_its_slope_and_no_residual() {
        let m = surface(|x, _| 0.2 * x);
        let [slope, step, residual] = m.features([20, 20]).unwrap();
        assert!((slope - 0.2f64.atan()).abs() < 1e-3, "{slope}");
        // Three cells of 0.5 m along x at 0.2 m/m, plus the spread inside each cell.
        assert!((step - 0.2 * 1.5).abs() < 0.03, "{step}");
        assert!(residual < 1e-3);
        let v = m.cell_value([20, 20]);
        assert!(!v.lethal && v.cost_low > 0.2);
    }

    #[test]
    fn a_post_is_lethal_and_flat_ground_is_cheap_and_fast() {
        // A 2 m post: a step of 2 m, above the 1.5 m lethal step.
        let m = surface(|x, y| if x.hypot(y) < 0.3 { 2.0 } else { 0.0 });
        assert!(m.cell_value([20, 20]).lethal);
        let far = m.cell_value([5, 5]);
        assert!(!far.lethal && far.cost_low < 1e-6 && (far.speed_limit_mps - 6.0).abs() < 1e-6);
        // Cells without points take the unknown values.
        let empty = HeightMap::new(0.5, 10, GeometryConfig::default()).unwrap();
        assert_eq!(empty.cell_value([3, 3]).cost_low, 0.1);
        assert!(empty.nav_map([1.0, 2.0]).is_ok());
    }
}

#[cfg(test)]
mod moving_tests {
    use super::*;

    #[test]
    fn flat_ground_stays_flat_while_the_map_scrolls() {
        let mut m = HeightMap::new(0.5, 40, GeometryConfig::default()).unwrap();
        for k in 0..60 {
            let c = [0.37 * k as f64, 0.29 * k as f64];
            m.move_to(c).unwrap();
            let mut pts = vec![];
            for a in -40..40 {
                for b in -40..40 {
                    pts.push([c[0] + a as f64 * 0.23, c[1] + b as f64 * 0.23, 0.0]);
                }
            }
            m.add_points(&pts);
        }
        let mut worst = 0.0f64;
        for j in 0..40 {
            for i in 0..40 {
                if let Some([_, step, _]) = m.features([i, j]) {
                    worst = worst.max(step);
                }
            }
        }
        assert!(worst < 1e-6, "a flat plane shows a step of {worst} m");
    }
}
