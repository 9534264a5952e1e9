//! The fast prediction path of a fitted [`ExactGp`] whose last input is a *condition* (the
//! speed of the cost GP, the roughness of the speed GP) fixed across a whole map.
//!
//! The RBF kernel is a product, `k(x, x′) = s² · k_O(o, o′) · k_S(c, c′)`, of a descriptor part
//! and a condition part. At a fixed condition `c`, write `dᵢ = s² k_S(c, cᵢ)` for the training
//! rows; then for a cell with descriptor `o`:
//!
//! * **mean**: `m + Σᵢ k_O(o, oᵢ) dᵢ αᵢ`, from the exact kernel row (single precision, sixteen
//!   running sums), so it is accurate to about 1e-4 in z-units;
//! * **variance**: `s² − ‖L⁻¹ (d ∘ k_O(o, ·))‖²` needs an `n`-dimensional solve per cell in the
//!   exact path. Here a pivoted Cholesky factorisation of the descriptor kernel over the training
//!   rows, `K_O ≈ F Fᵀ` with `r` pivot rows `Z`, gives every cell coordinates
//!   `ξ = L_Z⁻¹ k_O(Z, o)` with `k_O(·, o) ≈ F ξ` (the entries of `k_O(Z, o)` are already in the
//!   exact kernel row). Then the variance reduction is `‖B ξ‖²` with `B = L⁻¹ (d ∘ F)`
//!   (`n × r`), and a pivoted Cholesky factorisation of `BᵀB` (the same cut as a column-pivoted
//!   QR of `B`), stopped after `t` columns, turns it into `‖W_cᵀ k_O(Z, o)‖²` with one `r × t`
//!   matrix per condition. Per cell that is an `r × t` product
//!   instead of an `n²/2` solve. A QR factorisation `W_cᵀ = Q R` then replaces `W_cᵀ` by the
//!   upper-trapezoidal `R` (the same norm, since `Q` is orthogonal): row `j` of `R` reads the
//!   kernel row from entry `j` on, which saves `t²/2` of the `r·t` multiply-adds (a third at
//!   the benchmark's 408 rows, where the speed GP keeps `t` = 153 of a depth of 229).
//!
//! **Two GPs, one pass** ([`predict_together`]). The cost and the speed GP are fitted on the
//! same buffer rows, and with the defaults their descriptor lengthscales are proportional
//! (3 and 1.5, so `k_speed = k_cost⁴`). The speed GP's rows are ordered after the cost GP's
//! pivots, the cost GP takes that order, and one pass over the training rows computes each
//! cell's squared distance once, both kernel rows from it, and every condition's mean on the
//! way (`simd::kernel_tile`), keeping only the leading `depth` entries of each row that the
//! variance products read. GPs that do not share rows or whose lengthscales are not
//! proportional (fitted hyperparameters) are predicted one by one, with the same code.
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
const BLOCK: usize = 120;
const _: () = assert!(BLOCK.is_multiple_of(simd::PRODUCT_ROWS) && BLOCK.is_multiple_of(simd::TILE_CELLS));

/// A fitted GP, factorised for fast prediction at fixed conditions.
#[derive(Debug, Clone)]
pub struct FastGp {
    /// Descriptor inputs (all but the last input).
    k: usize,
    n: usize,
    /// `n` rounded up to [`simd::TILE_LANES`]: the padded columns of `points_t` and the weights.
    columns: usize,
    /// The descriptor lengthscales (z-scored units).
    lengthscales: Vec<f64>,
    /// Training descriptors scaled by their lengthscales, in blocks of sixteen columns
    /// ([`simd::blocked_point`], zero padding), single precision, in `order`.
    points_t: Vec<f32>,
    /// Training row of each column of `points_t`. Its first `depth` columns hold every pivot,
    /// so that the variance needs only the leading `depth` entries of a cell's kernel row.
    order: Vec<usize>,
    depth: usize,
    /// Column of each pivot in `order`.
    pivot_columns: Vec<usize>,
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
    /// `dᵢ αᵢ` in the GP's column order (zero-padded), so that the mean is
    /// `m + k_O(o, ·) · weights`.
    weights: Vec<f32>,
    /// `Rᵀ` of the QR factorisation `W_cᵀ = Q R` (`depth × width`, zero-padded to
    /// [`simd::PRODUCT_COLUMNS`], laid out by [`simd::panel_major`]): lower trapezoidal, as
    /// [`simd::Trapezoid`] requires.
    projection: Vec<f32>,
    width: usize,
    /// Columns of the variance factorisation kept (`t`).
    pub rank: usize,
}

