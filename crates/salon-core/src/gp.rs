//! Exact Gaussian-process regression: constant mean, ARD RBF kernel
//! (`s² · exp(−½ Σ ((aᵢ − bᵢ)/ℓᵢ)²)`) and Gaussian noise, solved by a Cholesky
//! factorisation with jitter escalation. Everything is f64; the reference runs
//! gpytorch in f32 on a GPU.
//!
//! Prediction is parallel over test points with rayon; each point is computed
//! independently in a fixed order, so results are bit-identical at any thread
//! count.

use crate::error::{CoreError, Result};
use crate::optimise::nelder_mead_restarts;
use crate::vecmath::dot_f64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpConfig {
    /// ARD lengthscales in z-scored units; one value is broadcast to every input.
    pub lengthscales: Vec<f64>,
    /// Kernel output scale s².
    pub signal_variance: f64,
    /// Observation noise variance σₙ².
    pub noise_variance: f64,
    /// The constant mean (z-scored units).
    pub mean: f64,
    /// Maximise the log marginal likelihood over lengthscales, s² and σₙ² at each refit
    /// (off by default, as in the reference).
    pub fit_hyperparameters: bool,
    /// Nelder–Mead evaluations per start when fitting.
    pub fit_evaluations: usize,
    /// Random restarts when fitting.
    pub fit_restarts: usize,
    /// First jitter tried when the factorisation fails, relative to the mean kernel diagonal.
    pub jitter_start: f64,
    /// Largest relative jitter before giving up (×10 per step).
    pub jitter_max: f64,
    /// Predictive variance includes the noise σₙ² (gpytorch's `likelihood(model(x))`, as the reference uses).
    pub include_noise_in_variance: bool,
    /// Predict maps with the fast path (`gp_low_rank`: exact mean, low-rank variance) instead of the
    /// exact per-cell solve. The exact path stays the reference (`--exact`, the golden tests).
    /// A fast GP also takes a vectorised `exp`, whose last bits follow the machine's vector
    /// width; both paths factor by faer's blocked Cholesky ([`cholesky_lower`]).
    pub fast: bool,
    /// Fast path: the pivoted Cholesky of the descriptor kernel stops when every training row's
    /// residual variance (relative to s²) is at most this.
    pub pivot_tolerance: f64,
    /// Fast path: the variance's QR stops when its largest remaining column norm is at most this.
    pub variance_tolerance: f64,
    /// Fast path: at most this many pivots.
    pub max_rank: usize,
}

impl Default for GpConfig {
    fn default() -> Self {
        GpConfig {
            lengthscales: vec![3.0],
            signal_variance: 1.0,
            noise_variance: 0.05,
            mean: 0.0,
            fit_hyperparameters: false,
            fit_evaluations: 400,
            fit_restarts: 2,
            jitter_start: 1e-8,
            jitter_max: 1e-2,
            include_noise_in_variance: true,
            fast: true,
            pivot_tolerance: 3e-4,
            variance_tolerance: 0.15,
            max_rank: 1024,
        }
    }
}

impl GpConfig {
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.lengthscales.is_empty() || self.lengthscales.iter().any(|&l| !(l > 0.0 && l.is_finite())) {
            return Err(CoreError::config(&format!("{field}.lengthscales"), "need one or more positive lengthscales"));
        }
        crate::error::check_positive(&format!("{field}.signal_variance"), self.signal_variance)?;
        if !(self.noise_variance >= 0.0 && self.noise_variance.is_finite()) {
            return Err(CoreError::config(&format!("{field}.noise_variance"), "must be ≥ 0"));
        }
        if !self.mean.is_finite() {
            return Err(CoreError::config(&format!("{field}.mean"), "must be finite"));
        }
        if !(self.jitter_start > 0.0 && self.jitter_max >= self.jitter_start) {
            return Err(CoreError::config(&format!("{field}.jitter_start"), "need 0 < jitter_start ≤ jitter_max"));
        }
        if !(self.pivot_tolerance > 0.0 && self.pivot_tolerance < 1.0) {
            return Err(CoreError::config(&format!("{field}.pivot_tolerance"), "must lie in (0, 1)"));
        }
        if !(self.variance_tolerance >= 0.0 && self.variance_tolerance.is_finite()) {
            return Err(CoreError::config(&format!("{field}.variance_tolerance"), "must be a finite number ≥ 0"));
        }
        if self.max_rank == 0 {
            return Err(CoreError::config(&format!("{field}.max_rank"), "must be at least 1"));
        }
        Ok(())
    }
}

