//! Fitting roughness parameters to human annotations (paper §III-B): the
//! weights, the bands and the offset that minimise the summed L1 error
//! between computed roughness and labels in [0, 1], by bounded Nelder–Mead
//! with seeded restarts. Spectra are computed once; only integration repeats.

use super::spectral::Spectrum;
use super::{RoughnessConfig, RoughnessModel, TermKind, WindowSamples};
use crate::error::{CoreError, Result};
use crate::optimise::nelder_mead_restarts;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// Function evaluations per start.
    pub evaluations_per_start: usize,
    /// Random restarts after the start from the given configuration.
    pub restarts: usize,
    pub seed: u64,
    /// Upper bound for every weight (weights are ≥ 0).
    pub max_weight: f64,
    /// Fit band edges too (else weights and offset only).
    pub fit_bands: bool,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig { evaluations_per_start: 3000, restarts: 6, seed: 0, max_weight: 10.0, fit_bands: true }
    }
}

#[derive(Debug, Clone)]
pub struct FitResult {
    pub config: RoughnessConfig,
    /// Summed L1 error of the fitted parameters over the labelled windows.
    pub l1_error: f64,
    /// Summed L1 error of the starting parameters.
    pub initial_l1_error: f64,
    pub windows: usize,
    pub evaluations: usize,
}

enum Precomputed {
    Spectrum(Spectrum),
    Value(f64),
}

/// What the optimiser varies, decoded from its parameter vector.
struct Layout {
    band_terms: Vec<usize>,
    nyquist: Vec<f64>,
}

fn apply(start: &RoughnessConfig, layout: &Layout, x: &[f64], fit_bands: bool) -> RoughnessConfig {
    let mut c = start.clone();
    let n_terms = c.terms.len();
    for (i, t) in c.terms.iter_mut().enumerate() {
        t.weight = x[i];
    }
    if fit_bands {
        for (b, &ti) in layout.band_terms.iter().enumerate() {
            let (a, z) = (x[n_terms + 2 * b], x[n_terms + 2 * b + 1]);
            c.terms[ti].f_min_hz = a.min(z);
            c.terms[ti].f_max_hz = a.max(z);
        }
    }
    c.offset = x[x.len() - 1];
    c
}

pub fn fit(
    start: &RoughnessConfig,
    windows: &[WindowSamples],
    labels: &[f64],
    settings: &FitConfig,
) -> Result<FitResult> {
    if windows.len() != labels.len() {
        return Err(CoreError::Dimension {
            what: "roughness labels".into(),
            expected: windows.len(),
            got: labels.len(),
        });
    }
    if windows.is_empty() {
        return Err(CoreError::Empty("no labelled window to fit roughness on".into()));
    }
    for (i, &l) in labels.iter().enumerate() {
        if !(0.0..=1.0).contains(&l) {
            return Err(CoreError::config("labels", format!("label {i} is {l}; annotations must lie in [0, 1]")));
        }
    }
    let model = RoughnessModel::new(start.clone())?;
    // Per window: each term's spectrum (band power) or value (other kinds), and the post-clip sum.
    let mut pre: Vec<(Vec<Precomputed>, f64)> = Vec::with_capacity(windows.len());
    for w in windows {
        let mut terms = vec![];
        for t in &start.terms {
            let need = start.window_samples(t.signal);
            let raw = w.get(t.signal);
            if raw.len() < need {
                return Err(CoreError::TooShort {
                    what: format!("`{}` window", t.signal.name()),
                    needed: need,
                    got: raw.len(),
                });
            }
            let x = model.normalised(t.signal, &raw[raw.len() - need..]);
            terms.push(match t.kind {
                TermKind::BandPower => {
                    let welch = if t.signal.is_shock() { &model.shock_welch } else { &model.imu_welch };
                    Precomputed::Spectrum(welch.psd(&x, start.rate_hz(t.signal))?)
                }
                _ => Precomputed::Value(model.term_value(&super::Term { weight: 1.0, ..t.clone() }, &x)?),
            });
        }
        let mut post = 0.0;
        for t in &start.post_clip_terms {
            let need = start.window_samples(t.signal);
            let raw = w.get(t.signal);
            let x = model.normalised(t.signal, &raw[raw.len().saturating_sub(need)..]);
            post += model.term_value(t, &x)?;
        }
        pre.push((terms, post));
    }
    let layout = Layout {
        band_terms: start
            .terms
            .iter()
            .enumerate()
            .filter(|(_, t)| t.kind == TermKind::BandPower)
            .map(|(i, _)| i)
            .collect(),
        nyquist: start
            .terms
            .iter()
            .filter(|t| t.kind == TermKind::BandPower)
            .map(|t| start.rate_hz(t.signal) / 2.0)
            .collect(),
    };
    let integration = start.integration;
    let error_of = |c: &RoughnessConfig| -> f64 {
        let mut total = 0.0;
        for ((terms, post), &label) in pre.iter().zip(labels) {
            let mut sum = 0.0;
            for (t, p) in c.terms.iter().zip(terms) {
                sum += t.weight
                    * match p {
                        Precomputed::Spectrum(s) => s.band_power(t.f_min_hz, t.f_max_hz, integration),
                        Precomputed::Value(v) => *v,
                    };
            }
            let r = ((sum - c.offset) / c.scale).clamp(c.clip_min, c.clip_max) + post;
            total += (r - label).abs();
        }
        total
    };
    // Parameter vector: weights, then (f_min, f_max) per band term, then offset.
    let mut x0: Vec<f64> = start.terms.iter().map(|t| t.weight.max(0.0)).collect();
    let mut lower = vec![0.0; start.terms.len()];
    let mut upper = vec![settings.max_weight; start.terms.len()];
    if settings.fit_bands {
        for (b, &ti) in layout.band_terms.iter().enumerate() {
            let t = &start.terms[ti];
            let nyq = layout.nyquist[b];
            x0.extend([t.f_min_hz.min(nyq), t.f_max_hz.min(nyq)]);
            lower.extend([0.0, 0.0]);
            upper.extend([nyq, nyq]);
        }
    }
    x0.push(start.offset);
    lower.push(-start.scale);
    upper.push(start.scale);
    let initial_l1_error = error_of(start);
    let mut objective = |x: &[f64]| error_of(&apply(start, &layout, x, settings.fit_bands));
    let m = nelder_mead_restarts(
        &mut objective,
        &x0,
        &lower,
        &upper,
        settings.restarts,
        settings.evaluations_per_start,
        settings.seed,
    );
    let (config, l1_error) = if m.value < initial_l1_error {
        (apply(start, &layout, &m.x, settings.fit_bands), m.value)
    } else {
        (start.clone(), initial_l1_error)
    };
    Ok(FitResult { config, l1_error, initial_l1_error, windows: windows.len(), evaluations: m.evaluations })
}
