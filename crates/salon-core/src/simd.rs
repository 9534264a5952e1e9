//! The hot loops of the fast GP path, compiled for AVX-512, for AVX2 + FMA and for the
//! baseline x86-64 (or any other target), and picked once at run time.
//!
//! The workspace builds for the baseline target (SSE2), so that a binary runs on any x86-64
//! machine; these few loops are where wider vectors pay. Each loop body is written once, in
//! plain Rust, and instantiated inside `#[target_feature]` functions, where the compiler
//! vectorises it with the wider registers. The one exception is the variance product
//! ([`sum_of_squared_products`]), whose AVX-512 version uses intrinsics to keep an 8 × 32 tile
//! of accumulators in registers.
//!
//! Determinism: every output value is computed by the same operations in the same order
//! whatever the block or thread it falls in, so results do not depend on the thread count. They
//! can differ in the last bits between machines with different instruction sets (the AVX-512
//! product fuses multiply and add); `SALON_SIMD=baseline` forces the baseline loops.

#![allow(unsafe_code)]

use std::sync::OnceLock;

/// The instruction set the fast loops use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Baseline,
}

impl Isa {
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Baseline => "baseline",
        }
    }
}

/// The best instruction set this machine has, or the one `SALON_SIMD` (`avx512`, `avx2`,
/// `baseline`) asks for when the machine has it. Decided once per process.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        let best = detect();
        match std::env::var("SALON_SIMD").as_deref() {
            Ok("baseline") => Isa::Baseline,
            Ok("avx2") if best != Isa::Baseline => Isa::Avx2,
            _ => best,
        }
    })
}

fn detect() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return Isa::Avx512;
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2;
        }
    }
    Isa::Baseline
}

/// Declares `pub fn $name` that runs `$body` (an `#[inline(always)]` function of plain Rust with
/// fixed-order sums) compiled for the machine's widest vectors; the results do not depend on
/// the vector width.
macro_rules! dispatch {
    ($(#[$doc:meta])* $name:ident => $body:ident ($($arg:ident : $ty:ty),*) -> $ret:ty) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            fn avx512($($arg: $ty),*) -> $ret {
                $body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2($($arg: $ty),*) -> $ret {
                $body($($arg),*)
            }
            // Safe: each variant runs only where `isa()` found its instructions.
            #[allow(unsafe_code)]
            match $crate::simd::isa() {
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Isa::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Isa::Avx2 => unsafe { avx2($($arg),*) },
                _ => $body($($arg),*),
            }
        }
    };
}
pub(crate) use dispatch;

/// `exp(−s / 2)` for `s ≥ 0` in single precision (relative error below 3e-7; 0 below e⁻⁸⁷),
/// branch-free so that it vectorises: `2^(round(t))` from the exponent bits, times a degree-6
/// Taylor polynomial on the remainder `|f| ≤ ln 2 / 2`.
#[inline(always)]
pub fn exp_neg_half(s: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2²³: adding and subtracting it rounds to an integer
    let t = (-0.5 * std::f32::consts::LOG2_E * s).max(-126.0);
    let big = t + ROUND;
    let r = big - ROUND;
    // The rounded integer sits in the low mantissa bits of `big` (no float-to-int conversion,
    // whose saturating semantics do not vectorise).
    let exponent = big.to_bits() as i32 - ROUND.to_bits() as i32;
    let f = (t - r) * std::f32::consts::LN_2;
    let p = 1.0 + f * (1.0 + f * (0.5 + f * (1.0 / 6.0 + f * (1.0 / 24.0 + f * (1.0 / 120.0 + f * (1.0 / 720.0))))));
    let scale = f32::from_bits(((exponent + 127) as u32) << 23);
    p * scale
}

dispatch!(
    /// `out[i] = exp(−½ Σ_d (x[d] − points[d·n + i])²)` for `i < n`: one row of an RBF kernel
    /// matrix, against points stored transposed (`x.len()` rows of `n`).
    kernel_row => kernel_row_checked(x: &[f32], points_t: &[f32], n: usize, out: &mut [f32]) -> ()
);

#[inline(always)]
fn kernel_row_checked(x: &[f32], points_t: &[f32], n: usize, out: &mut [f32]) {
    assert!(points_t.len() >= x.len() * n && out.len() >= n, "kernel_row: slices too short");
    kernel_row_body(x, points_t, n, out)
}

#[inline(always)]
fn kernel_row_body(x: &[f32], points_t: &[f32], n: usize, out: &mut [f32]) {
    let out = &mut out[..n];
    out.fill(0.0);
    for (d, &xd) in x.iter().enumerate() {
        for (o, &p) in out.iter_mut().zip(&points_t[d * n..(d + 1) * n]) {
            let e = xd - p;
            *o += e * e;
        }
    }
    for o in out.iter_mut() {
        *o = exp_neg_half(*o);
    }
}

dispatch!(
    /// `Σ a[i] · b[i]` in single precision over sixteen running sums in a fixed order.
    dot_f32 => dot_f32_body(a: &[f32], b: &[f32]) -> f32
);