/// Kernel and likelihood parameters for a given input dimension.
#[derive(Debug, Clone, PartialEq)]
pub struct Hyperparameters {
    pub lengthscales: Vec<f64>,
    pub signal_variance: f64,
    pub noise_variance: f64,
    pub mean: f64,
}

impl Hyperparameters {
    pub fn from_config(config: &GpConfig, dim: usize) -> Result<Hyperparameters> {
        let lengthscales = match config.lengthscales.len() {
            1 => vec![config.lengthscales[0]; dim],
            n if n == dim => config.lengthscales.clone(),
            n => return Err(CoreError::Dimension { what: "GP lengthscales".into(), expected: dim, got: n }),
        };
        Ok(Hyperparameters {
            lengthscales,
            signal_variance: config.signal_variance,
            noise_variance: config.noise_variance,
            mean: config.mean,
        })
    }
}

/// In-place lower Cholesky factor of a symmetric `n × n` row-major matrix (only the lower
/// triangle is read; the upper is zeroed), by faer's blocked factorisation on one thread: the
/// workspace's one Cholesky (the GPs, exact and fast, and the rivals' fits). Returns false if
/// the matrix is not positive definite or holds a NaN. Its sums follow faer's blocking and the
/// machine's vector width, so the last bits can differ between CPUs, never between runs or
/// thread counts on one machine.
pub fn cholesky_lower(a: &mut [f64], n: usize) -> bool {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor;
    use faer::{MatMut, Par};
    let mut memory = MemBuffer::new(factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()));
    let matrix = MatMut::from_row_major_slice_mut(a, n, n);
    let factored =
        factor::cholesky_in_place(matrix, Default::default(), Par::Seq, MemStack::new(&mut memory), Default::default());
    // faer reports a non-positive pivot; a NaN anywhere shows on the diagonal.
    if factored.is_err() || (0..n).any(|i| !(a[i * n + i] > 0.0) || !a[i * n + i].is_finite()) {
        return false;
    }
    for i in 0..n {
        a[i * n + i + 1..(i + 1) * n].fill(0.0);
    }
    true
}

/// Solves `A x = b` in place given the lower Cholesky factor `l` of `A` ([`cholesky_lower`]).
pub fn cholesky_solve_in_place(l: &[f64], n: usize, b: &mut [f64]) {
    forward_substitute(l, n, b);
    backward_substitute(l, n, b);
}

/// Solves `L x = b` for lower-triangular row-major `L`.
fn forward_substitute(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let s = dot_f64(&l[i * n..i * n + i], &b[..i]);
        b[i] = (b[i] - s) / l[i * n + i];
    }
}

/// Solves `Lᵀ x = b`.
fn backward_substitute(l: &[f64], n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        let mut s = 0.0;
        for j in i + 1..n {
            s += l[j * n + i] * b[j];
        }
        b[i] = (b[i] - s) / l[i * n + i];
    }
}

/// A GP conditioned on training data.
#[derive(Debug, Clone)]
pub struct ExactGp {
    dim: usize,
    n: usize,
    /// Training inputs divided by the lengthscales (`n × dim`).
    scaled_x: Vec<f64>,
    chol: Vec<f64>,
    alpha: Vec<f64>,
    hyper: Hyperparameters,
    jitter: f64,
    include_noise: bool,
}

fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += (x - y) * (x - y);
    }
    s
}

