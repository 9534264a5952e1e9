//! The map a planner drives on: per cell, the cost at two speeds (linearly
//! interpolated in between, held outside), the speed limit, and whether the
//! cell is lethal. The four values of a cell sit together so that one
//! footprint lookup touches one cache line.

use crate::error::{config_error, positive, NavError, Result};

/// What the planner knows of one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellValue {
    /// Cost at the map's low and high speeds (`cost_speeds_mps`).
    pub cost_low: f32,
    pub cost_high: f32,
    /// The fastest speed at which the cell stays within the tolerated roughness (m/s).
    pub speed_limit_mps: f32,
    pub lethal: bool,
}

impl CellValue {
    /// A non-lethal cell with the same cost at every speed.
    pub fn flat(cost: f64, speed_limit_mps: f64) -> CellValue {
        CellValue {
            cost_low: cost as f32,
            cost_high: cost as f32,
            speed_limit_mps: speed_limit_mps as f32,
            lethal: false,
        }
    }

    fn packed(&self) -> [f32; 4] {
        [self.cost_low, self.cost_high, self.speed_limit_mps, if self.lethal { 1.0 } else { 0.0 }]
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct NavMap {
    size: [usize; 2],
    resolution_m: f32,
    inv_resolution: f32,
    /// World position of the lower-left corner of cell [0, 0].
    origin_m: [f32; 2],
    cost_speeds_mps: [f32; 2],
    /// 1 / (high − low), or 0 when the two speeds coincide.
    inv_speed_span: f32,
    /// `[cost_low, cost_high, speed_limit, lethal]` per cell, row-major (`j · size_x + i`),
    /// then one more entry: what lies outside the map.
    cells: Vec<[f32; 4]>,
}

impl NavMap {
    /// A map filled with `fill`; cells outside it read as `outside`.
    pub fn new(
        size: [usize; 2],
        resolution_m: f64,
        origin_m: [f64; 2],
        cost_speeds_mps: [f64; 2],
        fill: CellValue,
        outside: CellValue,
    ) -> Result<NavMap> {
        positive("nav_map.resolution_m", resolution_m)?;
        if size[0] == 0 || size[1] == 0 || size[0] > 1 << 24 || size[1] > 1 << 24 {
            return Err(config_error("nav_map.size", "must be at least 1 × 1 and at most 2²⁴ cells a side"));
        }
        if !(cost_speeds_mps[0] >= 0.0 && cost_speeds_mps[1] >= cost_speeds_mps[0] && cost_speeds_mps[1].is_finite()) {
            return Err(config_error("nav_map.cost_speeds_mps", "need 0 ≤ low ≤ high"));
        }
        Ok(NavMap {
            size,
            resolution_m: resolution_m as f32,
            inv_resolution: (1.0 / resolution_m) as f32,
            origin_m: [origin_m[0] as f32, origin_m[1] as f32],
            cost_speeds_mps: [cost_speeds_mps[0] as f32, cost_speeds_mps[1] as f32],
            inv_speed_span: if cost_speeds_mps[1] > cost_speeds_mps[0] {
                (1.0 / (cost_speeds_mps[1] - cost_speeds_mps[0])) as f32
            } else {
                0.0
            },
            cells: (0..=size[0] * size[1])
                .map(|i| if i < size[0] * size[1] { fill.packed() } else { outside.packed() })
                .collect(),
        })
    }

    pub fn size(&self) -> [usize; 2] {
        self.size
    }
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m as f64
    }
    pub fn origin_m(&self) -> [f64; 2] {
        [self.origin_m[0] as f64, self.origin_m[1] as f64]
    }
    pub fn cost_speeds_mps(&self) -> [f64; 2] {
        [self.cost_speeds_mps[0] as f64, self.cost_speeds_mps[1] as f64]
    }

    /// Marks every cell whose centre lies within `radius_m` of a lethal cell's centre as lethal
    /// (costmap inflation), so that obstacles smaller than the gaps between the planner's
    /// footprint points still stop it.
    pub fn inflate_lethal(&mut self, radius_m: f64) {
        let [nx, ny] = self.size;
        let r = (radius_m / self.resolution_m as f64).max(0.0);
        let reach = r.floor() as i64;
        let lethal: Vec<bool> = self.cells[..nx * ny].iter().map(|c| c[3] > 0.5).collect();
        for j in 0..ny as i64 {
            for i in 0..nx as i64 {
                if !lethal[(j as usize) * nx + i as usize] {
                    continue;
                }
                for dj in -reach..=reach {
                    for di in -reach..=reach {
                        let (a, b) = (i + di, j + dj);
                        if a < 0 || b < 0 || a >= nx as i64 || b >= ny as i64 || ((di * di + dj * dj) as f64) > r * r {
                            continue;
                        }
                        self.cells[b as usize * nx + a as usize][3] = 1.0;
                    }
                }
            }
        }
    }

    /// Raises the speed limit of every non-lethal cell (and of the outside) to at least
    /// `floor_mps`: a common speed floor, so that no planner crawls or stops where its map's
    /// limit says less.
    pub fn floor_speed_limits(&mut self, floor_mps: f64) {
        let floor = floor_mps as f32;
        for cell in self.cells.iter_mut().filter(|c| c[3] <= 0.5) {
            cell[2] = cell[2].max(floor);
        }
    }

    /// World position of a cell's centre.
    pub fn cell_centre(&self, cell: [usize; 2]) -> [f64; 2] {
        let origin = [self.origin_m[0] as f64, self.origin_m[1] as f64];
        salon_core::grid_map::cell_centre_m(origin, self.resolution_m as f64, cell)
    }

    pub fn set(&mut self, cell: [usize; 2], value: CellValue) -> Result<()> {
        if cell[0] >= self.size[0] || cell[1] >= self.size[1] {
            return Err(NavError::Dimension {
                what: format!("cell {cell:?} of a {:?} map", self.size),
                expected: self.size[0] * self.size[1],
                got: cell[1] * self.size[0] + cell[0],
            });
        }
        self.cells[cell[1] * self.size[0] + cell[0]] = value.packed();
        Ok(())
    }

    /// The planner's map from the engine's maps: the costmap at the low cost speed
    /// (`maps.cost`) and `cost_high` at the high one (never below the low-speed cost), the
    /// speedmap as speed limits, and lethal where the cell is OOD or its low-speed cost
    /// reaches `lethal_cost`. Every cell of `maps` is copied (unknown cells carry the engine's
    /// unknown-cell defaults); points outside the map read as `outside`.
    pub fn from_maps(
        maps: &salon_core::Maps,
        cost_high: &[f32],
        cost_speeds_mps: [f64; 2],
        lethal_cost: f64,
        outside: CellValue,
    ) -> Result<NavMap> {
        let cells = maps.size[0] * maps.size[1];
        if cost_high.len() != cells {
            return Err(NavError::Dimension {
                what: "the high-speed costmap".into(),
                expected: cells,
                got: cost_high.len(),
            });
        }
        let mut nav = NavMap::new(maps.size, maps.resolution_m, maps.origin_m, cost_speeds_mps, outside, outside)?;
        for j in 0..maps.size[1] {
            for i in 0..maps.size[0] {
                let idx = maps.index([i, j]);
                nav.set(
                    [i, j],
                    CellValue {
                        cost_low: maps.cost()[idx],
                        cost_high: cost_high[idx].max(maps.cost()[idx]),
                        speed_limit_mps: maps.speed_mps()[idx],
                        lethal: maps.masked_lethal(idx) || maps.cost()[idx] as f64 >= lethal_cost,
                    },
                )?;
            }
        }
        Ok(nav)
    }

    /// Index into [`Self::packed_cells`] of the cell under a world point; points outside the map
    /// get the index of the extra "outside" entry at the end. Branch-free, so that a loop over
    /// several points vectorises.
    #[inline]
    pub fn index_of(&self, x: f32, y: f32) -> usize {
        // floor(v) = trunc(v + 1) − 1 for v ≥ −1, and any v below that (or NaN) still lands
        // below 0; one unsigned comparison then rejects both sides. Cheaper than `floor()`,
        // which is a library call on baseline x86-64.
        let i = ((x - self.origin_m[0]) * self.inv_resolution + 1.0) as i32 - 1;
        let j = ((y - self.origin_m[1]) * self.inv_resolution + 1.0) as i32 - 1;
        let inside = (i as u32) < self.size[0] as u32 && (j as u32) < self.size[1] as u32;
        let index = (j as u32 as usize).wrapping_mul(self.size[0]).wrapping_add(i as u32 as usize);
        if inside {
            index
        } else {
            self.size[0] * self.size[1]
        }
    }

    /// `[cost_low, cost_high, speed_limit, lethal]` per cell, row-major, then one entry for outside.
    #[inline]
    pub fn packed_cells(&self) -> &[[f32; 4]] {
        &self.cells
    }

    /// The packed cell under a world point, or the outside value.
    #[inline]
    pub fn lookup(&self, x: f32, y: f32) -> &[f32; 4] {
        &self.cells[self.index_of(x, y)]
    }

    pub fn value_at(&self, x: f64, y: f64) -> CellValue {
        let c = self.lookup(x as f32, y as f32);
        CellValue { cost_low: c[0], cost_high: c[1], speed_limit_mps: c[2], lethal: c[3] > 0.5 }
    }

    /// Where `speed` lies between the two cost speeds: 0 at or below the low one, 1 at or above the high one.
    #[inline]
    pub fn speed_blend(&self, speed_mps: f32) -> f32 {
        ((speed_mps - self.cost_speeds_mps[0]) * self.inv_speed_span).clamp(0.0, 1.0)
    }

    /// Cost at `speed` of a packed cell: linear between the two speeds, held beyond them.
    #[inline]
    pub fn cost_at(&self, cell: &[f32; 4], speed_mps: f32) -> f32 {
        cell[0] + (cell[1] - cell[0]) * self.speed_blend(speed_mps)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_engine_maps_become_planner_cells() {
        // 2 × 1 cells of 0.5 m from (10, 20): a smooth known cell and an OOD cell.
        let maps = {
            let mut maps = salon_core::Maps::new(
                [2, 1],
                0.5,
                [10.0, 20.0],
                salon_core::CoreLayers {
                    cost: vec![0.2, 0.96],
                    speed_mps: vec![4.0, 1.0],
                    ood: vec![false, true],
                    obstacle: vec![false; 2],
                    known: vec![true, true],
                },
            )
            .unwrap();
            maps.alpha_s = 0.3;
            maps.cost_speed_mps = 2.0;
            maps
        };
        let outside = super::CellValue::flat(0.5, 3.0);
        // The high-speed cost of the first cell is below its low-speed cost: raised to it.
        let nav = super::NavMap::from_maps(&maps, &[0.1, 0.99], [2.0, 6.0], 0.95, outside).unwrap();
        let first = nav.value_at(10.25, 20.25);
        assert_eq!((first.cost_low, first.cost_high, first.speed_limit_mps, first.lethal), (0.2, 0.2, 4.0, false));
        assert!(nav.value_at(10.75, 20.25).lethal);
        assert_eq!(nav.value_at(0.0, 0.0), outside);
        let mut maps_not_ood = maps.clone();
        maps_not_ood.ood_mut().fill(false);
        // Not OOD, but its low-speed cost reaches the lethal cost.
        assert!(
            super::NavMap::from_maps(&maps_not_ood, &[0.1, 0.99], [2.0, 6.0], 0.95, outside)
                .unwrap()
                .value_at(10.75, 20.25)
                .lethal
        );
        assert!(super::NavMap::from_maps(&maps, &[0.1], [2.0, 6.0], 0.95, outside).is_err());
    }

    use super::*;

    fn free() -> CellValue {
        CellValue { cost_low: 0.1, cost_high: 0.3, speed_limit_mps: 5.0, lethal: false }
    }

    #[test]
    fn lookup_finds_the_cell_and_the_outside() {
        let mut m =
            NavMap::new([4, 3], 0.5, [10.0, 20.0], [1.0, 3.0], free(), CellValue { lethal: true, ..free() }).unwrap();
        m.set([3, 2], CellValue { cost_low: 0.9, cost_high: 1.0, speed_limit_mps: 1.0, lethal: false }).unwrap();
        // Cell [3, 2] spans x ∈ [11.5, 12), y ∈ [21, 21.5).
        assert_eq!(m.lookup(11.75, 21.25)[0], 0.9);
        assert_eq!(m.lookup(11.45, 21.25)[0], 0.1);
        assert!(m.value_at(12.01, 21.25).lethal);
        assert!(m.value_at(9.99, 20.1).lethal);
        assert!(m.set([4, 0], free()).is_err());
        assert_eq!(m.cell_centre([3, 2]), [11.75, 21.25]);
    }

    #[test]
    fn inflation_grows_lethal_cells_by_a_disc() {
        let mut m = NavMap::new([9, 9], 1.0, [0.0, 0.0], [1.0, 2.0], free(), free()).unwrap();
        m.set([4, 4], CellValue { lethal: true, ..free() }).unwrap();
        m.inflate_lethal(1.5);
        let count = (0..9).flat_map(|j| (0..9).map(move |i| [i, j])).filter(|&c| {
            let p = m.cell_centre(c);
            m.value_at(p[0], p[1]).lethal
        });
        // The centre, its 4 neighbours at 1 and its 4 diagonals at √2 ≤ 1.5; not those at 2.
        assert_eq!(count.count(), 9);
        assert!(!m.value_at(6.5, 4.5).lethal && m.value_at(5.5, 5.5).lethal);
    }

    #[test]
    fn cost_interpolates_in_speed_and_holds_outside_the_range() {
        let m = NavMap::new([1, 1], 1.0, [0.0, 0.0], [1.0, 3.0], free(), free()).unwrap();
        let c = [0.2, 0.6, 5.0, 0.0];
        assert!((m.cost_at(&c, 2.0) - 0.4).abs() < 1e-6);
        assert_eq!(m.cost_at(&c, 0.0), 0.2);
        assert_eq!(m.cost_at(&c, 9.0), 0.6);
        assert!(NavMap::new([1, 1], 1.0, [0.0, 0.0], [3.0, 1.0], free(), free()).is_err());
    }
}
