//! Welch power spectral density and band power, matching
//! `scipy.signal.welch` (periodic Hann window, one-sided density scaling) and
//! `scipy.integrate.simpson` (SciPy ≥ 1.11 rule for an even sample count).

use crate::error::{CoreError, Result};
use realfft::RealFftPlanner;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detrend {
    None,
    /// Subtract each segment's mean (SciPy's default).
    Constant,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integration {
    /// Composite Simpson; for an even number of bins, SciPy ≥ 1.11's last-interval correction.
    Simpson,
    Trapezoid,
}

/// One-sided PSD estimate: `freqs_hz[i]` and `density[i]` (unit²/Hz).
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    pub freqs_hz: Vec<f64>,
    pub density: Vec<f64>,
}

/// Periodic Hann window of length n (SciPy `get_window('hann', n)`).
pub fn hann_periodic(n: usize) -> Vec<f64> {
    (0..n).map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos()).collect()
}

/// A reusable Welch estimator for one segment length (plans the FFT once).
pub struct Welch {
    nperseg: usize,
    noverlap: usize,
    detrend: Detrend,
    window: Vec<f64>,
    window_power: f64,
    fft: std::sync::Arc<dyn realfft::RealToComplex<f64>>,
}

impl std::fmt::Debug for Welch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Welch").field("nperseg", &self.nperseg).field("noverlap", &self.noverlap).finish()
    }
}

impl Welch {
    pub fn new(nperseg: usize, noverlap: usize, detrend: Detrend) -> Result<Welch> {
        if nperseg < 2 {
            return Err(CoreError::config("roughness.segment_s", "a Welch segment needs at least 2 samples"));
        }
        if noverlap >= nperseg {
            return Err(CoreError::config("roughness.overlap", "overlap must be smaller than the segment"));
        }
        let window = hann_periodic(nperseg);
        let window_power = window.iter().map(|w| w * w).sum();
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(nperseg);
        Ok(Welch { nperseg, noverlap, detrend, window, window_power, fft })
    }

    pub fn nperseg(&self) -> usize {
        self.nperseg
    }

    /// PSD of `x` sampled at `fs_hz`. `x` must hold at least one segment.
    pub fn psd(&self, x: &[f64], fs_hz: f64) -> Result<Spectrum> {
        if x.len() < self.nperseg {
            return Err(CoreError::TooShort { what: "Welch window".into(), needed: self.nperseg, got: x.len() });
        }
        crate::error::check_finite("Welch input", x.iter().copied())?;
        let step = self.nperseg - self.noverlap;
        let segments = (x.len() - self.noverlap) / step;
        let bins = self.nperseg / 2 + 1;
        let mut density = vec![0.0f64; bins];
        let mut input = vec![0.0f64; self.nperseg];
        let mut output = self.fft.make_output_vec();
        for s in 0..segments {
            let seg = &x[s * step..s * step + self.nperseg];
            let mean = match self.detrend {
                Detrend::Constant => seg.iter().sum::<f64>() / self.nperseg as f64,
                Detrend::None => 0.0,
            };
            for ((inp, &v), &w) in input.iter_mut().zip(seg).zip(&self.window) {
                *inp = (v - mean) * w;
            }
            self.fft.process(&mut input, &mut output).map_err(|e| CoreError::Empty(format!("FFT failed: {e}")))?;
            for (d, c) in density.iter_mut().zip(&output) {
                *d += c.norm_sqr();
            }
        }
        let scale = 1.0 / (fs_hz * self.window_power * segments as f64);
        let last = bins - 1;
        let nyquist_present = self.nperseg.is_multiple_of(2);
        for (i, d) in density.iter_mut().enumerate() {
            *d *= scale;
            if i != 0 && !(nyquist_present && i == last) {
                *d *= 2.0;
            }
        }
        let freqs_hz = (0..bins).map(|i| i as f64 * fs_hz / self.nperseg as f64).collect();
        Ok(Spectrum { freqs_hz, density })
    }
}

