//! SALON itself: the engine learns online from the robot's own driving (and, for the
//! `offline` method, drives frozen on a buffer trained beforehand).

use super::{MapMethod, MethodContext, Needs, VisionSchedule, VisionStats};
use anyhow::{Context, Result};
use salon_core::config::RoughnessSource;
use salon_core::{ImuSample, Label, Maps, Odometry, Salon};
use salon_nav::nav_map::{CellValue, NavMap};
use salon_pipeline::describe::Describer;
use salon_pipeline::engine_feed::{EngineFeed, Reading};
use salon_pipeline::sim_source::{proprioception, scan_readings};
use salon_sim::sim::Simulator;

/// A learned method: the engine fed by the one driver, as every source feeds it.
pub struct Learned<'d> {
    driver: EngineFeed<'d>,
    /// Whether the engine learns from velocity tracking (legged) instead of the IMU.
    velocity_tracking: bool,
    /// Which scans' frames are described, and when their points reach the engine.
    vision: VisionSchedule<[Reading; 2]>,
    vision_stats: VisionStats,
    /// A cell whose low-speed cost reaches this is lethal for the planner.
    lethal_cost: f64,
}

impl<'d> Learned<'d> {
    pub fn new(
        engine: Salon,
        describer: &'d Describer,
        vision: VisionSchedule<[Reading; 2]>,
        lethal_cost: f64,
    ) -> Learned<'d> {
        let velocity_tracking = engine.config().roughness_source == RoughnessSource::VelocityTracking;
        let driver = EngineFeed::new(engine, Some(describer), None);
        Learned { driver, velocity_tracking, vision, vision_stats: VisionStats::default(), lethal_cost }
    }

    fn feed(&mut self, reading: Reading) -> Result<()> {
        self.driver.feed(reading).map(|_| ()).map_err(anyhow::Error::msg)
    }

    /// A frame and its scan: described and fused (timed as vision's work).
    fn see(&mut self, readings: [Reading; 2]) -> Result<()> {
        let driver = &mut self.driver;
        self.vision_stats.time(|| {
            for reading in readings {
                driver.feed(reading).map_err(anyhow::Error::msg)?;
            }
            anyhow::Ok(())
        })
    }

    /// The frame and scan taken earlier, once vision is done with them (in the loop's time).
    fn deliver(&mut self, now_ns: i64) -> Result<()> {
        match self.vision.ready(now_ns) {
            Some(readings) => self.see(readings),
            None => Ok(()),
        }
    }
}

/// Needs the backbone; nothing trained.
pub const NEEDS: Needs = Needs { describer: true, offline_training: false, rival_training: false };

/// SALON on the robot's configuration with the run's clicks, seeing on the loop's vision
/// schedule.
pub fn build<'a>(c: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
    let (engine_config, describer) = c.engine_config()?;
    let clicks = c.config.clicks(c.robot, describer)?;
    let vision = VisionSchedule::new(c.config.vision_every_scans, c.config.vision_latency_s)?;
    Ok(Box::new(salon(engine_config, describer, &clicks, vision, c.config.lethal_cost)?))
}

/// SALON from an empty buffer and the clicks made before driving (on a prior run's frames).
pub fn salon<'d>(
    engine_config: salon_core::SalonConfig,
    describer: &'d Describer,
    clicks: &[Label],
    vision: VisionSchedule<[Reading; 2]>,
    lethal_cost: f64,
) -> Result<Learned<'d>> {
    let mut engine = Salon::new(engine_config, describer.k())?;
    for label in clicks {
        engine.add_label(label)?;
    }
    Ok(Learned::new(engine, describer, vision, lethal_cost))
}

impl MapMethod for Learned<'_> {
    fn on_imu(&mut self, sim: &Simulator, imu: ImuSample) -> Result<()> {
        self.feed(proprioception(sim, imu, self.velocity_tracking))
    }

    fn on_odometry(&mut self, odometry: Odometry) -> Result<()> {
        self.feed(Reading::Odometry(odometry))
    }

    fn on_scan(&mut self, sim: &Simulator, stamp_ns: i64) -> Result<()> {
        self.deliver(stamp_ns)?;
        if self.vision.takes_frame() {
            if let Some(readings) = self.vision.hold(stamp_ns, scan_readings(sim, stamp_ns)) {
                self.see(readings)?;
            }
        }
        Ok(())
    }

    fn build_map(&mut self, _sim: &Simulator, now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        self.deliver(now_ns)?;
        // Both cost speeds from one evaluation of the kernel per changed cell.
        let engine = &mut self.driver.engine;
        let mut update = engine.update_at_speeds(now_ns, &cost_speeds)?;
        let (_, high) = update.maps.costs_at.pop().context("the update's costmap at the high speed")?;
        let maps = update.maps;
        let m = &engine.config().maps;
        let unknown = CellValue::flat(m.unknown_cost, m.unknown_speed_mps);
        let nav = NavMap::from_maps(&maps, &high, cost_speeds, self.lethal_cost, unknown)?;
        Ok((nav, Some(maps)))
    }

    fn engine(&self) -> Option<&Salon> {
        Some(&self.driver.engine)
    }
    fn vision_stats(&self) -> VisionStats {
        self.vision_stats
    }
}
