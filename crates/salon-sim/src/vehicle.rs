//! Vehicle models: an Ackermann kinematic bicycle (the ATV), a skid-steer base
//! (the wheelchair) and an omnidirectional legged base (the quadruped) whose
//! achieved velocity falls short of the command on rough terrain. Commands
//! pass through first-order actuator lags and limits.

use crate::error::{config_error, positive, Result};
use crate::suspension::QuarterCarConfig;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleKind {
    Ackermann,
    SkidSteer,
    Legged,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub kind: VehicleKind,
    /// Ackermann: front-to-rear axle distance (the robot origin is the rear axle's centre).
    pub wheelbase_m: f64,
    /// Left-to-right wheel (or foot) distance.
    pub track_m: f64,
    pub max_steer_rad: f64,
    pub max_speed_mps: f64,
    pub max_yaw_rate_rps: f64,
    pub max_accel_mps2: f64,
    /// First-order lag of the speed and of the steering (or yaw-rate) actuators.
    pub speed_lag_s: f64,
    pub steer_lag_s: f64,
    /// Footprint rectangle in the robot frame: [x_min, x_max, y_min, y_max].
    pub footprint_m: [f64; 4],
    /// Wheel or foot contact points in the robot frame (x, y).
    pub contact_points_m: Vec<[f64; 2]>,
    /// Height of the robot origin above the ground.
    pub base_height_m: f64,
    pub suspension: QuarterCarConfig,
    /// Fraction of the commanded velocity and turn lost to slip per ISO 8608 class step above A
    /// (rough, loose ground: 7.5 % on class F at 0.015).
    pub slip_per_iso_step: f64,
}

impl VehicleConfig {
    pub fn atv() -> VehicleConfig {
        VehicleConfig {
            kind: VehicleKind::Ackermann,
            wheelbase_m: 2.0,
            track_m: 1.3,
            max_steer_rad: 0.5,
            max_speed_mps: 10.0,
            max_yaw_rate_rps: 1.5,
            max_accel_mps2: 3.0,
            speed_lag_s: 0.5,
            steer_lag_s: 0.2,
            footprint_m: [-0.5, 2.5, -0.8, 0.8],
            contact_points_m: vec![[2.0, 0.65], [2.0, -0.65], [0.0, 0.65], [0.0, -0.65]],
            base_height_m: 0.6,
            suspension: QuarterCarConfig::default(),
            slip_per_iso_step: 0.015,
        }
    }

    pub fn wheelchair() -> VehicleConfig {
        VehicleConfig {
            kind: VehicleKind::SkidSteer,
            wheelbase_m: 0.5,
            track_m: 0.55,
            max_steer_rad: 0.0,
            max_speed_mps: 1.5,
            max_yaw_rate_rps: 1.2,
            max_accel_mps2: 1.0,
            speed_lag_s: 0.3,
            steer_lag_s: 0.2,
            footprint_m: [-0.35, 0.45, -0.35, 0.35],
            contact_points_m: vec![[0.3, 0.25], [0.3, -0.25], [-0.2, 0.25], [-0.2, -0.25]],
            base_height_m: 0.4,
            suspension: QuarterCarConfig {
                sprung_mass_kg: 30.0,
                unsprung_mass_kg: 3.0,
                spring_n_per_m: 30_000.0,
                damper_ns_per_m: 400.0,
                tyre_n_per_m: 60_000.0,
            },
            slip_per_iso_step: 0.015,
        }
    }

    pub fn quadruped() -> VehicleConfig {
        VehicleConfig {
            kind: VehicleKind::Legged,
            wheelbase_m: 0.6,
            track_m: 0.4,
            max_steer_rad: 0.0,
            max_speed_mps: 1.5,
            max_yaw_rate_rps: 1.0,
            max_accel_mps2: 1.5,
            speed_lag_s: 0.25,
            steer_lag_s: 0.2,
            footprint_m: [-0.45, 0.45, -0.3, 0.3],
            contact_points_m: vec![[0.35, 0.2], [0.35, -0.2], [-0.35, 0.2], [-0.35, -0.2]],
            base_height_m: 0.5,
            suspension: QuarterCarConfig {
                sprung_mass_kg: 12.0,
                unsprung_mass_kg: 1.5,
                spring_n_per_m: 8_000.0,
                damper_ns_per_m: 150.0,
                tyre_n_per_m: 40_000.0,
            },
            slip_per_iso_step: 0.1,
        }
    }

