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

/// The range scan now into `height`, placed where the odometry puts the robot (as on a robot),
/// the map re-centred there: what the baseline does in the loop and its training does on the
/// training worlds.
pub(crate) fn map_scan(height: &mut HeightMap, sim: &Simulator) -> Result<()> {
    let (points, robot_from_sensor) = sim.range_scan();
    let odometry_from_sensor = sim.odometry_pose().compose(&robot_from_sensor);
    let mapped: Vec<[f64; 3]> =
        points.iter().map(|p| odometry_from_sensor.apply([p[0] as f64, p[1] as f64, p[2] as f64])).collect();
    let [x, y, _] = sim.odometry_planar();
    height.move_to([x, y])?;
    height.add_points(&mapped);
    Ok(())
}

impl MapMethod for Geometry {
    fn on_scan(&mut self, sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        map_scan(&mut self.height, sim)
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let [x, y, _] = sim.odometry_planar();
        self.height.move_to([x, y])?;
        Ok((self.height.nav_map(cost_speeds)?, None))
    }
}
