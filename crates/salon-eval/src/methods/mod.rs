//! The methods the closed loop compares, one file each. All drive with the same MPPI, the
//! same judge and the same sensors; they differ only in the map they give the planner.
//!
//! * [`salon`]: starts with an empty buffer and one click on a tree, and learns online;
//! * [`geometry`]: slope, step height and planarity of the lidar height map, its thresholds,
//!   weights and speed scale searched on other worlds ([`crate::rivals`]);
//! * [`semantic`]: a segmenter trained on other worlds' class-id frames labels what the camera
//!   sees, and each class costs the roughness measured on it there (the stand-in for GANav);
//! * [`offline`]: SALON's GPs trained beforehand on other worlds, then frozen (the stand-in
//!   for Velociraptor and HDIF);
//! * [`oracle`]: the true roughness at every speed, everywhere (an upper bound).
//!
//! A new method is a new file here, a [`Method`] variant and its arm in
//! [`crate::closed_loop::run`]'s constructor.

pub mod geometry;
pub mod offline;
pub mod oracle;
pub mod salon;
pub mod semantic;

use anyhow::{Context, Result};
use salon_core::{ImuSample, Maps, Odometry, Salon};
use salon_nav::nav_map::NavMap;
use salon_sim::sim::Simulator;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Salon,
    Geometry,
    Semantic,
    Offline,
    Oracle,
}

impl Method {
    pub const ALL: [Method; 5] = [Method::Geometry, Method::Semantic, Method::Offline, Method::Salon, Method::Oracle];

    pub fn name(self) -> &'static str {
        match self {
            Method::Salon => "salon",
            Method::Geometry => "geometry",
            Method::Semantic => "semantic",
            Method::Offline => "offline",
            Method::Oracle => "oracle",
        }
    }

    /// `all` or a comma-separated list of method names.
    pub fn parse_list(text: &str) -> Result<Vec<Method>> {
        if text == "all" {
            return Ok(Method::ALL.to_vec());
        }
        text.split(',')
            .map(|name| {
                Method::ALL.into_iter().find(|m| m.name() == name.trim()).with_context(|| {
                    format!("unknown method `{name}` (known: salon, geometry, semantic, offline, oracle, all)")
                })
            })
            .collect()
    }
}

/// What a method does in the loop: hear the sensors, and make the planner's map.
pub trait MapMethod {
    /// An IMU sample (the learned methods feed the engine, or its velocity tracking).
    fn on_imu(&mut self, _sim: &Simulator, _imu: ImuSample) -> Result<()> {
        Ok(())
    }
    fn on_odometry(&mut self, _odometry: Odometry) -> Result<()> {
        Ok(())
    }
    /// A range scan is due.
    fn on_scan(&mut self, sim: &Simulator, stamp_ns: i64) -> Result<()>;
    /// The planner's map now at the two cost speeds; the learned methods also give the engine's maps.
    fn build_map(&mut self, sim: &Simulator, now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)>;
    /// The engine of a learned method.
    fn engine(&self) -> Option<&Salon> {
        None
    }
}

/// The grid every method maps on: the robot's engine map (resolution, cells per side).
pub(crate) fn grid(map: &salon_core::bev::MapConfig) -> Result<(f64, usize)> {
    Ok((map.resolution_m, map.cells_per_side().context("the map's size")?))
}
