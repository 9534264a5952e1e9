//! A 2-D grid of named `f32` layers stored as a circular buffer, after
//! grid_map's design: moving the map shifts a start index and clears only the
//! cells that scroll in; it never copies the map.
//!
//! Indexing: a *map index* `[i, j]` counts cells from the map's lower-left
//! corner along world x (`i`) and world y (`j`). The map's corner always sits on
//! the world lattice `res · ℤ²`, so a world point falls in the same lattice
//! cell before and after any move (the reference rasterises against an
//! unsnapped origin and is off by up to half a cell).

use crate::error::{check_positive, CoreError, Result};

/// A rectangle of map indices `[i0, i0 + ni) × [j0, j0 + nj)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellRegion {
    pub i0: usize,
    pub j0: usize,
    pub ni: usize,
    pub nj: usize,
}

impl CellRegion {
    pub fn cell_count(&self) -> usize {
        self.ni * self.nj
    }
    pub fn contains(&self, i: usize, j: usize) -> bool {
        i >= self.i0 && i < self.i0 + self.ni && j >= self.j0 && j < self.j0 + self.nj
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Layer {
    name: String,
    fill: f32,
    data: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GridMap {
    resolution_m: f64,
    size: [usize; 2],
    /// World lattice index of map cell [0, 0].
    origin_cell: [i64; 2],
    /// Buffer index of map cell [0, 0].
    start: [usize; 2],
    layers: Vec<Layer>,
}

fn lattice_index(x: f64, resolution_m: f64) -> i64 {
    (x / resolution_m).floor() as i64
}

/// The world position of the centre of `cell` in a grid whose cell [0, 0] has its lower-left
/// corner at `origin_m`: the one definition every map, planner and benchmark uses.
pub fn cell_centre_m(origin_m: [f64; 2], resolution_m: f64, cell: [usize; 2]) -> [f64; 2] {
    [origin_m[0] + (cell[0] as f64 + 0.5) * resolution_m, origin_m[1] + (cell[1] as f64 + 0.5) * resolution_m]
}

/// The cell of a `size` grid (origin and resolution as in [`cell_centre_m`]) that holds
/// `position`, if any.
pub fn cell_containing(
    origin_m: [f64; 2],
    resolution_m: f64,
    size: [usize; 2],
    position: [f64; 2],
) -> Option<[usize; 2]> {
    let i = ((position[0] - origin_m[0]) / resolution_m).floor();
    let j = ((position[1] - origin_m[1]) / resolution_m).floor();
    if i >= 0.0 && j >= 0.0 && (i as usize) < size[0] && (j as usize) < size[1] {
        Some([i as usize, j as usize])
    } else {
        None
    }
}

impl GridMap {
    /// A map of `size_x × size_y` cells centred (to the lattice) on `centre`.
    pub fn new(resolution_m: f64, size_x: usize, size_y: usize, centre: [f64; 2]) -> Result<GridMap> {
        check_positive("map.resolution_m", resolution_m)?;
        if size_x == 0 || size_y == 0 {
            return Err(CoreError::config("map.size_cells", "must be at least 1 × 1"));
        }
        if !(centre[0].is_finite() && centre[1].is_finite()) {
            return Err(CoreError::NonFinite { what: "map centre".into(), index: 0 });
        }
        let size = [size_x, size_y];
        Ok(GridMap {
            resolution_m,
            size,
            origin_cell: Self::origin_for(centre, resolution_m, size),
            start: [0, 0],
            layers: vec![],
        })
    }

    fn origin_for(centre: [f64; 2], res: f64, size: [usize; 2]) -> [i64; 2] {
        [lattice_index(centre[0], res) - (size[0] / 2) as i64, lattice_index(centre[1], res) - (size[1] / 2) as i64]
    }

    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    pub fn size(&self) -> [usize; 2] {
        self.size
    }
    pub fn cell_count(&self) -> usize {
        self.size[0] * self.size[1]
    }
    /// World position of the lower-left corner of cell [0, 0].
    pub fn origin_m(&self) -> [f64; 2] {
        [self.origin_cell[0] as f64 * self.resolution_m, self.origin_cell[1] as f64 * self.resolution_m]
    }
    /// World position of the map's geometric centre.
    pub fn centre_m(&self) -> [f64; 2] {
        let o = self.origin_m();
        [o[0] + 0.5 * self.size[0] as f64 * self.resolution_m, o[1] + 0.5 * self.size[1] as f64 * self.resolution_m]
    }
    pub fn origin_cell(&self) -> [i64; 2] {
        self.origin_cell
    }
    pub fn start_index(&self) -> [usize; 2] {
        self.start
    }

    /// Adds a layer filled with `fill` (the value a cell takes when it scrolls in).
    /// Adding an existing name resets nothing and returns its index.
    pub fn add_layer(&mut self, name: &str, fill: f32) -> usize {
        if let Some(i) = self.layer_index(name) {
            return i;
        }
        self.layers.push(Layer { name: name.to_string(), fill, data: vec![fill; self.cell_count()] });
        self.layers.len() - 1
    }
    pub fn layer_index(&self, name: &str) -> Option<usize> {
        self.layers.iter().position(|l| l.name == name)
    }
    pub fn layer_names(&self) -> Vec<&str> {
        self.layers.iter().map(|l| l.name.as_str()).collect()
    }
    fn layer_of(&self, name: &str) -> Result<usize> {
        self.layer_index(name).ok_or_else(|| CoreError::Empty(format!("grid map has no layer `{name}`")))
    }

    /// Map index of the cell containing a world position, if inside the map.
    pub fn cell_of(&self, position: [f64; 2]) -> Option<[usize; 2]> {
        if !(position[0].is_finite() && position[1].is_finite()) {
            return None;
        }
        let i = lattice_index(position[0], self.resolution_m) - self.origin_cell[0];
        let j = lattice_index(position[1], self.resolution_m) - self.origin_cell[1];
        if i >= 0 && j >= 0 && (i as usize) < self.size[0] && (j as usize) < self.size[1] {
            Some([i as usize, j as usize])
        } else {
            None
        }
    }

    /// World position of a cell's centre.
    pub fn cell_centre(&self, cell: [usize; 2]) -> [f64; 2] {
        cell_centre_m(self.origin_m(), self.resolution_m, cell)
    }

    /// Position in the flat storage of map cell [i, j] (i < size_x, j < size_y).
    #[inline]
    pub fn buffer_index(&self, cell: [usize; 2]) -> usize {
        let bx = (self.start[0] + cell[0]) % self.size[0];
        let by = (self.start[1] + cell[1]) % self.size[1];
        by * self.size[0] + bx
    }

    /// The storage positions of map row `j` in order (`buffer_index([i, j])` for each `i`), as
    /// at most two contiguous runs: `(start, len)` of the first, then the second from the
    /// row's beginning (the storage wraps around).
    pub fn buffer_row(&self, j: usize) -> [(usize, usize); 2] {
        let by = (self.start[1] + j) % self.size[1];
        let bx = self.start[0] % self.size[0];
        let row = by * self.size[0];
        [(row + bx, self.size[0] - bx), (row, bx)]
    }

    pub fn get(&self, layer: usize, cell: [usize; 2]) -> f32 {
        self.layers[layer].data[self.buffer_index(cell)]
    }
    pub fn set(&mut self, layer: usize, cell: [usize; 2], value: f32) {
        let b = self.buffer_index(cell);
        self.layers[layer].data[b] = value;
    }
    /// The raw circular storage of a layer (for cell-wise operations where order does not matter).
    pub fn raw(&self, layer: usize) -> &[f32] {
        &self.layers[layer].data
    }
    pub fn raw_mut(&mut self, layer: usize) -> &mut [f32] {
        &mut self.layers[layer].data
    }

    /// A layer copied out in map order: index `j · size_x + i`.
    pub fn unwrapped(&self, name: &str) -> Result<Vec<f32>> {
        let l = self.layer_of(name)?;
        let mut out = Vec::with_capacity(self.cell_count());
        for j in 0..self.size[1] {
            for i in 0..self.size[0] {
                out.push(self.get(l, [i, j]));
            }
        }
        Ok(out)
    }

    /// Re-centres the map on `position` (snapped to the lattice). Data keeps its
    /// world position; cells that scroll in are reset to each layer's fill and
    /// returned as regions of new map indices.
    pub fn move_to(&mut self, position: [f64; 2]) -> Result<Vec<CellRegion>> {
        if !(position[0].is_finite() && position[1].is_finite()) {
            return Err(CoreError::NonFinite { what: "map move target".into(), index: 0 });
        }
        let new_origin = Self::origin_for(position, self.resolution_m, self.size);
        let shift = [new_origin[0] - self.origin_cell[0], new_origin[1] - self.origin_cell[1]];
        if shift == [0, 0] {
            return Ok(vec![]);
        }
        let [nx, ny] = self.size;
        let mut regions = vec![];
        let whole = CellRegion { i0: 0, j0: 0, ni: nx, nj: ny };
        if shift[0].unsigned_abs() as usize >= nx || shift[1].unsigned_abs() as usize >= ny {
            regions.push(whole);
        } else {
            let (sx, sy) = (shift[0].unsigned_abs() as usize, shift[1].unsigned_abs() as usize);
            if sx > 0 {
                let i0 = if shift[0] > 0 { nx - sx } else { 0 };
                regions.push(CellRegion { i0, j0: 0, ni: sx, nj: ny });
            }
            if sy > 0 {
                // The x-strip already covers its corner; report the rest of the y-strip only.
                let j0 = if shift[1] > 0 { ny - sy } else { 0 };
                let (i0, ni) = match (sx, shift[0] > 0) {
                    (0, _) => (0, nx),
                    (_, true) => (0, nx - sx),
                    (_, false) => (sx, nx - sx),
                };
                if ni > 0 {
                    regions.push(CellRegion { i0, j0, ni, nj: sy });
                }
            }
        }
        self.origin_cell = new_origin;
        self.start = [
            (self.start[0] as i64 + shift[0]).rem_euclid(nx as i64) as usize,
            (self.start[1] as i64 + shift[1]).rem_euclid(ny as i64) as usize,
        ];
        for r in &regions {
            for j in r.j0..r.j0 + r.nj {
                for i in r.i0..r.i0 + r.ni {
                    let b = self.buffer_index([i, j]);
                    for l in &mut self.layers {
                        l.data[b] = l.fill;
                    }
                }
            }
        }
        Ok(regions)
    }

    /// Resets every cell of every layer to its fill value.
    pub fn clear(&mut self) {
        for l in &mut self.layers {
            let fill = l.fill;
            l.data.iter_mut().for_each(|x| *x = fill);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes each cell's world lattice index into two layers so that any
    /// misplacement after a move is visible.
    fn stamped(nx: usize, ny: usize) -> GridMap {
        let mut m = GridMap::new(0.5, nx, ny, [0.0, 0.0]).unwrap();
        let lx = m.add_layer("lx", f32::NAN);
        let ly = m.add_layer("ly", f32::NAN);
        for j in 0..ny {
            for i in 0..nx {
                let o = m.origin_cell();
                m.set(lx, [i, j], (o[0] + i as i64) as f32);
                m.set(ly, [i, j], (o[1] + j as i64) as f32);
            }
        }
        m
    }

    fn check_after_move(m: &GridMap, regions: &[CellRegion], old_origin: [i64; 2], old_size: [usize; 2]) {
        let o = m.origin_cell();
        for j in 0..m.size()[1] {
            for i in 0..m.size()[0] {
                let world = [o[0] + i as i64, o[1] + j as i64];
                let was_inside = (0..old_size[0] as i64).contains(&(world[0] - old_origin[0]))
                    && (0..old_size[1] as i64).contains(&(world[1] - old_origin[1]));
                let in_region = regions.iter().any(|r| r.contains(i, j));
                assert_eq!(was_inside, !in_region, "cell [{i},{j}] region flag wrong");
                let vx = m.get(0, [i, j]);
                let vy = m.get(1, [i, j]);
                if was_inside {
                    assert_eq!((vx, vy), (world[0] as f32, world[1] as f32), "cell [{i},{j}] lost its data");
                } else {
                    assert!(vx.is_nan() && vy.is_nan(), "cell [{i},{j}] not cleared");
                }
            }
        }
        // Regions never overlap.
        let total: usize = regions.iter().map(|r| r.cell_count()).sum();
        let covered = (0..m.size()[0])
            .flat_map(|i| (0..m.size()[1]).map(move |j| (i, j)))
            .filter(|&(i, j)| regions.iter().any(|r| r.contains(i, j)))
            .count();
        assert_eq!(total, covered);
    }

    #[test]
    fn moves_keep_data_in_place_and_clear_new_cells() {
        // Positive, negative, diagonal, wrapping on both axes, and repeated moves.
        let mut m = stamped(10, 7);
        let mut pos = [0.0, 0.0];
        for step in [[1.6, 0.0], [0.0, -1.1], [-2.3, 2.4], [3.0, 3.0], [-0.6, -3.2], [4.4, -0.1]] {
            pos = [pos[0] + step[0], pos[1] + step[1]];
            let (old_origin, size) = (m.origin_cell(), m.size());
            let regions = m.move_to(pos).unwrap();
            check_after_move(&m, &regions, old_origin, size);
            // Refill the new cells so later moves check them too.
            let o = m.origin_cell();
            for r in &regions {
                for j in r.j0..r.j0 + r.nj {
                    for i in r.i0..r.i0 + r.ni {
                        m.set(0, [i, j], (o[0] + i as i64) as f32);
                        m.set(1, [i, j], (o[1] + j as i64) as f32);
                    }
                }
            }
            assert_eq!(m.cell_of(pos), Some([5, 3]), "robot not at the map centre cell");
        }
    }

    #[test]
    fn row_runs_list_the_same_positions_as_the_cell_index() {
        let mut m = stamped(10, 7);
        for pos in [[0.0, 0.0], [1.6, -1.1], [-2.3, 2.4], [5.1, 3.3]] {
            m.move_to(pos).unwrap();
            for j in 0..7 {
                let runs: Vec<usize> = m.buffer_row(j).iter().flat_map(|&(start, len)| start..start + len).collect();
                let by_cell: Vec<usize> = (0..10).map(|i| m.buffer_index([i, j])).collect();
                assert_eq!(runs, by_cell, "row {j} after a move to {pos:?}");
            }
        }
    }

    #[test]
    fn move_larger_than_the_map_clears_everything() {
        let mut m = stamped(6, 4);
        let (old_origin, size) = (m.origin_cell(), m.size());
        let regions = m.move_to([100.0, -0.2]).unwrap();
        assert_eq!(regions, vec![CellRegion { i0: 0, j0: 0, ni: 6, nj: 4 }]);
        check_after_move(&m, &regions, old_origin, size);
    }

    #[test]
    fn small_moves_inside_a_cell_change_nothing() {
        let mut m = stamped(6, 4);
        let before = m.clone();
        assert!(m.move_to([0.2, 0.2]).unwrap().is_empty());
        assert_eq!(m.origin_cell(), before.origin_cell());
        assert_eq!(m.start_index(), before.start_index());
        assert_eq!(m.raw(0), before.raw(0));
    }

    #[test]
    fn world_cell_conversion_is_on_the_lattice() {
        let m = GridMap::new(0.2, 250, 250, [13.37, -4.21]).unwrap();
        let o = m.origin_m();
        // Origin is an integer number of cells.
        assert!(((o[0] / 0.2) - (o[0] / 0.2).round()).abs() < 1e-9);
        let c = m.cell_of([13.37, -4.21]).unwrap();
        let centre = m.cell_centre(c);
        assert!((centre[0] - 13.37).abs() <= 0.1 + 1e-9 && (centre[1] + 4.21).abs() <= 0.1 + 1e-9);
        assert_eq!(m.cell_of(centre), Some(c));
        assert_eq!(m.cell_of([1e6, 0.0]), None);
        assert_eq!(m.cell_of([f64::NAN, 0.0]), None);
        assert!(GridMap::new(-1.0, 3, 3, [0.0, 0.0]).is_err());
        assert!(GridMap::new(1.0, 0, 3, [0.0, 0.0]).is_err());
    }
}
