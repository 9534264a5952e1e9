//! The geometric baseline: slope, step height and planarity of the lidar height map
//! (salon-nav's `HeightMap`), as elevation_mapping_cupy users build it.

use super::MapMethod;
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

impl MapMethod for Geometry {
    fn on_scan(&mut self, sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        let (points, robot_from_sensor) = sim.range_scan();
        let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
        let in_world: Vec<[f64; 3]> =
            points.iter().map(|p| world_from_sensor.apply([p[0] as f64, p[1] as f64, p[2] as f64])).collect();
        self.height.move_to([sim.state.x, sim.state.y])?;
        self.height.add_points(&in_world);
        Ok(())
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        self.height.move_to([sim.state.x, sim.state.y])?;
        Ok((self.height.nav_map(cost_speeds)?, None))
    }
}
