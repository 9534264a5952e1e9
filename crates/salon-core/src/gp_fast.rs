//! The fast prediction path of a fitted [`ExactGp`] whose last input is a *condition* (the
//! speed of the cost GP, the roughness of the speed GP) fixed across a whole map.
//!
//! The RBF kernel is a product, `k(x, x′) = s² · k_O(o, o′) · k_S(c, c′)`, of a descriptor part
//! and a condition part. At a fixed condition `c`, write `dᵢ = s² k_S(c, cᵢ)` for the training
//! rows; then for a cell with descriptor `o`:
//!
//! * **mean**: `m + Σᵢ k_O(o, oᵢ) dᵢ αᵢ`, from the exact kernel row (single precision, summed
//!   in double), so it is accurate to about 1e-5 in z-units;
//! * **variance**: `s² − ‖L⁻¹ (d ∘ k_O(o, ·))‖²` needs an `n`-dimensional solve per cell in the
//!   exact path. Here a pivoted Cholesky factorisation of the descriptor kernel over the training
//!   rows, `K_O ≈ F Fᵀ` with `r` pivot rows `Z`, gives every cell coordinates
//!   `ξ = L_Z⁻¹ k_O(Z, o)` with `k_O(·, o) ≈ F ξ` (the entries of `k_O(Z, o)` are already in the
//!   exact kernel row). Then the variance reduction is `‖B ξ‖²` with `B = L⁻¹ (d ∘ F)`
//!   (`n × r`), and a pivoted Cholesky factorisation of `BᵀB` (the same cut as a column-pivoted
//!   QR of `B`), stopped after `t` columns, turns it into `‖W_cᵀ k_O(Z, o)‖²` with one `r × t`
//!   matrix per condition. Per cell that is an `r × t` product
//!   instead of an `n²/2` solve.
//!
//! Both cuts err on the safe side: the dropped terms of a PSD form are ≥ 0, so the variance is
//! at least the exact one (up to rounding). `GpConfig::pivot_tolerance` and
//! `GpConfig::variance_tolerance` set where they are made; `docs/benchmarks.md` has the
//! accuracy against the exact path.

use crate::error::{CoreError, Result};
use crate::gp::{ExactGp, GpConfig};
use crate::simd;
use rayon::prelude::*;

/// Cells predicted together: a fixed block, so a cell's arithmetic never depends on its
/// neighbours, on the thread count or on how many cells are asked for.
const BLOCK: usize = 64;

/// A fitted GP, factorised for fast prediction at fixed conditions.
#[derive(Debug, Clone)]
pub struct FastGp {
    /// Descriptor inputs (all but the last input).
    k: usize,
    n: usize,
    /// Training descriptors scaled by their lengthscales, transposed (`k × n`), single precision,
    /// in `order`: the pivots first, so that a cell's kernel row starts with `k_O(Z, o)`.
    points_t: Vec<f32>,
    /// Training row of each column of `points_t`.
    order: Vec<usize>,
    /// Training conditions scaled by their lengthscale.
    conditions: Vec<f64>,
    /// The pivot rows `Z` of the descriptor kernel's factorisation.
    pivots: Vec<usize>,
    /// `F` (`n × r`, row-major): `K_O ≈ F Fᵀ`.
    factor: Vec<f64>,
    /// `L_Z` (`r × r`, lower): the pivot rows of `F`.
    pivot_factor: Vec<f64>,
    condition_lengthscale: f64,
    variance_tolerance: f64,
    exact: ExactGp,
}

/// What one fixed condition needs: the mean's weights and the variance's projection.
#[derive(Debug, Clone)]
pub struct Projection {
    /// The condition, in the GP's (z-scored) input units.
    pub condition: f64,
    /// `dᵢ αᵢ`, so that the mean is `m + k_O(o, ·) · weights`.
    weights: Vec<f32>,
    /// `W_c` (`r × width`, row-major, zero-padded to [`simd::PRODUCT_COLUMNS`]).
    projection: Vec<f32>,
    width: usize,
    /// Columns of the variance factorisation kept (`t`).
    pub rank: usize,
}

