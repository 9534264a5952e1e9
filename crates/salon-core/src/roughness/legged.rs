//! Velocity-tracking-error cost for legged robots (reference §3.3, after WVN):
//! the squared error between commanded and measured twist, smoothed by a 1-D
//! Kalman filter with Huber outlier down-weighting, mapped through a sigmoid
//! to a traversability, and `cost = 1 − traversability`.
//!
//! WVN hard-codes slope 20 and cutoff 0.25 (its issue #310: the value saturates
//! on easy terrain); here every constant is configuration.

use crate::error::{check_positive, CoreError, Result};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityTrackingConfig {
    /// Which twist components count: [vx, vy, vz, wx, wy, wz]. WVN: vx, vy and wz.
    pub components: [bool; 6],
    /// The error is divided by this (m/s). WVN: the robot's maximum speed.
    pub max_velocity_mps: f64,
    pub process_variance: f64,
    pub measurement_variance: f64,
    pub initial_variance: f64,
    /// Innovations beyond this many standard deviations are down-weighted (Huber).
    pub huber_delta: f64,
    pub sigmoid_slope: f64,
    pub sigmoid_cutoff: f64,
    /// Traversability is clamped to [min_traversability, 1].
    pub min_traversability: f64,
}

impl Default for VelocityTrackingConfig {
    fn default() -> Self {
        VelocityTrackingConfig {
            components: [true, true, false, false, false, true],
            max_velocity_mps: 1.0,
            process_variance: 0.1,
            measurement_variance: 10.0,
            initial_variance: 0.1,
            huber_delta: 0.5,
            sigmoid_slope: 20.0,
            sigmoid_cutoff: 0.25,
            min_traversability: 0.001,
        }
    }
}

/// The filter state; feed one (command, measurement) pair per control tick.
#[derive(Debug, Clone)]
pub struct VelocityTrackingCost {
    config: VelocityTrackingConfig,
    estimate: f64,
    variance: f64,
    started: bool,
}

impl VelocityTrackingCost {
    pub fn new(config: VelocityTrackingConfig) -> Result<Self> {
        check_positive("velocity_tracking.max_velocity_mps", config.max_velocity_mps)?;
        check_positive("velocity_tracking.process_variance", config.process_variance)?;
        check_positive("velocity_tracking.measurement_variance", config.measurement_variance)?;
        check_positive("velocity_tracking.initial_variance", config.initial_variance)?;
        check_positive("velocity_tracking.huber_delta", config.huber_delta)?;
        if !config.components.iter().any(|&c| c) {
            return Err(CoreError::config("velocity_tracking.components", "select at least one twist component"));
        }
        crate::error::check_unit_interval("velocity_tracking.min_traversability", config.min_traversability)?;
        let variance = config.initial_variance;
        Ok(VelocityTrackingCost { config, estimate: 0.0, variance, started: false })
    }

    /// The raw error: mean squared difference over the selected components, over max velocity.
    pub fn raw_error(&self, commanded: &[f64; 6], measured: &[f64; 6]) -> f64 {
        let mut sum = 0.0;
        let mut n = 0;
        for i in 0..6 {
            if self.config.components[i] {
                sum += (commanded[i] - measured[i]).powi(2);
                n += 1;
            }
        }
        sum / n as f64 / self.config.max_velocity_mps
    }

    /// Updates the filter and returns the cost in [0, 1 − min_traversability].
    pub fn update(&mut self, commanded: &[f64; 6], measured: &[f64; 6]) -> Result<f64> {
        crate::error::check_finite("velocity command/measurement", commanded.iter().chain(measured).copied())?;
        let z = self.raw_error(commanded, measured);
        if !self.started {
            self.estimate = z;
            self.started = true;
        } else {
            // Predict (random walk), then correct with a Huber-weighted measurement.
            self.variance += self.config.process_variance;
            let innovation = z - self.estimate;
            let s = self.variance + self.config.measurement_variance;
            let normalised = innovation.abs() / s.sqrt();
            let r = if normalised > self.config.huber_delta {
                self.config.measurement_variance * normalised / self.config.huber_delta
            } else {
                self.config.measurement_variance
            };
            let gain = self.variance / (self.variance + r);
            self.estimate += gain * innovation;
            self.variance *= 1.0 - gain;
        }
        Ok(1.0 - self.traversability_of(self.estimate))
    }

    /// `clamp(sigmoid(−slope · (e − cutoff)), min_traversability, 1)`.
    pub fn traversability_of(&self, error: f64) -> f64 {
        let c = &self.config;
        let t = 1.0 / (1.0 + (c.sigmoid_slope * (error - c.sigmoid_cutoff)).exp());
        t.clamp(c.min_traversability, 1.0)
    }

    pub fn filtered_error(&self) -> f64 {
        self.estimate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_one_half_at_the_cutoff_and_monotone() {
        let c = VelocityTrackingCost::new(VelocityTrackingConfig::default()).unwrap();
        assert!((c.traversability_of(0.25) - 0.5).abs() < 1e-12);
        // sigmoid(−20 · (0.3 − 0.25)) = 1 / (1 + e)
        assert!((c.traversability_of(0.3) - 1.0 / (1.0 + 1f64.exp())).abs() < 1e-12);
        assert!(c.traversability_of(0.0) > c.traversability_of(0.2));
        assert_eq!(c.traversability_of(10.0), 0.001);
    }

    #[test]
    fn perfect_tracking_costs_little_and_a_stall_costs_a_lot() {
        let mut good = VelocityTrackingCost::new(VelocityTrackingConfig::default()).unwrap();
        let mut bad = good.clone();
        let cmd = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut cg = 0.0;
        let mut cb = 0.0;
        for _ in 0..200 {
            cg = good.update(&cmd, &cmd).unwrap();
            cb = bad.update(&cmd, &[0.0; 6]).unwrap();
        }
        // Error of a full stall: (1² + 0 + 0) / 3 / 1 = 1/3, above the cutoff.
        assert!((bad.filtered_error() - 1.0 / 3.0).abs() < 1e-3);
        assert!(cg < 0.01 && cb > 0.8, "{cg} {cb}");
        assert!(good.update(&[f64::NAN; 6], &cmd).is_err());
    }

    #[test]
    fn the_filter_damps_a_single_outlier() {
        let mut f = VelocityTrackingCost::new(VelocityTrackingConfig::default()).unwrap();
        let cmd = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for _ in 0..50 {
            f.update(&cmd, &[0.9, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        }
        let before = f.filtered_error();
        f.update(&cmd, &[-3.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        let raw = f.raw_error(&cmd, &[-3.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(f.filtered_error() - before < 0.1 * (raw - before), "outlier moved the estimate too far");
    }
}
