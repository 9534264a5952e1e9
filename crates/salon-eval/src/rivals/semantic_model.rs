//! `semantic`'s model: the per-pixel segmenter (linear discriminant analysis on the backbone's
//! features) and the roughness measured per class as a line over speed.

use super::linalg::{cholesky, cholesky_solve};
use crate::config::SemanticConfig;
use crate::training_cache::{Decoder, Encoder};
use anyhow::{ensure, Context, Result};
use salon_nav::nav_map::CellValue;

/// Linear discriminant analysis: Gaussian classes with one shared (shrunk) covariance, the
/// Bayes rule under that model. Its discriminant of class `c` at `x` is `w_c · x + b_c`.
#[derive(Debug, Clone)]
pub struct Segmenter {
    channels: usize,
    /// `classes × channels`, and one offset per class (`-inf` for a class never seen).
    weights: Vec<f64>,
    offsets: Vec<f64>,
}

/// Sums for [`Segmenter`]: per class the count and the sum of features, and the sum of outer
/// products over all samples.
pub(crate) struct SegmenterSums {
    channels: usize,
    counts: Vec<f64>,
    sums: Vec<f64>,
    outer: Vec<f64>,
}

impl SegmenterSums {
    pub(crate) fn new(classes: usize, channels: usize) -> SegmenterSums {
        SegmenterSums {
            channels,
            counts: vec![0.0; classes],
            sums: vec![0.0; classes * channels],
            outer: vec![0.0; channels * channels],
        }
    }

    pub(crate) fn add(&mut self, class: usize, x: &[f32]) {
        let d = self.channels;
        self.counts[class] += 1.0;
        for i in 0..d {
            let xi = x[i] as f64;
            self.sums[class * d + i] += xi;
            for j in 0..=i {
                self.outer[i * d + j] += xi * x[j] as f64;
            }
        }
    }

    pub(crate) fn fit(&self, shrinkage: f64) -> Result<Segmenter> {
        let (d, classes) = (self.channels, self.counts.len());
        let total: f64 = self.counts.iter().sum();
        let seen = self.counts.iter().filter(|&&n| n > 0.0).count();
        ensure!(seen >= 2 && total > seen as f64 + d as f64, "the segmenter needs pixels of at least two classes");
        // The pooled within-class covariance: Σ x xᵀ − Σ_c n_c μ_c μ_cᵀ, over N − C.
        let mut cov = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..=i {
                let mut between = 0.0;
                for c in 0..classes {
                    if self.counts[c] > 0.0 {
                        between += self.sums[c * d + i] * self.sums[c * d + j] / self.counts[c];
                    }
                }
                let v = (self.outer[i * d + j] - between) / (total - seen as f64);
                cov[i * d + j] = v;
                cov[j * d + i] = v;
            }
        }
        let mean_variance = (0..d).map(|i| cov[i * d + i]).sum::<f64>() / d as f64;
        for i in 0..d {
            for j in 0..d {
                cov[i * d + j] *= 1.0 - shrinkage;
            }
            cov[i * d + i] += shrinkage * mean_variance + 1e-12;
        }
        let factor = cholesky(&cov, d).context("the segmenter's covariance is not positive definite")?;
        let (mut weights, mut offsets) = (vec![0.0; classes * d], vec![f64::NEG_INFINITY; classes]);
        for c in 0..classes {
            if self.counts[c] == 0.0 {
                continue;
            }
            let mean: Vec<f64> = (0..d).map(|i| self.sums[c * d + i] / self.counts[c]).collect();
            let w = cholesky_solve(&factor, d, &mean);
            offsets[c] = -0.5 * mean.iter().zip(&w).map(|(m, w)| m * w).sum::<f64>() + (self.counts[c] / total).ln();
            weights[c * d..(c + 1) * d].copy_from_slice(&w);
        }
        Ok(Segmenter { channels: d, weights, offsets })
    }
}

impl Segmenter {
    /// The most probable class of one feature vector.
    pub fn classify(&self, x: &[f32]) -> usize {
        let d = self.channels;
        let mut best = (0, f64::NEG_INFINITY);
        for (c, &offset) in self.offsets.iter().enumerate() {
            if offset == f64::NEG_INFINITY {
                continue;
            }
            let score =
                offset + self.weights[c * d..(c + 1) * d].iter().zip(x).map(|(w, &v)| w * v as f64).sum::<f64>();
            if score > best.1 {
                best = (c, score);
            }
        }
        best.0
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    pub(crate) fn encode(&self, e: &mut Encoder) {
        e.usize(self.channels);
        e.f64s(&self.weights);
        e.f64s(&self.offsets);
    }

    pub(crate) fn decode(d: &mut Decoder) -> Result<Segmenter> {
        let (channels, weights, offsets) = (d.usize()?, d.f64s()?, d.f64s()?);
        ensure!(
            weights.len() == offsets.len() * channels,
            "a segmenter of {} weights for {} classes",
            weights.len(),
            offsets.len()
        );
        Ok(Segmenter { channels, weights, offsets })
    }
}

/// What `semantic` knows after training: its segmenter, and per class the roughness the robot
/// measured there as a line over speed.
#[derive(Debug, Clone)]
pub struct SemanticModel {
    pub classes: Vec<String>,
    pub lethal: Vec<bool>,
    pub segmenter: Segmenter,
    /// Per class `[a, b]` of `roughness = a + b · speed`, or `None` with too few windows.
    pub lines: Vec<Option<[f64; 2]>>,
    /// Roughness windows measured per class.
    pub windows: Vec<usize>,
    /// Feature pixels the segmenter was fitted on.
    pub pixels: usize,
}

impl SemanticModel {
    pub(crate) fn encode(&self, e: &mut Encoder) {
        e.usize(self.classes.len());
        for c in 0..self.classes.len() {
            e.string(&self.classes[c]);
            e.bool(self.lethal[c]);
            match self.lines[c] {
                Some([a, b]) => {
                    e.bool(true);
                    e.f64(a);
                    e.f64(b);
                }
                None => e.bool(false),
            }
            e.usize(self.windows[c]);
        }
        self.segmenter.encode(e);
        e.usize(self.pixels);
    }

