//! The quarter-car model: a sprung mass on a spring and damper over an
//! unsprung mass on a tyre spring, driven by the road height under the wheel.
//!
//! ```text
//! m_s z̈_s = −k_s (z_s − z_u) − c_s (ż_s − ż_u)
//! m_u z̈_u =  k_s (z_s − z_u) + c_s (ż_s − ż_u) − k_t (z_u − z_r)
//! ```
//!
//! Integrated with RK4 at a fixed substep. `acceleration_gain` is the
//! analytic frequency response |Z̈_s / Z_r|, used for the tests and for the
//! ground-truth roughness of each terrain class.

use crate::error::{positive, Result};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuarterCarConfig {
    pub sprung_mass_kg: f64,
    pub unsprung_mass_kg: f64,
    pub spring_n_per_m: f64,
    pub damper_ns_per_m: f64,
    pub tyre_n_per_m: f64,
}

impl Default for QuarterCarConfig {
    /// One corner of an ATV (about 600 kg in all).
    fn default() -> Self {
        QuarterCarConfig {
            sprung_mass_kg: 150.0,
            unsprung_mass_kg: 20.0,
            spring_n_per_m: 15_000.0,
            damper_ns_per_m: 1_200.0,
            tyre_n_per_m: 150_000.0,
        }
    }
}

impl QuarterCarConfig {
    pub fn validate(&self, field: &str) -> Result<()> {
        positive(&format!("{field}.sprung_mass_kg"), self.sprung_mass_kg)?;
        positive(&format!("{field}.unsprung_mass_kg"), self.unsprung_mass_kg)?;
        positive(&format!("{field}.spring_n_per_m"), self.spring_n_per_m)?;
        positive(&format!("{field}.damper_ns_per_m"), self.damper_ns_per_m)?;
        positive(&format!("{field}.tyre_n_per_m"), self.tyre_n_per_m)
    }

    /// |Z̈_s(ω) / Z_r(ω)| at angular frequency ω (1/s²).
    pub fn acceleration_gain(&self, omega: f64) -> f64 {
        // Complex numbers as (re, im).
        let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let (ms, mu, k, c, kt) =
            (self.sprung_mass_kg, self.unsprung_mass_kg, self.spring_n_per_m, self.damper_ns_per_m, self.tyre_n_per_m);
        let coupling = (k, omega * c);
        let a = (k - omega * omega * ms, omega * c);
        let b = (k + kt - omega * omega * mu, omega * c);
        let ab = mul(a, b);
        let cc = mul(coupling, coupling);
        let den = (ab.0 - cc.0, ab.1 - cc.1);
        let num = (kt * coupling.0, kt * coupling.1);
        let ratio = (num.0.hypot(num.1)) / den.0.hypot(den.1);
        omega * omega * ratio
    }
}

/// State of one corner: positions relative to static equilibrium (m) and velocities.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct QuarterCar {
    pub sprung: f64,
    pub sprung_velocity: f64,
    pub unsprung: f64,
    pub unsprung_velocity: f64,
    /// The last computed sprung-mass acceleration (m/s²).
    pub sprung_acceleration: f64,
}

impl QuarterCar {
    fn derivative(c: &QuarterCarConfig, s: [f64; 4], road: f64) -> [f64; 4] {
        let [zs, vs, zu, vu] = s;
        let suspension = c.spring_n_per_m * (zs - zu) + c.damper_ns_per_m * (vs - vu);
        let tyre = c.tyre_n_per_m * (zu - road);
        [vs, -suspension / c.sprung_mass_kg, vu, (suspension - tyre) / c.unsprung_mass_kg]
    }

    /// Advances by `dt` with the road height moving linearly from `road_start` to `road_end`.
    pub fn step(&mut self, config: &QuarterCarConfig, road_start: f64, road_end: f64, dt: f64) {
        let s = [self.sprung, self.sprung_velocity, self.unsprung, self.unsprung_velocity];
        let mid = 0.5 * (road_start + road_end);
        let add =
            |a: [f64; 4], b: [f64; 4], h: f64| [a[0] + h * b[0], a[1] + h * b[1], a[2] + h * b[2], a[3] + h * b[3]];
        let k1 = Self::derivative(config, s, road_start);
        let k2 = Self::derivative(config, add(s, k1, 0.5 * dt), mid);
        let k3 = Self::derivative(config, add(s, k2, 0.5 * dt), mid);
        let k4 = Self::derivative(config, add(s, k3, dt), road_end);
        let next: Vec<f64> = (0..4).map(|i| s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).collect();
        self.sprung = next[0];
        self.sprung_velocity = next[1];
        self.unsprung = next[2];
        self.unsprung_velocity = next[3];
        self.sprung_acceleration = Self::derivative(config, [next[0], next[1], next[2], next[3]], road_end)[1];
    }

    /// Suspension travel (compression positive), metres from static equilibrium.
    pub fn travel_m(&self) -> f64 {
        self.unsprung - self.sprung
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulated_response_to_a_sinusoidal_road_matches_the_analytic_gain() {
        let c = QuarterCarConfig::default();
        // A 0.2 m wavelength bump pattern driven over at 2 m/s → 10 Hz.
        for (wavelength, speed) in [(2.0, 3.0), (0.5, 2.0), (0.2, 2.0), (1.0, 1.0)] {
            let f = speed / wavelength;
            let omega = std::f64::consts::TAU * f;
            let amplitude = 0.01;
            let dt = 1e-4;
            let mut q = QuarterCar::default();
            let road = |t: f64| amplitude * (omega * t).sin();
            let settle = 10.0;
            let mut peak: f64 = 0.0;
            let mut t = 0.0;
            while t < settle + 5.0 / f + 1.0 {
                q.step(&c, road(t), road(t + dt), dt);
                t += dt;
                if t > settle {
                    peak = peak.max(q.sprung_acceleration.abs());
                }
            }
            let expected = amplitude * c.acceleration_gain(omega);
            assert!((peak - expected).abs() / expected < 0.01, "{f} Hz: simulated {peak}, analytic {expected}");
        }
    }

    #[test]
    fn gain_is_one_at_low_frequency_in_displacement_terms() {
        // At ω → 0 the body follows the road: |Z_s / Z_r| → 1, so the acceleration gain → ω².
        let c = QuarterCarConfig::default();
        let omega = 0.01;
        assert!((c.acceleration_gain(omega) / (omega * omega) - 1.0).abs() < 1e-4);
        assert!(QuarterCarConfig { damper_ns_per_m: -1.0, ..c }.validate("q").is_err());
    }
}
