//! The geometric baseline: slope, step height and planarity of the lidar height map
//! (salon-nav's `HeightMap`), as elevation_mapping_cupy users build it.

use super::{MapMethod, MethodContext, Needs};
use anyhow::Result;
use salon_core::Maps;
use salon_nav::geometry::{GeometryConfig, HeightMap};
use salon_nav::nav_map::NavMap;
use salon_sim::sim::Simulator;

pub struct Geometry {
    height: HeightMap,
}

impl Geometry {
    pub fn new(resolution_m: f64, cells: usize, config: GeometryConfig) -> Result<Geometry> {
        Ok(Geometry { height: HeightMap::new(resolution_m, cells, config)? })
    }
}

/// Needs the geometry search run on other worlds.
pub const NEEDS: Needs = Needs { describer: false, offline_training: false, rival_training: true };

/// The baseline with the thresholds, weights and speed scale searched on other worlds, and the
/// robot's R_max, top speed and unknown cell, as SALON has them.
pub fn build<'a>(c: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
    let rivals = c.rivals("geometry")?;
    let m = &c.robot.salon.maps;
    let searched = rivals.geometry.search(&c.config.geometry_base(), m.r_max, c.top_speed_mps)?;
    let geometry = GeometryConfig {
        unknown_cost: m.unknown_cost,
        unknown_speed_mps: m.unknown_speed_mps.min(c.top_speed_mps),
        ..searched
    };
    let (res, cells) = c.grid;
    Ok(Box::new(Geometry::new(res, cells, geometry)?))
}

impl MapMethod for Geometry {
    fn on_scan(&mut self, sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        crate::sensing::map_scan(&mut self.height, sim)
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let [x, y, _] = sim.odometry_planar();
        self.height.move_to([x, y])?;
        Ok((self.height.nav_map(cost_speeds)?, None))
    }
}
