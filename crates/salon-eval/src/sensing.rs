//! What the methods and their training read off the simulator alike: the grid they map on, and
//! the lidar scan into a height map. Below both `methods` and `rivals`, so neither leans on the
//! other for it.

use anyhow::{Context, Result};
use salon_nav::geometry::HeightMap;
use salon_sim::sim::Simulator;

/// The grid every method maps on: the robot's engine map (resolution, cells per side).
pub fn grid(map: &salon_core::bev::MapConfig) -> Result<(f64, usize)> {
    Ok((map.resolution_m, map.cells_per_side().context("the map's size")?))
}

/// The range scan now into `height`, placed where the odometry puts the robot (as on a robot),
/// the map re-centred there: what the geometric baseline does in the loop and its training does
/// on the training worlds.
pub fn map_scan(height: &mut HeightMap, sim: &Simulator) -> Result<()> {
    let (points, robot_from_sensor) = sim.range_scan();
    let odometry_from_sensor = sim.odometry_pose().compose(&robot_from_sensor);
    let mapped: Vec<[f64; 3]> =
        points.iter().map(|p| odometry_from_sensor.apply([p[0] as f64, p[1] as f64, p[2] as f64])).collect();
    let [x, y, _] = sim.odometry_planar();
    height.move_to([x, y])?;
    height.add_points(&mapped);
    Ok(())
}