impl FastGp {
    /// Factorises `gp`, whose last input is the condition. Its training rows are put in the
    /// order `leading` (for example another GP's pivots, so that the two share kernel rows),
    /// then its own pivots, then the rest.
    pub fn new(gp: &ExactGp, config: &GpConfig, leading: &[usize]) -> Result<FastGp> {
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
        let column_of = |p: usize| -> Vec<f64> {
            let rp = &scaled[p * dim..p * dim + k];
            let mut column: Vec<f64> = (0..n)
                .map(|i| scaled[i * dim..i * dim + k].iter().zip(rp).map(|(x, y)| (x - y) * (x - y)).sum())
                .collect();
            simd::kernel_of_squared_distances(&mut column);
            column
        };
        let (pivots, columns) = pivoted_cholesky(vec![1.0; n], &column_of, config.pivot_tolerance, max_rank);
        let r = pivots.len();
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
        let mut fast = FastGp {
            k,
            n,
            columns: n.div_ceil(simd::TILE_LANES) * simd::TILE_LANES,
            lengthscales: gp.hyperparameters().lengthscales[..k].to_vec(),
            points_t: vec![],
            order: vec![],
            depth: 0,
            pivot_columns: vec![],
            conditions,
            pivots,
            factor,
            pivot_factor,
            condition_lengthscale: gp.hyperparameters().lengthscales[k],
            variance_tolerance: config.variance_tolerance,
            exact: gp.clone(),
        };
        fast.put_first(leading);
        Ok(fast)
    }

    /// Orders the training rows as `leading` (for example another GP's pivots, so that the two
    /// share kernel rows), then this GP's pivots, then the rest. The factorisation does not
    /// depend on the order, so it can be made before the other GP's pivots are known.
    pub fn put_first(&mut self, leading: &[usize]) {
        let n = self.n;
        let mut order: Vec<usize> = vec![];
        let mut placed = vec![false; n];
        for i in leading.iter().chain(&self.pivots).copied().chain(0..n) {
            if i < n && !placed[i] {
                placed[i] = true;
                order.push(i);
            }
        }
        self.set_order(order);
    }

    /// Lays the training rows out in `order` (a permutation of `0..n`).
    fn set_order(&mut self, order: Vec<usize>) {
        let (k, n, columns) = (self.k, self.n, self.columns);
        let scaled = self.exact.scaled_inputs();
        let dim = k + 1;
        let mut column_of = vec![0; n];
        for (column, &i) in order.iter().enumerate() {
            column_of[i] = column;
        }
        self.pivot_columns = self.pivots.iter().map(|&p| column_of[p]).collect();
        self.depth = self.pivot_columns.iter().map(|&c| c + 1).max().unwrap_or(0);
        self.points_t = vec![0.0f32; k * columns];
        for (column, &i) in order.iter().enumerate() {
            for d in 0..k {
                self.points_t[simd::blocked_point(k, column, d)] = scaled[i * dim + d] as f32;
            }
        }
        self.order = order;
    }

    /// Takes the column order of `other` (fitted on the same training rows), so that the two
    /// can share one pass over the kernel rows ([`predict_together`]).
    pub fn share_order_of(&mut self, other: &FastGp) -> Result<()> {
        if other.n != self.n || other.k != self.k {
            return Err(CoreError::Dimension { what: "shared GP rows".into(), expected: self.n, got: other.n });
        }
        self.set_order(other.order.clone());
        Ok(())
    }

    /// The rank `r` of the descriptor kernel's factorisation.
    pub fn rank(&self) -> usize {
        self.pivots.len()
    }

    /// The pivot rows of the descriptor kernel's factorisation.
    pub fn pivots(&self) -> &[usize] {
        &self.pivots
    }

