//! ISO 8608 road-roughness profiles: displacement PSD
//! `G_d(n) = G_d(n₀) · (n / n₀)^−2`, n₀ = 0.1 cycles/m, with `G_d(n₀)` the
//! geometric mean of each class A–H. A profile is synthesised as a sum of
//! cosines with seeded random phases, whose one-sided PSD is `G_d`.

use crate::error::{config_error, Result};
use serde::{Deserialize, Serialize};

pub const N0_CYCLES_PER_M: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum IsoClass {
    A,
    B,
    C,
    D,
    E,
    F,
    G,
    H,
}

impl IsoClass {
    /// `G_d(n₀)` in m³ (geometric mean of the class range: 16·10⁻⁶ for A, ×4 per class).
    pub fn gd_n0(self) -> f64 {
        16e-6 * 4f64.powi(self as i32)
    }
    pub fn from_letter(s: &str) -> Option<IsoClass> {
        use IsoClass::*;
        [A, B, C, D, E, F, G, H].into_iter().find(|c| format!("{c:?}") == s)
    }
}

/// Displacement PSD at spatial frequency `n` (cycles/m), in m³.
pub fn displacement_psd(gd_n0: f64, n: f64) -> f64 {
    gd_n0 * (n / N0_CYCLES_PER_M).powi(-2)
}

/// A periodic 1-D road profile h(s), sampled every `spacing_m` and looked up
/// by linear interpolation. It is synthesised by an inverse FFT: one cosine per
/// frequency `k / length` inside `[n_min, n_max]`, amplitude `√(2 G_d(n) Δn)`
/// (a cosine of amplitude A carries power A²/2), seeded random phase.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileTable {
    heights: Vec<f64>,
    spacing_m: f64,
}

impl ProfileTable {
    pub fn iso(gd_n0: f64, n_min: f64, n_max: f64, length_m: f64, spacing_m: f64, seed: u64) -> Result<ProfileTable> {
        crate::error::positive("profile.length_m", length_m)?;
        crate::error::positive("profile.spacing_m", spacing_m)?;
        if !(n_min > 0.0 && n_max > n_min) {
            return Err(config_error("profile.band", format!("need 0 < n_min < n_max, got {n_min}, {n_max}")));
        }
        let n = 2 * ((length_m / spacing_m / 2.0).round().max(2.0) as usize);
        let length = n as f64 * spacing_m;
        let dn = 1.0 / length;
        let mut rng = salon_core::rng::SeededRng::new(seed);
        let mut spectrum = vec![realfft::num_complex::Complex::new(0.0, 0.0); n / 2 + 1];
        for (k, bin) in spectrum.iter_mut().enumerate().take(n / 2).skip(1) {
            let phase = std::f64::consts::TAU * rng.uniform();
            let f = k as f64 * dn;
            if f < n_min || f > n_max {
                continue;
            }
            let amplitude = (2.0 * displacement_psd(gd_n0, f) * dn).sqrt();
            *bin = realfft::num_complex::Complex::from_polar(0.5 * amplitude, phase);
        }
        let mut heights = vec![0.0; n];
        realfft::RealFftPlanner::<f64>::new()
            .plan_fft_inverse(n)
            .process(&mut spectrum, &mut heights)
            .map_err(|e| config_error("profile", format!("inverse FFT failed: {e}")))?;
        Ok(ProfileTable { heights, spacing_m })
    }

    /// A flat profile (rigid, perfectly smooth ground).
    pub fn flat() -> ProfileTable {
        ProfileTable { heights: vec![0.0, 0.0], spacing_m: 1.0 }
    }

    pub fn height(&self, s: f64) -> f64 {
        let n = self.heights.len();
        let u = s / self.spacing_m;
        let i = u.floor();
        let t = u - i;
        let i0 = (i as i64).rem_euclid(n as i64) as usize;
        let i1 = (i0 + 1) % n;
        self.heights[i0] * (1.0 - t) + self.heights[i1] * t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use salon_core::roughness::spectral::{Detrend, Welch};

    #[test]
    fn class_constants_follow_iso_8608() {
        assert!((IsoClass::A.gd_n0() - 16e-6).abs() < 1e-12);
        assert!((IsoClass::C.gd_n0() - 256e-6).abs() < 1e-12);
        assert!((IsoClass::H.gd_n0() - 262144e-6).abs() < 1e-9);
        assert_eq!(IsoClass::from_letter("D"), Some(IsoClass::D));
    }

    #[test]
    fn a_generated_profile_has_the_iso_psd() {
        let gd = IsoClass::D.gd_n0();
        let p = ProfileTable::iso(gd, 0.05, 5.0, 2000.0, 0.01, 3).unwrap();
        // Sample every 0.05 m over 2 km: spatial rate 20 samples/m.
        let fs = 20.0;
        let x: Vec<f64> = (0..40_000).map(|i| p.height(i as f64 / fs)).collect();
        let w = Welch::new(1024, 512, Detrend::Constant).unwrap();
        let s = w.psd(&x, fs).unwrap();
        // Average the estimate over octave bands and compare with G_d.
        for (lo, hi) in [(0.1, 0.2), (0.2, 0.4), (0.4, 0.8), (0.8, 1.6), (1.6, 3.2)] {
            let (mut est, mut truth, mut n) = (0.0, 0.0, 0.0);
            for (f, d) in s.freqs_hz.iter().zip(&s.density) {
                if *f >= lo && *f < hi {
                    est += d;
                    truth += displacement_psd(gd, *f);
                    n += 1.0;
                }
            }
            let ratio = est / truth;
            assert!((0.8..1.25).contains(&ratio), "band [{lo}, {hi}) cycles/m: estimate/ISO = {ratio} over {n} bins");
        }
    }
}