    pub fn preset(name: &str) -> Result<VehicleConfig> {
        match name {
            "atv" => Ok(VehicleConfig::atv()),
            "wheelchair" => Ok(VehicleConfig::wheelchair()),
            "quadruped" => Ok(VehicleConfig::quadruped()),
            other => {
                Err(config_error("vehicle", format!("unknown preset `{other}` (known: atv, wheelchair, quadruped)")))
            }
        }
    }

    pub fn validate(&self) -> Result<()> {
        positive("vehicle.wheelbase_m", self.wheelbase_m)?;
        positive("vehicle.track_m", self.track_m)?;
        positive("vehicle.max_speed_mps", self.max_speed_mps)?;
        positive("vehicle.max_yaw_rate_rps", self.max_yaw_rate_rps)?;
        positive("vehicle.max_accel_mps2", self.max_accel_mps2)?;
        positive("vehicle.speed_lag_s", self.speed_lag_s)?;
        positive("vehicle.steer_lag_s", self.steer_lag_s)?;
        positive("vehicle.base_height_m", self.base_height_m)?;
        if self.kind == VehicleKind::Ackermann {
            positive("vehicle.max_steer_rad", self.max_steer_rad)?;
        }
        let [x0, x1, y0, y1] = self.footprint_m;
        if !(x1 > x0 && y1 > y0) {
            return Err(config_error("vehicle.footprint_m", "need x_min < x_max and y_min < y_max"));
        }
        if self.contact_points_m.is_empty() {
            return Err(config_error("vehicle.contact_points_m", "at least one contact point"));
        }
        for (i, p) in self.contact_points_m.iter().enumerate() {
            if !(p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1) {
                return Err(config_error(
                    &format!("vehicle.contact_points_m[{i}]"),
                    format!("{p:?} lies outside the footprint {:?}", self.footprint_m),
                ));
            }
        }
        if !(0.0..=0.12).contains(&self.slip_per_iso_step) {
            return Err(config_error("vehicle.slip_per_iso_step", "must lie in [0, 0.12] so that class H still moves"));
        }
        self.suspension.validate("vehicle.suspension")
    }
}

/// What the controller asks for.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Command {
    /// Forward speed (m/s).
    pub speed_mps: f64,
    /// Ackermann: steering angle (rad). Skid-steer and legged: yaw rate (rad/s).
    pub steer: f64,
    /// Legged only: sideways speed (m/s).
    pub lateral_mps: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    /// Achieved body-frame velocities.
    pub vx: f64,
    pub vy: f64,
    pub yaw_rate: f64,
    /// Actuator states after the lag, before terrain losses.
    pub speed_actuator: f64,
    pub lateral_actuator: f64,
    pub steer_actuator: f64,
    /// Forward acceleration of the last step (m/s²).
    pub accel: f64,
}

impl VehicleState {
    pub fn at(x: f64, y: f64, yaw: f64) -> VehicleState {
        VehicleState { x, y, yaw, ..Default::default() }
    }

    /// A robot-frame point in the world plane.
    pub fn to_world(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }

    /// Advances by `dt`. `iso_step` is the ISO class index (A = 0) under the base,
    /// used by the legged model's slip.
    pub fn step(&mut self, config: &VehicleConfig, command: &Command, iso_step: usize, dt: f64) {
        let lag = |state: f64, target: f64, tau: f64| state + (target - state) * (dt / tau).min(1.0);
        let target_speed = command.speed_mps.clamp(-config.max_speed_mps, config.max_speed_mps);
        let before = self.speed_actuator;
        let lagged = lag(self.speed_actuator, target_speed, config.speed_lag_s);
        let max_dv = config.max_accel_mps2 * dt;
        self.speed_actuator = before + (lagged - before).clamp(-max_dv, max_dv);
        match config.kind {
            // On loose and rough ground the wheels slip: the body moves and turns less than the
            // actuators ask (the planner's model knows nothing of it).
            VehicleKind::Ackermann => {
                let steer = command.steer.clamp(-config.max_steer_rad, config.max_steer_rad);
                self.steer_actuator = lag(self.steer_actuator, steer, config.steer_lag_s);
                let keep = (1.0 - config.slip_per_iso_step * iso_step as f64).max(0.0);
                self.vx = self.speed_actuator * keep;
                self.vy = 0.0;
                self.yaw_rate = self.vx * self.steer_actuator.tan() / config.wheelbase_m * keep;
            }
            VehicleKind::SkidSteer => {
                self.steer_actuator = lag(
                    self.steer_actuator,
                    command.steer.clamp(-config.max_yaw_rate_rps, config.max_yaw_rate_rps),
                    config.steer_lag_s,
                );
                let keep = (1.0 - config.slip_per_iso_step * iso_step as f64).max(0.0);
                self.vx = self.speed_actuator * keep;
                self.vy = 0.0;
                self.yaw_rate = self.steer_actuator * keep;
            }
            VehicleKind::Legged => {
                self.steer_actuator = lag(
                    self.steer_actuator,
                    command.steer.clamp(-config.max_yaw_rate_rps, config.max_yaw_rate_rps),
                    config.steer_lag_s,
                );
                self.lateral_actuator = lag(
                    self.lateral_actuator,
                    command.lateral_mps.clamp(-config.max_speed_mps, config.max_speed_mps),
                    config.speed_lag_s,
                );
                let keep = 1.0 - config.slip_per_iso_step * iso_step as f64;
                self.vx = self.speed_actuator * keep;
                self.vy = self.lateral_actuator * keep;
                self.yaw_rate = self.steer_actuator * keep;
            }
        }
        self.accel = (self.speed_actuator - before) / dt;
        let (s, c) = self.yaw.sin_cos();
        self.x += (c * self.vx - s * self.vy) * dt;
        self.y += (s * self.vx + c * self.vy) * dt;
        self.yaw = (self.yaw + self.yaw_rate * dt + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ackermann_turns_on_the_bicycle_model_circle() {
        let cfg = VehicleConfig::atv();
        let mut s = VehicleState::at(0.0, 0.0, 0.0);
        let cmd = Command { speed_mps: 4.0, steer: 0.3, lateral_mps: 0.0 };
        for _ in 0..20_000 {
            s.step(&cfg, &cmd, 0, 0.001);
        }
        // Steady state: yaw rate v · tan δ / L.
        assert!((s.yaw_rate - 4.0 * 0.3f64.tan() / 2.0).abs() < 1e-6);
        assert!((s.vx - 4.0).abs() < 1e-6);
    }

    #[test]
    fn legged_base_falls_short_on_rough_terrain() {
        let cfg = VehicleConfig::quadruped();
        let cmd = Command { speed_mps: 1.0, steer: 0.0, lateral_mps: 0.0 };
        let (mut smooth, mut rough) = (VehicleState::default(), VehicleState::default());
        for _ in 0..5000 {
            smooth.step(&cfg, &cmd, 0, 0.001);
            rough.step(&cfg, &cmd, 4, 0.001);
        }
        assert!((smooth.vx - 1.0).abs() < 1e-3 && (rough.vx - 0.6).abs() < 1e-3, "{} {}", smooth.vx, rough.vx);
    }

    #[test]
    fn a_wheel_outside_the_footprint_is_refused() {
        let mut cfg = VehicleConfig::atv();
        cfg.contact_points_m[2] = [-3.0, 0.65];
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("vehicle.contact_points_m[2]"), "{e}");
        let mut cfg = VehicleConfig::wheelchair();
        cfg.track_m = -1.0;
        assert!(cfg.validate().unwrap_err().to_string().contains("vehicle.track_m"));
        assert!(VehicleConfig::preset("tank").is_err());
    }
}
