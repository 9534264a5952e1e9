//! The whole configuration of the engine, one section per part. Every tuning
//! constant lives here with its default; `docs/configuration.md` lists them.
//! Unknown keys are refused (`deny_unknown_fields`), so a typo is an error,
//! not a silently ignored setting.

use crate::bev::{FusionConfig, MapConfig};
use crate::buffer::BufferConfig;
use crate::error::{CoreError, Result};
use crate::gp::GpConfig;
use crate::maps::{MapsConfig, OodConfig};
use crate::risk::AlphaAdaptConfig;
use crate::roughness::legged::VelocityTrackingConfig;
use crate::roughness::RoughnessConfig;
use serde::{Deserialize, Serialize};

/// Where the roughness signal comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoughnessSource {
    /// Band power of IMU (and shock) samples pushed with `push_imu` / `push_shock`.
    Imu,
    /// Values pushed with `push_roughness` (any externally computed cost, such as WVN's).
    External,
    /// The legged robots' velocity-tracking-error cost from `push_velocity_tracking`
    /// (reference §3.3); one value per `roughness.hop_s`, for the window of `roughness.window_s` before it.
    VelocityTracking,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Tyre (or foot) contact points in the robot frame (metres). Reference ATV:
    /// front 0.59, back −2.41, ±0.72 lateral, 1.85 below the odometry frame.
    pub tyre_points_m: Vec<[f64; 3]>,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            tyre_points_m: vec![[0.59, 0.72, -1.85], [0.59, -0.72, -1.85], [-2.41, 0.72, -1.85], [-2.41, -0.72, -1.85]],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EngineConfig {
    /// Refit the GPs every this many `update()` calls (the reference: 10 ticks at 10 Hz = 1 Hz).
    pub refit_every_updates: u64,
    /// Odometry kept for pairing roughness windows with tyre cells (seconds).
    pub pose_history_s: f64,
    /// Poses are not interpolated across a longer gap (seconds).
    pub max_pose_gap_s: f64,
    /// Poses sampled across each roughness window to find the cells under the tyres.
    pub tyre_samples_per_window: usize,
    /// Learn online. When false, the buffer and the GPs stay as they are (a model trained
    /// beforehand, then frozen) and α_S keeps its initial value; the maps still follow the robot.
    pub learn: bool,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            refit_every_updates: 10,
            pose_history_s: 10.0,
            max_pose_gap_s: 0.5,
            tyre_samples_per_window: 5,
            learn: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelConfig {
    /// Buffer rows per one-shot label, at speeds 0, spacing, 2·spacing, … Reference: 8.
    pub copies: usize,
    /// Speed step between copies (m/s). Reference: 1.2.
    pub speed_spacing_mps: f64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        LabelConfig { copies: 8, speed_spacing_mps: 1.2 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SalonConfig {
    pub map: MapConfig,
    pub fusion: FusionConfig,
    pub roughness_source: RoughnessSource,
    pub roughness: RoughnessConfig,
    pub velocity_tracking: VelocityTrackingConfig,
    pub buffer: BufferConfig,
    pub cost_gp: GpConfig,
    pub speed_gp: GpConfig,
    pub maps: MapsConfig,
    pub ood: OodConfig,
    pub alpha: AlphaAdaptConfig,
    pub robot: RobotConfig,
    pub engine: EngineConfig,
    pub labels: LabelConfig,
}

impl Default for SalonConfig {
    fn default() -> Self {
        SalonConfig {
            map: MapConfig::default(),
            fusion: FusionConfig::default(),
            roughness_source: RoughnessSource::Imu,
            roughness: RoughnessConfig::default(),
            velocity_tracking: VelocityTrackingConfig::default(),
            buffer: BufferConfig::default(),
            cost_gp: GpConfig { lengthscales: vec![3.0], ..GpConfig::default() },
            speed_gp: GpConfig { lengthscales: vec![1.5], ..GpConfig::default() },
            maps: MapsConfig::default(),
            ood: OodConfig::default(),
            alpha: AlphaAdaptConfig::default(),
            robot: RobotConfig::default(),
            engine: EngineConfig::default(),
            labels: LabelConfig::default(),
        }
    }
}

impl SalonConfig {
    /// Checks every section; the error names the offending field.
    pub fn validate(&self) -> Result<()> {
        self.map.cells_per_side()?;
        self.fusion.validate()?;
        if self.roughness_source == RoughnessSource::Imu {
            self.roughness.validate()?;
        }
        self.buffer.validate()?;
        self.cost_gp.validate("cost_gp")?;
        self.speed_gp.validate("speed_gp")?;
        self.maps.validate()?;
        self.ood.validate()?;
        self.alpha.validate()?;
        if self.robot.tyre_points_m.is_empty() {
            return Err(CoreError::config("robot.tyre_points_m", "at least one contact point is needed"));
        }
        if self.robot.tyre_points_m.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CoreError::config("robot.tyre_points_m", "coordinates must be finite"));
        }
        if self.engine.refit_every_updates == 0 {
            return Err(CoreError::config("engine.refit_every_updates", "must be at least 1"));
        }
        if self.engine.tyre_samples_per_window == 0 {
            return Err(CoreError::config("engine.tyre_samples_per_window", "must be at least 1"));
        }
        crate::error::check_positive("engine.pose_history_s", self.engine.pose_history_s)?;
        crate::error::check_positive("engine.max_pose_gap_s", self.engine.max_pose_gap_s)?;
        if self.engine.pose_history_s < self.roughness.window_s {
            return Err(CoreError::config("engine.pose_history_s", "must cover at least one roughness window"));
        }
        if self.labels.copies == 0 {
            return Err(CoreError::config("labels.copies", "must be at least 1"));
        }
        if !(self.labels.speed_spacing_mps >= 0.0 && self.labels.speed_spacing_mps.is_finite()) {
            return Err(CoreError::config("labels.speed_spacing_mps", "must be ≥ 0"));
        }
        Ok(())
    }
}
