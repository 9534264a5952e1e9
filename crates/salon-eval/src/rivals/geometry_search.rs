//! `geometry`'s training: height-map cells of the training worlds beside their truth, and the
//! documented search of its thresholds, weights and speed scale.

use super::linalg::{cholesky, cholesky_solve};
use crate::truth::SimTruth;
use anyhow::{ensure, Result};
use salon_nav::geometry::GeometryConfig;

/// One height-map cell of a training world: its features and its truth.
#[derive(Debug, Clone, Copy)]
pub struct GeometrySample {
    /// Slope (rad), step (m), plane-fit residual (m).
    pub features: [f64; 3],
    pub lethal: bool,
    /// True roughness at the planner's two cost speeds.
    pub roughness: [f64; 2],
    /// The cell's class and roughness factor (for its true speed limit at any R_max).
    pub class: usize,
    pub factor: f64,
}

/// What `geometry` searches its settings on.
pub struct GeometrySamples {
    pub samples: Vec<GeometrySample>,
    pub(crate) truth: SimTruth,
}

impl GeometrySamples {
    pub(crate) fn encode(&self, e: &mut crate::training_cache::Encoder) {
        e.usize(self.samples.len());
        for s in &self.samples {
            s.features.iter().chain(&s.roughness).for_each(|&v| e.f64(v));
            e.bool(s.lethal);
            e.usize(s.class);
            e.f64(s.factor);
        }
        self.truth.encode(e);
    }

    pub(crate) fn decode(
        d: &mut crate::training_cache::Decoder,
        roughness: &salon_core::roughness::RoughnessConfig,
    ) -> Result<GeometrySamples> {
        let n = d.count(57)?;
        let mut samples = Vec::with_capacity(n);
        for _ in 0..n {
            let features = [d.f64()?, d.f64()?, d.f64()?];
            let roughness = [d.f64()?, d.f64()?];
            samples.push(GeometrySample {
                features,
                roughness,
                lethal: d.bool()?,
                class: d.usize()?,
                factor: d.f64()?,
            });
        }
        Ok(GeometrySamples { samples, truth: SimTruth::decode(d, roughness)? })
    }

    /// The geometry baseline's settings for `r_max`, found on the training worlds by a search
    /// in three steps (docs/benchmarks.md), starting from `base` (its neighbourhood, feature
    /// scales, minimum speed and unknown cells are kept):
    /// 1. the lethal step and slope: the pair on a grid (steps 0.1–2.5 m by 0.05, slopes
    ///    0.3–1.5 rad by 0.1) with the best F1 score of the lethal cells (the harmonic mean of
    ///    the share of flagged cells truly lethal and the share of lethal cells flagged: lethal
    ///    cells are rare, and every free cell flagged is a detour or a dead end);
    /// 2. the cost weights: the non-negative least-squares fit of the true roughness (the mean
    ///    at the two cost speeds) by slope, step and residual, over the cells left non-lethal;
    /// 3. the speed: top speed the robot's, and the residual scale (0.01–1 m, 30 steps evenly
    ///    in its logarithm) whose speed limit is nearest, in mean squared error, to the true
    ///    speed limit at `r_max` over the same cells.
    pub fn search(&self, base: &GeometryConfig, r_max: f64, top_speed_mps: f64) -> Result<GeometryConfig> {
        let s = &self.samples;
        ensure!(
            s.iter().any(|x| x.lethal) && s.iter().any(|x| !x.lethal),
            "the geometry search needs lethal and free cells"
        );
        let mut best = (f64::NEG_INFINITY, base.lethal_step_m, base.lethal_slope_rad);
        for si in 0..=48 {
            let step = 0.1 + 0.05 * si as f64;
            for ai in 0..=12 {
                let slope = 0.3 + 0.1 * ai as f64;
                let (mut tp, mut fp, mut missed) = (0.0, 0.0, 0.0);
                for x in s {
                    let flagged = x.features[1] > step || x.features[0] > slope;
                    match (x.lethal, flagged) {
                        (true, true) => tp += 1.0,
                        (true, false) => missed += 1.0,
                        (false, true) => fp += 1.0,
                        (false, false) => {}
                    }
                }
                let score = 2.0 * tp / (2.0 * tp + fp + missed);
                if score > best.0 + 1e-12 {
                    best = (score, step, slope);
                }
            }
        }
        let (_, lethal_step_m, lethal_slope_rad) = best;
        let free: Vec<&GeometrySample> = s
            .iter()
            .filter(|x| !x.lethal && x.features[1] <= lethal_step_m && x.features[0] <= lethal_slope_rad)
            .collect();
        ensure!(free.len() >= 3, "the geometry search left too few free cells");
        let rows: Vec<[f64; 3]> = free.iter().map(|x| x.features).collect();
        let targets: Vec<f64> = free.iter().map(|x| 0.5 * (x.roughness[0] + x.roughness[1])).collect();
        let coefficients = non_negative_least_squares(&rows, &targets);
        let min_speed = base.min_speed_mps.min(top_speed_mps);
        let truth: Vec<f64> = free
            .iter()
            .map(|x| self.truth.speed_limit_with_factor(x.class, x.factor, r_max).clamp(min_speed, top_speed_mps))
            .collect();
        let mut best_scale = (f64::INFINITY, base.residual_scale_m);
        for k in 0..30 {
            let scale = 0.01 * 100f64.powf(k as f64 / 29.0);
            let error: f64 = free
                .iter()
                .zip(&truth)
                .map(|(x, t)| {
                    let v = (top_speed_mps * (1.0 - (x.features[2] / scale).min(1.0))).max(min_speed);
                    (v - t).powi(2)
                })
                .sum();
            if error < best_scale.0 {
                best_scale = (error, scale);
            }
        }
        let residual_scale_m = best_scale.1;
        let config = GeometryConfig {
            lethal_step_m,
            lethal_slope_rad,
            slope_weight: coefficients[0] * base.slope_scale_rad,
            step_weight: coefficients[1] * base.step_scale_m,
            residual_weight: coefficients[2] * residual_scale_m,
            residual_scale_m,
            max_speed_mps: top_speed_mps,
            min_speed_mps: min_speed,
            ..base.clone()
        };
        config.validate()?;
        Ok(config)
    }
}