    /// Leading kernel-row entries the variance reads (every pivot lies among them).
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// Everything that depends on the condition (z-scored units), computed once per condition.
    pub fn projection(&self, condition: f64) -> Projection {
        let (n, r) = (self.n, self.rank());
        let hyper = self.exact.hyperparameters();
        let c = condition / self.condition_lengthscale;
        let d: Vec<f64> =
            self.conditions.iter().map(|&ci| hyper.signal_variance * (-0.5 * (c - ci) * (c - ci)).exp()).collect();
        let alpha = self.exact.alpha();
        let mut weights = vec![0.0f32; self.columns];
        for (w, &i) in weights.iter_mut().zip(&self.order) {
            *w = (d[i] * alpha[i]) as f32;
        }
        // B = L⁻¹ (d ∘ F) and G = Bᵀ B, by faer's blocked triangular solve and matrix product
        // (one thread: the conditions' projections are made in parallel by the caller, and a
        // fixed sequential order keeps the result independent of the thread count).
        let mut g = vec![0.0f64; r * r];
        if r > 0 {
            use faer::{linalg, Accum, MatMut, MatRef, Par};
            let mut b: Vec<f64> =
                self.factor.chunks_exact(r).zip(&d).flat_map(|(row, &di)| row.iter().map(move |&f| di * f)).collect();
            let chol = MatRef::from_row_major_slice(self.exact.cholesky(), n, n);
            let mut rhs = MatMut::from_row_major_slice_mut(&mut b, n, r);
            linalg::triangular_solve::solve_lower_triangular_in_place(chol, rhs.as_mut(), Par::Seq);
            let solved = rhs.as_ref();
            let gram = MatMut::from_row_major_slice_mut(&mut g, r, r);
            linalg::matmul::matmul(gram, Accum::Replace, solved.transpose(), solved, 1.0, Par::Seq);
        }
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
        // Row `a` of W belongs to pivot `a`, whose entry sits at kernel column
        // `pivot_columns[a]`: Wᵀ over the leading `depth` kernel columns (t × depth).
        let depth = self.depth;
        let mut projection = vec![0.0f32; depth * width];
        if t > 0 {
            use faer::MatMut;
            let mut wt = vec![0.0f64; t * depth];
            for (a, &column) in self.pivot_columns.iter().enumerate() {
                for j in 0..t {
                    wt[j * depth + column] = w[a * t + j];
                }
            }
            // ‖Wᵀ κ‖ = ‖Q R κ‖ = ‖R κ‖ for the QR factorisation Wᵀ = Q R, and R (t × depth) is
            // upper trapezoidal: its row j reads κ from entry j on. Stored transposed, that is
            // the lower-trapezoidal W the product skips the zeros of (a third of its work).
            // faer's QR without its `rayon` feature runs on one thread: the same bits at any
            // thread count.
            let r_factor = MatMut::from_row_major_slice_mut(&mut wt, t, depth).qr();
            let r_factor = r_factor.thin_R();
            for j in 0..t {
                for p in j..depth {
                    projection[p * width + j] = r_factor[(j, p)] as f32;
                }
            }
        }
        let projection = simd::panel_major(&projection, depth, width);
        Projection { condition, weights, projection, width, rank: t }
    }

    /// The power that turns `base`'s descriptor kernel into this one's, when the two share
    /// their training rows, their order and proportional lengthscales.
    fn power_from(&self, base: &FastGp) -> Option<simd::KernelPower> {
        if base.n != self.n || base.k != self.k || base.order != self.order {
            return None;
        }
        let p = (base.lengthscales[0] / self.lengthscales[0]).powi(2);
        let proportional =
            base.lengthscales.iter().zip(&self.lengthscales).all(|(&b, &s)| ((b / s).powi(2) - p).abs() <= 1e-9 * p);
        if !proportional || !p.is_finite() || p <= 0.0 {
            return None;
        }
        let whole = p.round();
        Some(if (p - whole).abs() <= 1e-9 * p && (1.0..=16.0).contains(&whole) {
            simd::KernelPower::Whole(whole as u32)
        } else {
            simd::KernelPower::Scaled(p as f32)
        })
    }
}

/// One GP's predictions at each of its projections: `(means, variances)` in z-units.
pub type Predictions = Vec<(Vec<f64>, Vec<f64>)>;

/// Means and variances of several GPs at the same cells, each at its projections:
/// `out[g][p] = (means, variances)` for GP `g`'s projection `p`. `descriptors` are z-scored
/// (`cells × k`). When the GPs share their training rows, order and proportional
/// lengthscales (the cost and the speed GP of the defaults), one pass over the kernel rows
/// serves them all; otherwise each GP is predicted on its own.
pub fn predict_together(parts: &[(&FastGp, &[&Projection])], descriptors: &[f32]) -> Result<Vec<Predictions>> {
    let Some(&(base, _)) = parts.first() else {
        return Ok(vec![]);
    };
    let powers: Option<Vec<simd::KernelPower>> = parts.iter().map(|(gp, _)| gp.power_from(base)).collect();
    match powers {
        Some(powers) => predict_shared(parts, &powers, descriptors),
        None => parts
            .iter()
            .map(|&part| Ok(predict_shared(&[part], &[simd::KernelPower::Whole(1)], descriptors)?.remove(0)))
            .collect(),
    }
}

