//! Risk: the Gaussian CVaR adjustment `μ + σ · φ(Φ⁻¹(α)) / (1 − α)` (paper
//! Eq. 4), and the adaptive speed-risk level α_S (reference §5.4).
//!
//! The paper and the reference multiply the factor by the *variance*; the
//! textbook Gaussian CVaR uses the standard deviation. σ is the default here;
//! `CvarForm::Variance` reproduces the reference.

use crate::error::{check_positive, CoreError, Result};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, SQRT_2};

/// Standard normal density.
pub fn normal_pdf(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * PI).sqrt()
}

/// erfc(x) for x ≥ 0: a positive-term series for small x, Lentz's continued fraction beyond.
fn erfc_nonnegative(x: f64) -> f64 {
    if x < 2.5 {
        // erf(x) = 2/√π · e^{−x²} · Σ 2ⁿ x^{2n+1} / (1·3·…·(2n+1)); every term positive.
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term > 1e-17 * sum {
            n += 1.0;
            term *= 2.0 * x * x / (2.0 * n + 1.0);
            sum += term;
        }
        1.0 - 2.0 / PI.sqrt() * (-x * x).exp() * sum
    } else {
        // erfc(x) = e^{−x²}/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + …))))
        let tiny = 1e-300;
        let mut f = x;
        let mut c = x;
        let mut d = 0.0;
        for k in 1..200 {
            let a = k as f64 / 2.0;
            d = x + a * d;
            d = if d.abs() < tiny { tiny } else { d };
            c = x + a / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (-x * x).exp() / PI.sqrt() / f
    }
}

/// Standard normal cumulative distribution Φ(z).
pub fn normal_cdf(z: f64) -> f64 {
    if z.is_nan() {
        return f64::NAN;
    }
    if z >= 0.0 {
        1.0 - 0.5 * erfc_nonnegative(z / SQRT_2)
    } else {
        0.5 * erfc_nonnegative(-z / SQRT_2)
    }
}

/// Φ⁻¹(p): Abramowitz–Stegun 26.2.23 as a start, refined by Newton steps on Φ.
pub fn normal_ppf(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return match p {
            0.0 => f64::NEG_INFINITY,
            1.0 => f64::INFINITY,
            _ => f64::NAN,
        };
    }
    let q = p.min(1.0 - p);
    let t = (-2.0 * q.ln()).sqrt();
    let mut z = t
        - (2.515517 + 0.802853 * t + 0.010328 * t * t) / (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t);
    if p < 0.5 {
        z = -z;
    }
    for _ in 0..50 {
        let err = normal_cdf(z) - p;
        let step = err / normal_pdf(z);
        z -= step;
        if step.abs() < 1e-15 * z.abs().max(1.0) {
            break;
        }
    }
    z
}