impl ExactGp {
    /// Conditions on `x` (`n × dim`, row-major) and targets `y`.
    pub fn fit(x: &[f64], y: &[f64], dim: usize, hyper: Hyperparameters, config: &GpConfig) -> Result<ExactGp> {
        let n = y.len();
        if n == 0 {
            return Err(CoreError::Empty("GP needs at least one training point".into()));
        }
        if dim == 0 || x.len() != n * dim {
            return Err(CoreError::Dimension {
                what: "GP training inputs (n × dim)".into(),
                expected: n * dim,
                got: x.len(),
            });
        }
        if hyper.lengthscales.len() != dim {
            return Err(CoreError::Dimension {
                what: "GP lengthscales".into(),
                expected: dim,
                got: hyper.lengthscales.len(),
            });
        }
        crate::error::check_finite("GP training inputs", x.iter().copied())?;
        crate::error::check_finite("GP training targets", y.iter().copied())?;
        let scaled_x: Vec<f64> =
            x.chunks_exact(dim).flat_map(|r| r.iter().zip(&hyper.lengthscales).map(|(v, l)| v / l)).collect();
        let mut k = vec![0.0; n * n];
        for i in 0..n {
            let row = &mut k[i * n..i * n + i + 1];
            for (j, v) in row.iter_mut().enumerate() {
                *v = squared_distance(&scaled_x[i * dim..(i + 1) * dim], &scaled_x[j * dim..(j + 1) * dim]);
            }
            // The fast path's GPs take the vectorised exponential (within 1e-15 of libm's);
            // the exact path keeps libm's, the same bits on every machine.
            if config.fast {
                crate::simd::kernel_of_squared_distances(row);
            } else {
                row.iter_mut().for_each(|v| *v = (-0.5 * *v).exp());
            }
            row.iter_mut().for_each(|v| *v *= hyper.signal_variance);
            k[i * n + i] += hyper.noise_variance;
        }
        let mean_diag = (hyper.signal_variance + hyper.noise_variance).max(f64::MIN_POSITIVE);
        let mut jitter = 0.0;
        let mut next = config.jitter_start;
        let chol = loop {
            let mut a = k.clone();
            for i in 0..n {
                a[i * n + i] += jitter * mean_diag;
            }
            if cholesky_lower(&mut a, n) {
                break a;
            }
            if next > config.jitter_max * (1.0 + 1e-12) {
                return Err(CoreError::SingularKernel { size: n, jitter: jitter * mean_diag });
            }
            jitter = next;
            next *= 10.0;
        };
        let mut alpha: Vec<f64> = y.iter().map(|v| v - hyper.mean).collect();
        cholesky_solve_in_place(&chol, n, &mut alpha);
        Ok(ExactGp {
            dim,
            n,
            scaled_x,
            chol,
            alpha,
            hyper,
            jitter: jitter * mean_diag,
            include_noise: config.include_noise_in_variance,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn len(&self) -> usize {
        self.n
    }
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    /// The absolute jitter that was added to the diagonal (0 if none was needed).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }
    /// Training inputs divided by the lengthscales (`n × dim`).
    pub fn scaled_inputs(&self) -> &[f64] {
        &self.scaled_x
    }
    /// `K⁻¹ (y − m)`.
    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }
    /// The lower Cholesky factor of the kernel matrix (`n × n`, row-major).
    pub fn cholesky(&self) -> &[f64] {
        &self.chol
    }
    /// Whether predictive variances include the noise σₙ².
    pub fn includes_noise(&self) -> bool {
        self.include_noise
    }

    /// Means and variances of one block of test points. The variance needs
    /// `v = L⁻¹ k*` per point; solving for the whole block at once turns the
    /// forward substitution into row updates over contiguous block-wide rows,
    /// which vectorise. Each point's arithmetic is the same whatever block it
    /// is in (the sums run over the training index in a fixed order), so the
    /// result does not depend on blocking or threads.
    fn predict_block(&self, block: &[f64], out: &mut [(f64, f64)]) {
        let b = out.len();
        let n = self.n;
        let scaled: Vec<f64> = block
            .chunks_exact(self.dim)
            .flat_map(|x| x.iter().zip(&self.hyper.lengthscales).map(|(v, l)| v / l))
            .collect();
        // v[i * b + c] = k(x_c, t_i), then overwritten in place by L⁻¹ k.
        let mut v = vec![0.0f64; n * b];
        for (i, t) in self.scaled_x.chunks_exact(self.dim).enumerate() {
            for c in 0..b {
                v[i * b + c] = self.hyper.signal_variance
                    * (-0.5 * squared_distance(&scaled[c * self.dim..(c + 1) * self.dim], t)).exp();
            }
        }
        for (c, o) in out.iter_mut().enumerate() {
            let mut mean = 0.0;
            for i in 0..n {
                mean += v[i * b + c] * self.alpha[i];
            }
            o.0 = self.hyper.mean + mean;
        }
        let mut acc = vec![0.0f64; b];
        for i in 0..n {
            acc.copy_from_slice(&v[i * b..(i + 1) * b]);
            let row = &self.chol[i * n..i * n + i];
            for (j, &lij) in row.iter().enumerate() {
                let vj = &v[j * b..(j + 1) * b];
                for (a, &x) in acc.iter_mut().zip(vj) {
                    *a -= lij * x;
                }
            }
            let inv = 1.0 / self.chol[i * n + i];
            for (dst, &a) in v[i * b..(i + 1) * b].iter_mut().zip(&acc) {
                *dst = a * inv;
            }
        }
        for (c, o) in out.iter_mut().enumerate() {
            let mut ss = 0.0;
            for i in 0..n {
                ss += v[i * b + c] * v[i * b + c];
            }
            let mut var = (self.hyper.signal_variance - ss).max(0.0);
            if self.include_noise {
                var += self.hyper.noise_variance;
            }
            o.1 = var;
        }
    }

    /// Predictive means and variances at `x` (`m × dim`).
    pub fn predict(&self, x: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        if !x.len().is_multiple_of(self.dim) {
            return Err(CoreError::Dimension {
                what: "GP test inputs (multiple of dim)".into(),
                expected: self.dim,
                got: x.len(),
            });
        }
        crate::error::check_finite("GP test inputs", x.iter().copied())?;
        const BLOCK: usize = 64;
        let m = x.len() / self.dim;
        let mut pairs = vec![(0.0, 0.0); m];
        pairs
            .par_chunks_mut(BLOCK)
            .zip(x.par_chunks(BLOCK * self.dim))
            .for_each(|(out, block)| self.predict_block(block, out));
        Ok(pairs.into_iter().unzip())
    }

    /// `log p(y | X, θ)` of the training data.
    pub fn log_marginal_likelihood(&self, y: &[f64]) -> f64 {
        let centred: f64 = y.iter().zip(&self.alpha).map(|(v, a)| (v - self.hyper.mean) * a).sum();
        let log_det: f64 = (0..self.n).map(|i| self.chol[i * self.n + i].ln()).sum();
        -0.5 * centred - log_det - 0.5 * self.n as f64 * (std::f64::consts::TAU).ln()
    }

    /// Maximises the log marginal likelihood over log lengthscales, log s² and
    /// log σₙ² (each within [1e-3, 1e3]; σₙ² ≥ 1e-6) by Nelder–Mead, from the
    /// given hyperparameters. The mean stays fixed.
    pub fn fit_hyperparameters(
        x: &[f64],
        y: &[f64],
        dim: usize,
        start: Hyperparameters,
        config: &GpConfig,
    ) -> Result<ExactGp> {
        let mut theta: Vec<f64> = start.lengthscales.iter().map(|l| l.ln()).collect();
        theta.push(start.signal_variance.ln());
        theta.push(start.noise_variance.max(1e-6).ln());
        let mut lower = vec![(1e-3f64).ln(); theta.len()];
        let upper = vec![(1e3f64).ln(); theta.len()];
        let last = theta.len() - 1;
        lower[last] = (1e-6f64).ln();
        let decode = |t: &[f64]| Hyperparameters {
            lengthscales: t[..dim].iter().map(|v| v.exp()).collect(),
            signal_variance: t[dim].exp(),
            noise_variance: t[dim + 1].exp(),
            mean: start.mean,
        };
        let mut objective = |t: &[f64]| match ExactGp::fit(x, y, dim, decode(t), config) {
            Ok(gp) => -gp.log_marginal_likelihood(y),
            Err(_) => f64::INFINITY,
        };
        let m = nelder_mead_restarts(
            &mut objective,
            &theta,
            &lower,
            &upper,
            config.fit_restarts,
            config.fit_evaluations,
            0,
        );
        ExactGp::fit(x, y, dim, decode(&m.x), config)
    }
}

/// Column means and standard deviations for z-scoring.
#[derive(Debug, Clone, PartialEq)]
pub struct ZScore {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl ZScore {
    /// Statistics of the columns of `rows` (`n × d`); the unbiased std, plus
    /// `epsilon` so that a constant column does not divide by zero.
    pub fn of_columns(rows: &[f64], d: usize, epsilon: f64) -> ZScore {
        let n = (rows.len() / d.max(1)) as f64;
        let mut mean = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            for (m, v) in mean.iter_mut().zip(r) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n.max(1.0));
        let mut var = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
                *s += (v - m).powi(2);
            }
        }
        let std = var.iter().map(|s| (s / (n - 1.0).max(1.0)).sqrt() + epsilon).collect();
        ZScore { mean, std }
    }
    pub fn apply(&self, column: usize, v: f64) -> f64 {
        (v - self.mean[column]) / self.std[column]
    }
    pub fn invert(&self, column: usize, z: f64) -> f64 {
        z * self.std[column] + self.mean[column]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs_the_matrix() {
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut l = a;
        assert!(cholesky_lower(&mut l, 3));
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| l[i * 3 + k] * l[j * 3 + k]).sum();
                assert!((v - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        let mut singular = [1.0, 1.0, 1.0, 1.0];
        assert!(!cholesky_lower(&mut singular, 2));
    }

    /// The unit RBF kernel matrix of 1-D points, plus `noise` on the diagonal.
    fn rbf_matrix(x: &[f64], noise: f64) -> Vec<f64> {
        let n = x.len();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (-0.5 * (x[i] - x[j]).powi(2)).exp() + if i == j { noise } else { 0.0 };
            }
        }
        a
    }