fn predict_shared(
    parts: &[(&FastGp, &[&Projection])],
    powers: &[simd::KernelPower],
    descriptors: &[f32],
) -> Result<Vec<Predictions>> {
    let base = parts[0].0;
    let (k, columns) = (base.k, base.columns);
    if !descriptors.len().is_multiple_of(k) {
        return Err(CoreError::Dimension {
            what: "fast GP descriptors (multiple of k)".into(),
            expected: k,
            got: descriptors.len(),
        });
    }
    let cells = descriptors.len() / k;
    let scaled: Vec<f32> = descriptors
        .chunks_exact(k)
        .flat_map(|d| d.iter().zip(&base.lengthscales).map(|(&v, &l)| (v as f64 / l) as f32))
        .collect();
    let stored: Vec<usize> =
        parts.iter().map(|(gp, _)| gp.depth.div_ceil(simd::TILE_LANES) * simd::TILE_LANES).collect();
    let outputs: Vec<simd::TileOutput> =
        powers.iter().zip(&stored).map(|(&power, &stored)| simd::TileOutput { power, stored }).collect();
    // The weight vectors, GP after GP, and each one's (GP, projection).
    let mut weights = vec![];
    let mut weight_gp = vec![];
    let mut slots = vec![];
    for (g, (_, projections)) in parts.iter().enumerate() {
        for (p, proj) in projections.iter().enumerate() {
            weights.extend_from_slice(&proj.weights);
            weight_gp.push(g);
            slots.push((g, p));
        }
    }
    let nw = slots.len();
    let spec = simd::TileSpec {
        points_t: &base.points_t,
        columns,
        outputs: &outputs,
        weights: &weights,
        weight_gp: &weight_gp,
    };
    let prior_means: Vec<f64> = slots.iter().map(|&(g, _)| parts[g].0.exact.hyperparameters().mean).collect();
    let mut results = vec![(0.0f64, 0.0f64); cells * nw];
    let stored_total: usize = stored.iter().sum();
    const C: usize = simd::TILE_CELLS;
    const L: usize = simd::TILE_LANES;
    // Scratch per worker, reused across its blocks: every value read is written first
    // (padding rows are zeroed), so reuse cannot change a result.
    let scratch = || {
        (
            vec![0.0f32; C * k],
            vec![0.0f32; C * stored_total],
            vec![0.0f32; C * nw * L],
            stored.iter().map(|&s| vec![0.0f32; BLOCK * s]).collect::<Vec<_>>(),
            vec![0.0f64; BLOCK * nw],
            vec![0.0f32; BLOCK],
        )
    };
    // A worker's scratch is made once per piece of work rayon hands out: a few long pieces
    // per thread rather than one per block (fresh scratch is fresh pages, and page faults).
    let pieces = 4 * rayon::current_num_threads();
    let min_len = cells.div_ceil(BLOCK).div_ceil(pieces).max(1);
    let blocks = results.par_chunks_mut(BLOCK * nw).zip(scaled.par_chunks(BLOCK * k)).with_min_len(min_len);
    blocks.for_each_init(scratch, |(x, tile, sums, kernels, means, q), (out, block)| {
        let rows = block.len() / k;
        let padded = rows.div_ceil(simd::PRODUCT_ROWS) * simd::PRODUCT_ROWS;
        for first in (0..rows).step_by(C) {
            let here = C.min(rows - first);
            x.fill(0.0);
            x[..here * k].copy_from_slice(&block[first * k..(first + here) * k]);
            simd::kernel_tile(&spec, x, tile, sums);
            let mut offset = 0;
            for (g, &s) in stored.iter().enumerate() {
                for c in 0..here {
                    kernels[g][(first + c) * s..(first + c + 1) * s]
                        .copy_from_slice(&tile[offset + c * s..offset + (c + 1) * s]);
                }
                offset += C * s;
            }
            for c in 0..here {
                for (w, &mean) in prior_means.iter().enumerate() {
                    means[(first + c) * nw + w] = mean + simd::reduce_lanes(&sums[(c * nw + w) * L..]) as f64;
                }
            }
        }
        for (g, kernel) in kernels.iter_mut().enumerate() {
            kernel[rows * stored[g]..padded * stored[g]].fill(0.0);
        }
        for (w, &(g, p)) in slots.iter().enumerate() {
            let (gp, projections) = parts[g];
            let proj = projections[p];
            if gp.depth > 0 && proj.rank > 0 {
                let trapezoid =
                    simd::Trapezoid { panels: &proj.projection, depth: gp.depth, width: proj.width, rank: proj.rank };
                simd::sum_of_squared_products(&kernels[g], padded, stored[g], &trapezoid, q);
            } else {
                q.fill(0.0);
            }
            let hyper = gp.exact.hyperparameters();
            let include_noise = gp.exact.includes_noise();
            for c in 0..rows {
                let mut var = (hyper.signal_variance - q[c] as f64).max(0.0);
                if include_noise {
                    var += hyper.noise_variance;
                }
                out[c * nw + w] = (means[c * nw + w], var);
            }
        }
    });
    let mut out: Vec<Predictions> = parts.iter().map(|(_, p)| Vec::with_capacity(p.len())).collect();
    for (w, &(g, _)) in slots.iter().enumerate() {
        out[g].push((0..cells).map(|c| results[c * nw + w]).unzip());
    }
    Ok(out)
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