/// `φ(Φ⁻¹(α)) / (1 − α)`: 0 at α = 0 (the mean), growing without bound as α → 1.
pub fn cvar_factor(alpha: f64) -> f64 {
    if alpha <= 0.0 {
        return 0.0;
    }
    if alpha >= 1.0 {
        return f64::INFINITY;
    }
    normal_pdf(normal_ppf(alpha)) / (1.0 - alpha)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CvarForm {
    /// `μ + σ · factor` (the Gaussian CVaR).
    Sigma,
    /// `μ + σ² · factor` (the paper's equation and the reference code).
    Variance,
}

/// The risk-adjusted value of a Gaussian prediction.
pub fn cvar(mean: f64, variance: f64, alpha: f64, form: CvarForm) -> f64 {
    cvar_with_factor(mean, variance, cvar_factor(alpha), form)
}

/// [`cvar`] with `cvar_factor(α)` computed once by the caller, for many predictions at one α.
pub fn cvar_with_factor(mean: f64, variance: f64, factor: f64, form: CvarForm) -> f64 {
    let spread = match form {
        CvarForm::Sigma => variance.max(0.0).sqrt(),
        CvarForm::Variance => variance.max(0.0),
    };
    mean + spread * factor
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlphaAdaptConfig {
    /// α_S at start. Reference: 0.
    pub initial: f64,
    /// Added per update while roughness stays under R_max and the speed tracks the map. Reference: 0.005.
    pub increase: f64,
    /// Subtracted per update while roughness exceeds R_max. Reference: 0.02.
    pub decrease: f64,
    /// Upper limit, kept below 1 so the CVaR factor stays finite. Reference clips to 0.99 but can then add 0.01.
    pub max: f64,
    /// |speed − speedmap here| within which the robot counts as tracking the map (m/s). Reference ATV: 0.6.
    pub velocity_margin_mps: f64,
    /// Reference's low-speed boost: if |speed − map| exceeds `boost_error_mps` and the map is under
    /// `boost_below_mps`, add `boost`. 0 disables it.
    pub boost: f64,
    pub boost_error_mps: f64,
    pub boost_below_mps: f64,
    /// EMA factor of the roughness history per roughness sample. Reference: 0.2.
    pub roughness_ema: f64,
    /// EMA factor of the speed history per odometry sample. Reference: 0.1.
    pub speed_ema: f64,
    /// Starting roughness history. Reference: 0.2.
    pub roughness_initial: f64,
}

impl Default for AlphaAdaptConfig {
    fn default() -> Self {
        AlphaAdaptConfig {
            initial: 0.0,
            increase: 0.005,
            decrease: 0.02,
            max: 0.99,
            velocity_margin_mps: 0.6,
            boost: 0.01,
            boost_error_mps: 0.4,
            boost_below_mps: 2.8,
            roughness_ema: 0.2,
            speed_ema: 0.1,
            roughness_initial: 0.2,
        }
    }
}

impl AlphaAdaptConfig {
    pub fn validate(&self) -> Result<()> {
        if !(0.0..1.0).contains(&self.max) {
            return Err(CoreError::config("alpha.max", "must lie in [0, 1): α_S = 1 makes the CVaR factor infinite"));
        }
        if !(0.0..=self.max).contains(&self.initial) {
            return Err(CoreError::config("alpha.initial", "must lie in [0, alpha.max]"));
        }
        for (f, v) in
            [("alpha.increase", self.increase), ("alpha.decrease", self.decrease), ("alpha.boost", self.boost)]
        {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(CoreError::config(f, "must be ≥ 0"));
            }
        }
        check_positive("alpha.velocity_margin_mps", self.velocity_margin_mps)?;
        crate::error::check_unit_interval("alpha.roughness_ema", self.roughness_ema)?;
        crate::error::check_unit_interval("alpha.speed_ema", self.speed_ema)?;
        Ok(())
    }
}

/// The state of the α_S rule.
#[derive(Debug, Clone, PartialEq)]
pub struct AlphaAdapter {
    config: AlphaAdaptConfig,
    pub alpha: f64,
    pub roughness_history: f64,
    pub speed_history: f64,
}

impl AlphaAdapter {
    pub fn new(config: AlphaAdaptConfig) -> Result<AlphaAdapter> {
        config.validate()?;
        Ok(AlphaAdapter {
            alpha: config.initial,
            roughness_history: config.roughness_initial,
            speed_history: 0.0,
            config,
        })
    }
    pub fn observe_roughness(&mut self, r: f64) {
        if r.is_finite() {
            self.roughness_history += self.config.roughness_ema * (r - self.roughness_history);
        }
    }
    pub fn observe_speed(&mut self, s: f64) {
        if s.is_finite() {
            self.speed_history += self.config.speed_ema * (s - self.speed_history);
        }
    }
    /// One update of α_S given the speedmap value where the robot is and R_max.
    pub fn update(&mut self, speed_limit_here: f64, r_max: f64) -> f64 {
        let c = &self.config;
        let error = (self.speed_history - speed_limit_here).abs();
        if self.roughness_history < r_max && error < c.velocity_margin_mps {
            self.alpha += c.increase;
        } else if self.roughness_history > r_max {
            self.alpha -= c.decrease;
        }
        if error > c.boost_error_mps && speed_limit_here < c.boost_below_mps {
            self.alpha += c.boost;
        }
        // Clipped after every rule, so α_S never reaches 1 (the reference can, and emits NaN).
        self.alpha = self.alpha.clamp(0.0, c.max);
        self.alpha
    }
    /// Back to the start state (the reference resets α to 0 during warm-up).
    pub fn reset_alpha(&mut self) {
        self.alpha = self.config.initial;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppf_matches_known_quantiles_and_inverts_the_cdf() {
        assert!((normal_ppf(0.975) - 1.959963984540054).abs() < 1e-12);
        assert!((normal_ppf(0.5)).abs() < 1e-15);
        assert!((normal_ppf(0.001) + 3.090232306167813).abs() < 1e-11);
        for p in [1e-12, 1e-6, 0.01, 0.03, 0.3, 0.7, 0.99, 1.0 - 1e-9] {
            let z = normal_ppf(p);
            assert!((normal_cdf(z) - p).abs() <= 1e-13 * p.max(1e-3), "p={p}");
        }
        assert!((normal_cdf(1.0) - 0.8413447460685429).abs() < 1e-14);
        assert!((normal_cdf(-4.0) - 3.167124183311998e-05).abs() < 1e-18);
    }

    #[test]
    fn cvar_factor_matches_the_reference_table() {
        // Reference §5.2.
        for (a, f) in [(0.03, 0.0701), (0.25, 0.4237), (0.5, 0.7979), (0.75, 1.2711), (0.9, 1.755), (0.99, 2.665)] {
            assert!((cvar_factor(a) - f).abs() < 5e-4 * f.max(1.0), "α={a}: {}", cvar_factor(a));
        }
        assert_eq!(cvar_factor(0.0), 0.0);
        assert_eq!(cvar(1.0, 4.0, 0.5, CvarForm::Sigma), 1.0 + 2.0 * cvar_factor(0.5));
        assert_eq!(cvar(1.0, 4.0, 0.5, CvarForm::Variance), 1.0 + 4.0 * cvar_factor(0.5));
    }

    #[test]
    fn alpha_rises_while_smooth_falls_when_rough_and_stays_below_one() {
        let mut a = AlphaAdapter::new(AlphaAdaptConfig { boost: 0.0, ..Default::default() }).unwrap();
        a.roughness_history = 0.1;
        a.speed_history = 3.0;
        for _ in 0..10 {
            a.update(3.2, 0.25);
        }
        assert!((a.alpha - 0.05).abs() < 1e-12);
        a.roughness_history = 0.5;
        a.update(3.2, 0.25);
        assert!((a.alpha - 0.03).abs() < 1e-12);
        // The boost can no longer push α to 1.
        let mut b = AlphaAdapter::new(AlphaAdaptConfig::default()).unwrap();
        b.roughness_history = 0.0;
        b.speed_history = 0.0;
        for _ in 0..1000 {
            b.update(0.5, 0.25);
        }
        assert_eq!(b.alpha, 0.99);
        assert!(cvar_factor(b.alpha).is_finite());
        assert!(AlphaAdapter::new(AlphaAdaptConfig { max: 1.0, ..Default::default() }).is_err());
    }
}
