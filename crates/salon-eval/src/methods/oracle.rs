//! The oracle: the bound every method is measured against. It knows the true roughness of every
//! cell at every speed (its class and the world's roughness field there) over a map large enough
//! that it never plans past its edge, drives with the vehicle's true kinematics and actuator
//! state, and asks its planner for the fastest progress that keeps the true roughness within the
//! run's R_max: its speed limits are the exact speeds at which each cell reaches R_max (a steep
//! price per (m/s)² over them), and the cost of a cell is not its roughness but the time a metre
//! of it takes at its limit beyond what it takes at top speed, so that its planner's terrain term
//! prices time, not roughness below the budget (`[oracle.weights]`). The learned methods and the
//! rivals instead trade speed against an estimated roughness per metre (`[mppi.weights]`)
//! (docs/navigation.md, "The oracle").

use super::{MapMethod, MethodContext, Needs, TruePlanner};
use crate::config::OracleConfig;
use crate::truth::SimTruth;
use anyhow::{ensure, Result};
use salon_core::Maps;
use salon_nav::nav_map::{CellValue, NavMap};
use salon_sim::sim::Simulator;

/// Needs nothing prepared: it reads the truth.
pub const NEEDS: Needs = Needs { describer: false, offline_training: false, rival_training: false };

/// The oracle on the engine's grid resolution for the robot's R_max, with the loop's speed floor
/// and its own planner objective.
pub fn build<'a>(c: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
    let (res, _) = c.grid;
    let config = &c.config.oracle;
    let r_max = c.robot.salon.maps.r_max;
    Ok(Box::new(Oracle::new(c.truth, res, config, r_max, c.top_speed_mps, c.config.speed_floor_mps)?))
}

pub struct Oracle<'t> {
    truth: &'t SimTruth,
    resolution_m: f64,
    cells_per_side: usize,
    /// The speed limits are taken at this roughness: R_max less the configured margin.
    planned_r_max: f64,
    top_speed_mps: f64,
    /// The loop's speed floor: the slowest the planner is ever asked to go on a free cell.
    speed_floor_mps: f64,
    /// Its planner's objective.
    planner: TruePlanner,
}

impl<'t> Oracle<'t> {
    /// The oracle on the engine's grid resolution, over `config.map_length_m`, for `r_max`, with
    /// the loop's speed floor.
    pub fn new(
        truth: &'t SimTruth,
        resolution_m: f64,
        config: &OracleConfig,
        r_max: f64,
        top_speed_mps: f64,
        speed_floor_mps: f64,
    ) -> Result<Oracle<'t>> {
        config.validate()?;
        ensure!(resolution_m > 0.0, "the oracle's map needs a positive resolution");
        Ok(Oracle {
            truth,
            resolution_m,
            cells_per_side: (config.map_length_m / resolution_m).round().max(1.0) as usize,
            planned_r_max: r_max * (1.0 - config.budget_margin),
            top_speed_mps,
            speed_floor_mps: speed_floor_mps.min(top_speed_mps),
            planner: TruePlanner { weights: config.weights.clone(), speed_limit_at: config.speed_limit_at },
        })
    }
}

impl MapMethod for Oracle<'_> {
    fn on_scan(&mut self, _sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        Ok(())
    }

    fn true_planner(&self) -> Option<TruePlanner> {
        Some(self.planner.clone())
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let classes = &sim.world.config.classes;
        let res = self.resolution_m;
        let top = self.top_speed_mps;
        // Seconds a metre takes at `limit` beyond the time it takes at top speed.
        let time_lost = |limit: f64| (1.0 / limit.max(self.speed_floor_mps).max(0.1) - 1.0 / top) as f32;
        let half = 0.5 * self.cells_per_side as f64 * res;
        let size = [self.cells_per_side; 2];
        // The map is in the odometry's frame, as every method's; the oracle looks up the truth
        // where each cell truly is. It is as large as the planner's reach, so what lies outside
        // is never planned over; it reads as free at top speed rather than as a made-up cap.
        let [x, y, _] = sim.odometry_planar();
        let world_from_odometry = sim.world_from_odometry();
        let origin = [((x - half) / res).floor() * res, ((y - half) / res).floor() * res];
        let free = CellValue::flat(0.0, top);
        let mut nav = NavMap::new(size, res, origin, cost_speeds, free, free)?;
        for j in 0..size[1] {
            for i in 0..size[0] {
                let centre = nav.cell_centre([i, j]);
                let p = world_from_odometry.apply([centre[0], centre[1], 0.0]);
                let c = sim.world.class_at(p[0], p[1]);
                let factor = sim.world.roughness_factor(p[0], p[1]);
                let limit = self.truth.exact_speed_limit(c, factor, self.planned_r_max).min(top);
                let lost = time_lost(limit);
                nav.set(
                    [i, j],
                    CellValue {
                        cost_low: lost,
                        cost_high: lost,
                        speed_limit_mps: limit as f32,
                        lethal: classes[c].lethal,
                    },
                )?;
            }
        }
        Ok((nav, None))
    }
}