/// `scipy.integrate.simpson(y, dx=dx)` for evenly spaced samples.
pub fn simpson(y: &[f64], dx: f64) -> f64 {
    let n = y.len();
    let basic = |stop: usize| -> f64 {
        // Pairs of intervals [i, i+2] for i = 0, 2, …, < stop.
        let mut s = 0.0;
        let mut i = 0;
        while i < stop {
            s += y[i] + 4.0 * y[i + 1] + y[i + 2];
            i += 2;
        }
        s * dx / 3.0
    };
    match n {
        0 | 1 => 0.0,
        2 => 0.5 * dx * (y[0] + y[1]),
        _ if n % 2 == 1 => basic(n - 2),
        _ => basic(n - 3) + dx * (5.0 * y[n - 1] + 8.0 * y[n - 2] - y[n - 3]) / 12.0,
    }
}

pub fn trapezoid(y: &[f64], dx: f64) -> f64 {
    if y.len() < 2 {
        return 0.0;
    }
    dx * (y.iter().sum::<f64>() - 0.5 * (y[0] + y[y.len() - 1]))
}

impl Spectrum {
    /// Integral of the density over bins with `f_min ≤ f ≤ f_max` (inclusive, as the reference selects them).
    pub fn band_power(&self, f_min_hz: f64, f_max_hz: f64, integration: Integration) -> f64 {
        let selected: Vec<f64> = self
            .freqs_hz
            .iter()
            .zip(&self.density)
            .filter(|(f, _)| **f >= f_min_hz && **f <= f_max_hz)
            .map(|(_, d)| *d)
            .collect();
        let dx = if self.freqs_hz.len() > 1 { self.freqs_hz[1] - self.freqs_hz[0] } else { 1.0 };
        match integration {
            Integration::Simpson => simpson(&selected, dx),
            Integration::Trapezoid => trapezoid(&selected, dx),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_power_integrates_to_half_amplitude_squared() {
        // A sine of amplitude A has power A²/2, whatever the window.
        let fs = 100.0;
        let x: Vec<f64> = (0..1000).map(|i| 3.0 * (std::f64::consts::TAU * 10.0 * i as f64 / fs).sin()).collect();
        let w = Welch::new(200, 100, Detrend::Constant).unwrap();
        let s = w.psd(&x, fs).unwrap();
        let total = s.band_power(0.0, 50.0, Integration::Trapezoid);
        assert!((total - 4.5).abs() / 4.5 < 1e-3, "{total}");
        let off_band = s.band_power(20.0, 50.0, Integration::Simpson);
        assert!(off_band < 1e-6, "{off_band}");
    }

    #[test]
    fn simpson_is_exact_for_cubics() {
        for n in [3usize, 4, 5, 6, 9, 10] {
            let y: Vec<f64> = (0..n).map(|i| (i as f64).powi(2)).collect();
            let exact = ((n - 1) as f64).powi(3) / 3.0;
            assert!((simpson(&y, 1.0) - exact).abs() < 1e-9, "n={n}");
        }
        assert_eq!(simpson(&[2.0, 4.0], 0.5), 1.5);
        assert_eq!(trapezoid(&[1.0, 3.0, 5.0], 1.0), 6.0);
    }

    #[test]
    fn short_or_bad_input_is_refused() {
        let w = Welch::new(100, 50, Detrend::Constant).unwrap();
        assert!(matches!(w.psd(&[0.0; 50], 100.0), Err(CoreError::TooShort { .. })));
        let mut x = vec![0.0; 100];
        x[7] = f64::NAN;
        assert!(matches!(w.psd(&x, 100.0), Err(CoreError::NonFinite { index: 7, .. })));
        assert!(Welch::new(1, 0, Detrend::None).is_err());
        assert!(Welch::new(10, 10, Detrend::None).is_err());
    }
}
