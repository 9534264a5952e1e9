//! # salon-nav
//!
//! Acting on the maps: [`mppi::Mppi`] samples control sequences through a
//! [`motion::MotionModel`] over a [`nav_map::NavMap`] (cost at two speeds,
//! speed limit, lethal cells); [`geometry`] is the lidar height-map baseline;
//! [`metrics`] counts laps, safety-driver interventions and undesirable
//! behaviours against a ground truth the caller provides.
//!
//! ```
//! use salon_nav::motion::{MotionKind, MotionModel, PlannerState};
//! use salon_nav::mppi::{Mppi, MppiConfig};
//! use salon_nav::nav_map::{CellValue, NavMap};
//!
//! let free = CellValue { cost_low: 0.1, cost_high: 0.2, speed_limit_mps: 5.0, lethal: false };
//! let map = NavMap::new([100, 100], 0.5, [-25.0, -25.0], [1.0, 5.0], free, free).unwrap();
//! let model = MotionModel {
//!     kind: MotionKind::SkidSteer, wheelbase_m: 0.5, max_steer_rad: 0.0, max_yaw_rate_rps: 1.0,
//!     max_speed_mps: 2.0, max_reverse_mps: 0.0, max_lateral_mps: 0.0, max_accel_mps2: 1.0, speed_lag_s: 0.3, steer_lag_s: 0.2,
//! };
//! let config = MppiConfig { samples: 128, horizon_steps: 20, ..MppiConfig::default() };
//! let mut mppi = Mppi::new(config, model).unwrap();
//! let plan = mppi.plan(&PlannerState::default(), &map, [10.0, 0.0]);
//! assert!(plan.control[0] > 0.0); // it sets off towards the target
//! ```

#![forbid(unsafe_code)]

pub mod error;
pub mod geometry;
pub mod metrics;
pub mod motion;
pub mod mppi;
pub mod nav_map;

pub use error::{NavError, Result};