    #[test]
    fn the_factor_of_a_kernel_matrix_solves_it_and_bad_matrices_are_refused() {
        let n = 300;
        let x: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1009) as f64 / 97.0).collect();
        let a = rbf_matrix(&x, 1e-2);
        let mut l = a.clone();
        assert!(cholesky_lower(&mut l, n));
        // A x = b for a known x.
        let want: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| a[i * n + j] * want[j]).sum()).collect();
        cholesky_solve_in_place(&l, n, &mut b);
        let worst = b.iter().zip(&want).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "largest error {worst}");
        let mut singular = [1.0, 1.0, 1.0, 1.0];
        assert!(!cholesky_lower(&mut singular, 2));
        let mut indefinite = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_lower(&mut indefinite, 2));
        let mut nan = [1.0, f64::NAN, f64::NAN, 1.0];
        assert!(!cholesky_lower(&mut nan, 2));
    }

    #[test]
    fn noise_free_gp_interpolates_and_is_certain_at_training_points() {
        let x = [0.0, 1.0, 2.5];
        let y = [1.0, -1.0, 0.5];
        let cfg = GpConfig { noise_variance: 0.0, include_noise_in_variance: false, ..Default::default() };
        let h = Hyperparameters { lengthscales: vec![1.0], signal_variance: 1.0, noise_variance: 0.0, mean: 0.0 };
        let gp = ExactGp::fit(&x, &y, 1, h, &cfg).unwrap();
        let (m, v) = gp.predict(&x).unwrap();
        for i in 0..3 {
            assert!((m[i] - y[i]).abs() < 1e-6 && v[i] < 1e-6, "{m:?} {v:?}");
        }
        // Far away: the prior.
        let (m, v) = gp.predict(&[100.0]).unwrap();
        assert!(m[0].abs() < 1e-12 && (v[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn duplicate_points_need_jitter_and_get_it() {
        let x = [0.5, 0.5, 0.5];
        let y = [1.0, 1.0, 1.0];
        let cfg = GpConfig { noise_variance: 0.0, ..Default::default() };
        let h = Hyperparameters::from_config(&cfg, 1).unwrap();
        let h = Hyperparameters { noise_variance: 0.0, ..h };
        let gp = ExactGp::fit(&x, &y, 1, h.clone(), &cfg).unwrap();
        assert!(gp.jitter() > 0.0);
        let strict = GpConfig { jitter_start: 1e-30, jitter_max: 1e-30, ..cfg };
        assert!(matches!(ExactGp::fit(&x, &y, 1, h, &strict), Err(CoreError::SingularKernel { .. })));
    }

    #[test]
    fn bad_inputs_are_refused() {
        let cfg = GpConfig::default();
        let h = Hyperparameters::from_config(&cfg, 2).unwrap();
        assert!(ExactGp::fit(&[], &[], 2, h.clone(), &cfg).is_err());
        assert!(ExactGp::fit(&[1.0, 2.0, 3.0], &[1.0], 2, h.clone(), &cfg).is_err());
        assert!(ExactGp::fit(&[1.0, f64::NAN], &[1.0], 2, h.clone(), &cfg).is_err());
        let gp = ExactGp::fit(&[1.0, 2.0], &[1.0], 2, h, &cfg).unwrap();
        assert!(gp.predict(&[1.0, 2.0, 3.0]).is_err());
        assert!(Hyperparameters::from_config(&GpConfig { lengthscales: vec![1.0, 2.0, 3.0], ..cfg }, 2).is_err());
    }
}