impl FastGp {
    /// Factorises `gp`, whose last input is the condition.
    pub fn new(gp: &ExactGp, config: &GpConfig) -> Result<FastGp> {
        let dim = gp.dim();
        if dim < 2 {
            return Err(CoreError::Dimension {
                what: "fast GP inputs (descriptor + condition)".into(),
                expected: 2,
                got: dim,
            });
        }
        let (k, n) = (dim - 1, gp.len());
        let scaled = gp.scaled_inputs();
        let conditions: Vec<f64> = scaled.chunks_exact(dim).map(|row| row[k]).collect();
        // Pivoted Cholesky of the descriptor kernel (unit diagonal), in double precision.
        let max_rank = config.max_rank.min(n).max(1);
        let kernel = |a: usize, b: usize| -> f64 {
            let (ra, rb) = (&scaled[a * dim..a * dim + k], &scaled[b * dim..b * dim + k]);
            let s: f64 = ra.iter().zip(rb).map(|(x, y)| (x - y) * (x - y)).sum();
            (-0.5 * s).exp()
        };
        let (pivots, columns) = pivoted_cholesky(
            vec![1.0; n],
            &|p| (0..n).map(|i| kernel(i, p)).collect(),
            config.pivot_tolerance,
            max_rank,
        );
        let r = pivots.len();
        let mut order = pivots.clone();
        let mut is_pivot = vec![false; n];
        pivots.iter().for_each(|&p| is_pivot[p] = true);
        order.extend((0..n).filter(|&i| !is_pivot[i]));
        let mut points_t = vec![0.0f32; k * n];
        for (column, &i) in order.iter().enumerate() {
            for d in 0..k {
                points_t[d * n + column] = scaled[i * dim + d] as f32;
            }
        }
        let mut factor = vec![0.0; n * r];
        for (j, column) in columns.iter().enumerate() {
            for i in 0..n {
                factor[i * r + j] = column[i];
            }
        }
        let mut pivot_factor = vec![0.0; r * r];
        for (a, &p) in pivots.iter().enumerate() {
            for b in 0..=a {
                pivot_factor[a * r + b] = factor[p * r + b];
            }
        }
        Ok(FastGp {
            k,
            n,
            points_t,
            order,
            conditions,
            pivots,
            factor,
            pivot_factor,
            condition_lengthscale: gp.hyperparameters().lengthscales[k],
            variance_tolerance: config.variance_tolerance,
            exact: gp.clone(),
        })
    }

    /// The rank `r` of the descriptor kernel's factorisation.
    pub fn rank(&self) -> usize {
        self.pivots.len()
    }

    /// Everything that depends on the condition (z-scored units), computed once per condition.
    pub fn projection(&self, condition: f64) -> Projection {
        let (n, r) = (self.n, self.rank());
        let hyper = self.exact.hyperparameters();
        let c = condition / self.condition_lengthscale;
        let d: Vec<f64> =
            self.conditions.iter().map(|&ci| hyper.signal_variance * (-0.5 * (c - ci) * (c - ci)).exp()).collect();
        let alpha = self.exact.alpha();
        let weights: Vec<f32> = self.order.iter().map(|&i| (d[i] * alpha[i]) as f32).collect();
        // B = L⁻¹ (d ∘ F), by forward substitution over whole rows of r; the columns in two
        // fixed halves, one per thread (the split does not depend on the thread count).
        let chol = self.exact.cholesky();
        let half = r / 2;
        let solve = |columns: std::ops::Range<usize>| {
            let m = columns.len();
            let mut b = vec![0.0f64; n * m];
            for i in 0..n {
                for (v, &f) in
                    b[i * m..(i + 1) * m].iter_mut().zip(&self.factor[i * r + columns.start..i * r + columns.end])
                {
                    *v = d[i] * f;
                }
            }
            if m > 0 {
                simd::forward_substitute_rows(chol, n, &mut b, m);
            }
            b
        };
        let (left, right) = rayon::join(|| solve(0..half), || solve(half..r));
        // G = Bᵀ B, from the two halves' columns: [[LᵀL, LᵀR], [RᵀL, RᵀR]].
        let mut b = vec![0.0f64; n * r];
        for i in 0..n {
            b[i * r..i * r + half].copy_from_slice(&left[i * half..(i + 1) * half]);
            b[i * r + half..(i + 1) * r].copy_from_slice(&right[i * (r - half)..(i + 1) * (r - half)]);
        }
        let g = simd::gram(&b, n, r);
        // Pivoted Cholesky of G, cut when the largest remaining column norm is small: G ≈ C Cᵀ,
        // C = [c₁ … c_t] (r × t); the variance reduction of ξ is ‖Cᵀ ξ‖².
        let tolerance = self.variance_tolerance * self.variance_tolerance;
        let (_, columns) = pivoted_cholesky(
            (0..r).map(|a| g[a * r + a]).collect(),
            &|p| (0..r).map(|a| g[a * r + p]).collect(),
            tolerance,
            r,
        );
        let t = columns.len();
        // W = L_Z⁻ᵀ C (r × t), by back substitution over whole rows of t.
        let width = t.div_ceil(simd::PRODUCT_COLUMNS).max(1) * simd::PRODUCT_COLUMNS;
        let lz = &self.pivot_factor;
        let mut w = vec![0.0f64; r * t];
        for a in 0..r {
            for (j, c) in columns.iter().enumerate() {
                w[a * t + j] = c[a];
            }
        }
        back_substitute_transposed(lz, r, &mut w, t);
        let mut projection = vec![0.0f32; r * width];
        for a in 0..r {
            for j in 0..t {
                projection[a * width + j] = w[a * t + j] as f32;
            }
        }
        Projection { condition, weights, projection, width, rank: t }
    }