#[inline(always)]
fn dot_f32_body(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 16;
    let n = a.len().min(b.len());
    let whole = n - n % LANES;
    let mut acc = [0.0f32; LANES];
    for (x, y) in a[..whole].chunks_exact(LANES).zip(b[..whole].chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] += acc[l + width];
        }
    }
    let mut s = acc[0];
    for i in whole..n {
        s += a[i] * b[i];
    }
    s
}

/// `y[i] −= c · x[i]` in double precision (the row update of a triangular solve).
#[inline(always)]
fn axpy_neg_body(c: f64, x: &[f64], y: &mut [f64]) {
    for (v, &u) in y.iter_mut().zip(x) {
        *v -= c * u;
    }
}

dispatch!(
    /// Solves `L X = B` in place for lower-triangular `L` (`n × n`, row-major) and `B` with `m`
    /// columns (`n × m`, row-major), by row updates over whole rows of `X`.
    forward_substitute_rows => forward_substitute_rows_body(l: &[f64], n: usize, b: &mut [f64], m: usize) -> ()
);

#[inline(always)]
fn forward_substitute_rows_body(l: &[f64], n: usize, b: &mut [f64], m: usize) {
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i * m);
        let row = &mut rest[..m];
        for (j, done_row) in done.chunks_exact(m).enumerate() {
            let lij = l[i * n + j];
            if lij != 0.0 {
                axpy_neg_body(lij, done_row, row);
            }
        }
        let inv = 1.0 / l[i * n + i];
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

/// `G = Bᵀ B` for `B` (`n × m`, row-major): `G` is `m × m`, row-major, each entry summed over
/// the rows of `B` in order. Rows of `G` in blocks over the threads (the sums do not depend on the
/// split).
pub fn gram(b: &[f64], n: usize, m: usize) -> Vec<f64> {
    use rayon::prelude::*;
    const ROWS: usize = 16;
    let mut g = vec![0.0; m * m];
    if m > 0 {
        g.par_chunks_mut(ROWS * m).enumerate().for_each(|(block, out)| gram_rows(b, n, m, block * ROWS, out));
    }
    g
}

dispatch!(
    /// Rows `first..` of `Bᵀ B` into `out` (as many rows as it holds).
    gram_rows => gram_rows_body(b: &[f64], n: usize, m: usize, first: usize, out: &mut [f64]) -> ()
);

#[inline(always)]
fn gram_rows_body(b: &[f64], n: usize, m: usize, first: usize, out: &mut [f64]) {
    let rows = out.len() / m;
    for row in b[..n * m].chunks_exact(m) {
        for a in 0..rows {
            let ra = row[first + a];
            if ra != 0.0 {
                for (v, &rb) in out[a * m..(a + 1) * m].iter_mut().zip(row) {
                    *v += ra * rb;
                }
            }
        }
    }
}

/// Rows handled together by [`sum_of_squared_products`]; callers pad blocks to a multiple.
pub const PRODUCT_ROWS: usize = 8;
/// Column multiple of the right-hand matrix of [`sum_of_squared_products`] (zero-padded).
pub const PRODUCT_COLUMNS: usize = 32;

/// `q[i] = Σ_j (Σ_p a[i·depth + p] · w[p·width + j])²` for `i < rows`: the squared norm of each
/// row of the product `A · W`, without storing the product. `rows` must be a multiple of
/// [`PRODUCT_ROWS`] and `width` of [`PRODUCT_COLUMNS`].
pub fn sum_of_squared_products(
    a: &[f32],
    rows: usize,
    stride: usize,
    depth: usize,
    w: &[f32],
    width: usize,
    q: &mut [f32],
) {
    assert!(
        rows.is_multiple_of(PRODUCT_ROWS)
            && width.is_multiple_of(PRODUCT_COLUMNS)
            && depth <= stride
            && a.len() >= rows * stride
            && w.len() >= depth * width
            && q.len() >= rows,
        "sum_of_squared_products: shapes do not fit"
    );
    match isa() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { sum_of_squared_products_avx512(a, rows, stride, depth, w, width, q) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { sum_of_squared_products_avx2(a, rows, stride, depth, w, width, q) },
        _ => sum_of_squared_products_body(a, rows, stride, depth, w, width, q),
    }
}