/// `argmin ‖A x − b‖` over `x ≥ 0` for three unknowns: the best of the unconstrained fits on
/// every subset of the columns whose solution is non-negative (exact for so few).
fn non_negative_least_squares(rows: &[[f64; 3]], b: &[f64]) -> [f64; 3] {
    let mut best = ([0.0; 3], b.iter().map(|v| v * v).sum::<f64>());
    for subset in 1..8u8 {
        let cols: Vec<usize> = (0..3).filter(|k| subset & (1 << k) != 0).collect();
        let n = cols.len();
        let mut normal = vec![0.0; n * n];
        let mut rhs = vec![0.0; n];
        for (r, &t) in rows.iter().zip(b) {
            for (i, &ci) in cols.iter().enumerate() {
                rhs[i] += r[ci] * t;
                for (j, &cj) in cols.iter().enumerate() {
                    normal[i * n + j] += r[ci] * r[cj];
                }
            }
        }
        let Some(l) = cholesky(&normal, n) else { continue };
        let x = cholesky_solve(&l, n, &rhs);
        if x.iter().any(|v| *v < 0.0) {
            continue;
        }
        let mut full = [0.0; 3];
        for (i, &ci) in cols.iter().enumerate() {
            full[ci] = x[i];
        }
        let error: f64 =
            rows.iter().zip(b).map(|(r, t)| (r[0] * full[0] + r[1] * full[1] + r[2] * full[2] - t).powi(2)).sum();
        if error < best.1 {
            best = (full, error);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_negative_least_squares_matches_the_fit_or_clamps_a_negative_coefficient() {
        let rows: Vec<[f64; 3]> = (0..50).map(|i| [i as f64, (i * i % 7) as f64, ((i * 3) % 5) as f64]).collect();
        let exact: Vec<f64> = rows.iter().map(|r| 0.5 * r[0] + 0.2 * r[1] + 0.1 * r[2]).collect();
        let x = non_negative_least_squares(&rows, &exact);
        assert!((x[0] - 0.5).abs() < 1e-9 && (x[1] - 0.2).abs() < 1e-9 && (x[2] - 0.1).abs() < 1e-9, "{x:?}");
        // y = x0 − x1: the best non-negative fit drops x1 and fits x0 (and x2) alone, which
        // is the ordinary fit on those columns.
        let y: Vec<f64> = rows.iter().map(|r| r[0] - r[1]).collect();
        let x = non_negative_least_squares(&rows, &y);
        assert_eq!(x[1], 0.0);
        assert!(x[0] > 0.0);
    }
}