    /// Means and variances at `descriptors` (`cells × k`, already z-scored and divided by the
    /// descriptor lengthscales) for each projection: `out[p] = (means, variances)`.
    pub fn predict(&self, descriptors: &[f32], projections: &[&Projection]) -> Result<Vec<(Vec<f64>, Vec<f64>)>> {
        if !descriptors.len().is_multiple_of(self.k) {
            return Err(CoreError::Dimension {
                what: "fast GP descriptors (multiple of k)".into(),
                expected: self.k,
                got: descriptors.len(),
            });
        }
        let cells = descriptors.len() / self.k;
        let np = projections.len();
        let hyper = self.exact.hyperparameters();
        let (prior, noise) = (hyper.signal_variance, hyper.noise_variance);
        let include_noise = self.exact.includes_noise();
        let mut results = vec![(0.0f64, 0.0f64); cells * np];
        let (n, r) = (self.n, self.rank());
        // Scratch per worker, reused across its blocks: every value read is written first
        // (padding rows are zeroed), so reuse cannot change a result.
        let scratch = || (vec![0.0f32; BLOCK * n], vec![0.0f64; BLOCK * np], vec![0.0f32; BLOCK]);
        let blocks = results.par_chunks_mut(BLOCK * np).zip(descriptors.par_chunks(BLOCK * self.k));
        blocks.for_each_init(scratch, |(kernel, means, q), (out, block)| {
            let rows = block.len() / self.k;
            let padded = rows.div_ceil(simd::PRODUCT_ROWS) * simd::PRODUCT_ROWS;
            // Kernel rows against the training rows, pivots first (rows × n, zero rows as padding).
            kernel[rows * n..padded * n].fill(0.0);
            for (c, x) in block.chunks_exact(self.k).enumerate() {
                let row = &mut kernel[c * n..(c + 1) * n];
                simd::kernel_row(x, &self.points_t, n, row);
                for (pi, proj) in projections.iter().enumerate() {
                    means[c * np + pi] = hyper.mean + simd::dot_f32(row, &proj.weights) as f64;
                }
            }
            for (pi, proj) in projections.iter().enumerate() {
                if r > 0 && proj.rank > 0 {
                    simd::sum_of_squared_products(kernel, padded, n, r, &proj.projection, proj.width, q);
                } else {
                    q.fill(0.0);
                }
                for c in 0..rows {
                    let mut var = (prior - q[c] as f64).max(0.0);
                    if include_noise {
                        var += noise;
                    }
                    out[c * np + pi] = (means[c * np + pi], var);
                }
            }
        });
        Ok((0..np).map(|pi| (0..cells).map(|c| results[c * np + pi]).unzip()).collect())
    }
}

simd::dispatch!(
    /// Solves `L_Zᵀ W = C` in place (`W` holds `C` on entry; `r × t`, row-major) for lower `L_Z`.
    back_substitute_transposed => back_substitute_transposed_body(lz: &[f64], r: usize, w: &mut [f64], t: usize) -> ()
);

#[inline(always)]
fn back_substitute_transposed_body(lz: &[f64], r: usize, w: &mut [f64], t: usize) {
    for a in (0..r).rev() {
        let (head, tail) = w.split_at_mut((a + 1) * t);
        let row = &mut head[a * t..];
        for bb in a + 1..r {
            let l = lz[bb * r + a];
            if l != 0.0 {
                for (v, &u) in row.iter_mut().zip(&tail[(bb - a - 1) * t..(bb - a) * t]) {
                    *v -= l * u;
                }
            }
        }
        let inv = 1.0 / lz[a * r + a];
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

simd::dispatch!(
    /// Diagonal-pivoted partial Cholesky factorisation of a positive semi-definite matrix given
    /// by its diagonal and a column function: greedily the row of largest residual variance,
    /// until that is at most `tolerance` or `max_rank` columns are made. Returns the pivots and
    /// the factor's columns (`M ≈ Σ c cᵀ`); each column is exactly zero on the earlier pivots, so
    /// the pivot rows form a lower-triangular matrix.
    pivoted_cholesky => pivoted_cholesky_body(
        residual: Vec<f64>,
        column_of: &dyn Fn(usize) -> Vec<f64>,
        tolerance: f64,
        max_rank: usize
    ) -> (Vec<usize>, Vec<Vec<f64>>)
);

#[inline(always)]
fn pivoted_cholesky_body(
    mut residual: Vec<f64>,
    column_of: &dyn Fn(usize) -> Vec<f64>,
    tolerance: f64,
    max_rank: usize,
) -> (Vec<usize>, Vec<Vec<f64>>) {
    let mut pivots: Vec<usize> = vec![];
    let mut columns: Vec<Vec<f64>> = vec![];
    while pivots.len() < max_rank {
        let (p, best) = residual
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc });
        if !(best > tolerance) {
            break;
        }
        let root = best.sqrt();
        let mut column = column_of(p);
        for previous in &columns {
            let c = previous[p];
            for (v, &u) in column.iter_mut().zip(previous) {
                *v -= c * u;
            }
        }
        for v in column.iter_mut() {
            *v /= root;
        }
        // Rows already chosen are exact: their residual is zero by construction.
        for &q in &pivots {
            column[q] = 0.0;
        }
        column[p] = root;
        for (r, &v) in residual.iter_mut().zip(&column) {
            *r = (*r - v * v).max(0.0);
        }
        residual[p] = 0.0;
        columns.push(column);
        pivots.push(p);
    }
    (pivots, columns)
}
