//! The oracle: the true roughness of every cell at both cost speeds (its class and the world's
//! roughness field there), and the true speed limit at the robot's R_max, everywhere (an upper bound no method can beat).

use super::MapMethod;
use crate::truth::SimTruth;
use anyhow::Result;
use salon_core::bev::MapConfig;
use salon_core::Maps;
use salon_nav::nav_map::{CellValue, NavMap};
use salon_sim::sim::Simulator;

pub struct Oracle<'t> {
    truth: &'t SimTruth,
    map: MapConfig,
    r_max: f64,
}

impl<'t> Oracle<'t> {
    pub fn new(truth: &'t SimTruth, map: MapConfig, r_max: f64) -> Oracle<'t> {
        Oracle { truth, map, r_max }
    }
}

impl MapMethod for Oracle<'_> {
    fn on_scan(&mut self, _sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        Ok(())
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let classes = &sim.world.config.classes;
        let (res, half) = (self.map.resolution_m, 0.5 * self.map.length_m);
        let cells = self.map.cells_per_side()?;
        let size = [cells, cells];
        // The map is in the odometry's frame, as every method's; the oracle looks up the truth
        // where each cell truly is.
        let [x, y, _] = sim.odometry_planar();
        let world_from_odometry = sim.world_from_odometry();
        let origin = [((x - half) / res).floor() * res, ((y - half) / res).floor() * res];
        let free = CellValue::flat(0.0, 1.0);
        let mut nav = NavMap::new(size, res, origin, cost_speeds, free, free)?;
        for j in 0..size[1] {
            for i in 0..size[0] {
                let centre = nav.cell_centre([i, j]);
                let p = world_from_odometry.apply([centre[0], centre[1], 0.0]);
                let c = sim.world.class_at(p[0], p[1]);
                let factor = sim.world.roughness_factor(p[0], p[1]);
                nav.set(
                    [i, j],
                    CellValue {
                        cost_low: self.truth.roughness_with_factor(c, factor, cost_speeds[0]) as f32,
                        cost_high: self.truth.roughness_with_factor(c, factor, cost_speeds[1]) as f32,
                        speed_limit_mps: self.truth.speed_limit_with_factor(c, factor, self.r_max) as f32,
                        lethal: classes[c].lethal,
                    },
                )?;
            }
        }
        Ok((nav, None))
    }
}