#[inline(always)]
fn sum_of_squared_products_body(
    a: &[f32],
    rows: usize,
    stride: usize,
    depth: usize,
    w: &[f32],
    width: usize,
    q: &mut [f32],
) {
    const COLS: usize = 16;
    for i in 0..rows {
        let row = &a[i * stride..i * stride + depth];
        let mut total = 0.0f32;
        for j in (0..width).step_by(COLS) {
            let mut acc = [0.0f32; COLS];
            for (p, &av) in row.iter().enumerate() {
                let wr = &w[p * width + j..p * width + j + COLS];
                for l in 0..COLS {
                    acc[l] += av * wr[l];
                }
            }
            for v in acc {
                total += v * v;
            }
        }
        q[i] = total;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sum_of_squared_products_avx2(
    a: &[f32],
    rows: usize,
    stride: usize,
    depth: usize,
    w: &[f32],
    width: usize,
    q: &mut [f32],
) {
    sum_of_squared_products_body(a, rows, stride, depth, w, width, q)
}

/// An 8-row × 32-column tile of accumulators (16 of the 32 zmm registers) per step of `p`:
/// two loads of `W`, eight broadcasts of `A`, sixteen fused multiply-adds.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sum_of_squared_products_avx512(
    a: &[f32],
    rows: usize,
    stride: usize,
    depth: usize,
    w: &[f32],
    width: usize,
    q: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (ap, wp) = (a.as_ptr(), w.as_ptr());
    for i in (0..rows).step_by(PRODUCT_ROWS) {
        let mut row_totals = [0.0f32; PRODUCT_ROWS];
        for j in (0..width).step_by(PRODUCT_COLUMNS) {
            let mut acc = [[_mm512_setzero_ps(); 2]; PRODUCT_ROWS];
            for p in 0..depth {
                // In bounds: p < depth, j + 32 ≤ width, i + 8 ≤ rows (checked by the caller's assert).
                let (b0, b1) = unsafe {
                    let base = wp.add(p * width + j);
                    (_mm512_loadu_ps(base), _mm512_loadu_ps(base.add(16)))
                };
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let av = _mm512_set1_ps(unsafe { *ap.add((i + r) * stride + p) });
                    acc_r[0] = _mm512_fmadd_ps(av, b0, acc_r[0]);
                    acc_r[1] = _mm512_fmadd_ps(av, b1, acc_r[1]);
                }
            }
            for (r, acc_r) in acc.iter().enumerate() {
                let s = _mm512_fmadd_ps(acc_r[1], acc_r[1], _mm512_mul_ps(acc_r[0], acc_r[0]));
                row_totals[r] += _mm512_reduce_add_ps(s);
            }
        }
        q[i..i + PRODUCT_ROWS].copy_from_slice(&row_totals);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_neg_half_matches_libm() {
        // The argument −s/2 · log₂e is rounded to single precision, so the relative error grows
        // with s (about 3e-8 · s); the polynomial adds less than 3e-7.
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let s = i as f32 * 1e-3;
            let exact = (-0.5 * s as f64).exp();
            let got = exp_neg_half(s) as f64;
            if exact > 1e-30 {
                worst = worst.max(((got - exact) / exact).abs() / (3e-7 + 4e-8 * s as f64));
            }
        }
        assert!(worst < 1.0, "worst relative error {worst} of the bound");
        assert_eq!(exp_neg_half(0.0), 1.0);
        assert!(exp_neg_half(1e6) < 1e-37);
    }

    #[test]
    fn the_product_matches_a_plain_double_precision_sum() {
        let (rows, depth, width) = (16, 37, 64);
        let a: Vec<f32> = (0..rows * depth).map(|i| ((i * 7919) % 113) as f32 / 113.0 - 0.5).collect();
        let w: Vec<f32> = (0..depth * width).map(|i| ((i * 104_729) % 97) as f32 / 97.0 - 0.5).collect();
        let mut q = vec![0.0; rows];
        sum_of_squared_products(&a, rows, depth, depth, &w, width, &mut q);
        let mut base = vec![0.0; rows];
        sum_of_squared_products_body(&a, rows, depth, depth, &w, width, &mut base);
        for i in 0..rows {
            let mut exact = 0.0f64;
            for j in 0..width {
                let s: f64 = (0..depth).map(|p| a[i * depth + p] as f64 * w[p * width + j] as f64).sum();
                exact += s * s;
            }
            assert!((q[i] as f64 - exact).abs() < 1e-5 * exact.max(1.0), "row {i}: {} vs {exact}", q[i]);
            assert!((base[i] as f64 - exact).abs() < 1e-5 * exact.max(1.0));
        }
    }

    #[test]
    fn kernel_rows_and_dots_match_double_precision() {
        let (k, n) = (3, 21);
        let pts: Vec<f32> = (0..k * n).map(|i| (i % 11) as f32 * 0.3 - 1.0).collect();
        let x = [0.2f32, -0.4, 0.9];
        let mut row = vec![0.0; n];
        kernel_row(&x, &pts, n, &mut row);
        for i in 0..n {
            let s: f64 = (0..k).map(|d| (x[d] as f64 - pts[d * n + i] as f64).powi(2)).sum();
            assert!((row[i] as f64 - (-0.5 * s).exp()).abs() < 1e-6);
        }
        let b: Vec<f32> = (0..n).map(|i| i as f32 - 10.0).collect();
        let exact: f64 = row.iter().zip(&b).map(|(&a, &b)| a as f64 * b as f64).sum();
        assert!((dot_f32(&row, &b) as f64 - exact).abs() < 1e-5);
    }
}