    pub(crate) fn decode(d: &mut Decoder) -> Result<SemanticModel> {
        let n = d.count(18)?;
        let (mut classes, mut lethal, mut lines, mut windows) = (vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            classes.push(d.string()?);
            lethal.push(d.bool()?);
            lines.push(if d.bool()? { Some([d.f64()?, d.f64()?]) } else { None });
            windows.push(d.usize()?);
        }
        let segmenter = Segmenter::decode(d)?;
        ensure!(segmenter.offsets.len() == n, "a segmenter of {} classes for {n}", segmenter.offsets.len());
        Ok(SemanticModel { classes, lethal, segmenter, lines, windows, pixels: d.usize()? })
    }

    /// What the planner gets for a cell of `class`: lethal for a lethal class; else the fitted
    /// roughness at the two cost speeds and the fastest speed (within `[0, top]`; the loop raises it to its floor) whose fitted
    /// roughness stays within `r_max`; the defaults for a class without a line.
    pub fn cell_value(
        &self,
        class: usize,
        cost_speeds: [f64; 2],
        r_max: f64,
        top_speed_mps: f64,
        config: &SemanticConfig,
    ) -> CellValue {
        if self.lethal[class] {
            return CellValue { lethal: true, ..CellValue::flat(1.0, 0.0) };
        }
        let Some([a, b]) = self.lines[class] else {
            return CellValue::flat(config.default_cost, config.default_speed_mps.min(top_speed_mps));
        };
        let at = |v: f64| (a + b * v).max(0.0) as f32;
        let limit = if b > 1e-9 {
            (r_max - a) / b
        } else if a <= r_max {
            top_speed_mps
        } else {
            0.0
        };
        CellValue {
            cost_low: at(cost_speeds[0]),
            cost_high: at(cost_speeds[1]),
            // The loop's speed floor (`speed_floor_mps`, the same for every method) raises it later.
            speed_limit_mps: limit.clamp(0.0, top_speed_mps) as f32,
            lethal: false,
        }
    }
}

/// Least-squares `[a, b]` of `y = a + b · x` over `(x, y)` pairs; `b = 0` (the mean) when the
/// speeds do not vary or the fit falls with speed (roughness never falls with speed: a falling
/// fit is noise).
pub(crate) fn line_fit(points: &[(f64, f64)]) -> Option<[f64; 2]> {
    let n = points.len() as f64;
    if n == 0.0 {
        return None;
    }
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = if sxx > 1e-9 * n { (sxy / sxx).max(0.0) } else { 0.0 };
    Some([my - b * mx, b])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_segmenter_is_the_bayes_rule_for_gaussian_classes_with_one_covariance() {
        // Two classes in 2-D, means (0, 0) and (2, 0), identity covariance, priors 3:1: the
        // Bayes boundary is x = 1 + ln(3)/2 (from the log-likelihood ratio).
        let mut sums = SegmenterSums::new(3, 2);
        let mut rng = salon_core::rng::SeededRng::new(4);
        for k in 0..40_000 {
            let class = if k % 4 == 3 { 1 } else { 0 };
            let x = [2.0 * class as f64 + rng.normal(), rng.normal()];
            sums.add(class, &[x[0] as f32, x[1] as f32]);
        }
        let lda = sums.fit(0.0).unwrap();
        let boundary = 1.0 + 3f64.ln() / 2.0;
        assert_eq!(lda.classify(&[(boundary - 0.05) as f32, 0.0]), 0);
        assert_eq!(lda.classify(&[(boundary + 0.05) as f32, 0.7]), 1);
        // The class never seen is never answered.
        assert!((0..100).all(|i| lda.classify(&[i as f32 * 0.1 - 5.0, 1.0]) != 2));
    }

    #[test]
    fn the_line_fit_recovers_a_line_and_the_cell_value_inverts_it_at_r_max() {
        let points: Vec<(f64, f64)> =
            (0..20).map(|i| (1.0 + 0.4 * i as f64, 0.05 + 0.03 * (1.0 + 0.4 * i as f64))).collect();
        let [a, b] = line_fit(&points).unwrap();
        assert!((a - 0.05).abs() < 1e-9 && (b - 0.03).abs() < 1e-9);
        let model = SemanticModel {
            classes: vec!["grass".into(), "tree".into()],
            lethal: vec![false, true],
            segmenter: Segmenter { channels: 1, weights: vec![0.0, 0.0], offsets: vec![0.0, 0.0] },
            lines: vec![Some([a, b]), None],
            windows: vec![20, 0],
            pixels: 0,
        };
        let config = SemanticConfig::default();
        let v = model.cell_value(0, [2.0, 8.0], 0.2, 10.0, &config);
        assert!((v.cost_low - 0.11).abs() < 1e-6 && (v.cost_high - 0.29).abs() < 1e-6, "{v:?}");
        assert!((v.speed_limit_mps - 5.0).abs() < 1e-5 && !v.lethal, "{v:?}");
        assert!(model.cell_value(1, [2.0, 8.0], 0.2, 10.0, &config).lethal);
    }
}
