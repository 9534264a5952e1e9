//! The hot loops of the fast GP path, compiled for AVX-512, for AVX2 + FMA and for the
//! baseline x86-64 (or any other target), and picked once at run time.
//!
//! The workspace builds for the baseline target (SSE2), so that a binary runs on any x86-64
//! machine; these few loops are where wider vectors pay. Each loop body is written once, in
//! plain Rust, and instantiated inside `#[target_feature]` functions, where the compiler
//! vectorises it with the wider registers. The two exceptions are the variance product
//! ([`sum_of_squared_products`]), whose AVX-512 and AVX2 versions use intrinsics to keep a
//! 12 × 32 (6 × 16) tile of accumulators in registers, and the kernel rows of the GPs
//! ([`kernel_tile`]), whose AVX-512 and AVX2 versions keep eight cells' distances and
//! exponentials in registers (the auto-vectorised bodies run at about a fifth of the FMA peak).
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

/// `exp(x)` for `x ≤ 0` in double precision (relative error below 1e-15; e⁻⁷⁰⁸ below −708),
/// branch-free so that it vectorises: `2^round(x log₂e)` from the exponent bits, times a
/// degree-12 Taylor polynomial on the remainder (|f| ≤ ln 2 / 2, reduced with ln 2 in two parts).
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    // 1.5 · 2⁵²: adding and subtracting it rounds to an integer.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    // ln 2 in two parts: the high one with its low 32 bits zero, the low one the rest (fdlibm's).
    const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
    let x = x.clamp(-708.0, 0.0);
    let big = x * std::f64::consts::LOG2_E + ROUND;
    let r = big - ROUND;
    let exponent = big.to_bits() as i64 - ROUND.to_bits() as i64;
    // r has at most ten bits, so r · LN2_HI is exact.
    let f = (x - r * LN2_HI) - r * LN2_LO;
    let mut p = 1.0 / 479_001_600.0; // 1 / 12!
    for c in [
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * f + c;
    }
    p * f64::from_bits(((exponent + 1023) as u64) << 52)
}

dispatch!(
    /// `v ← exp(−v / 2)` for each `v ≥ 0` of `values` ([`exp_nonpositive`]): the RBF kernel of
    /// squared scaled distances, for the fast path's factorisations.
    kernel_of_squared_distances => kernel_of_squared_distances_body(values: &mut [f64]) -> ()
);

#[inline(always)]
fn kernel_of_squared_distances_body(values: &mut [f64]) {
    for v in values.iter_mut() {
        *v = exp_nonpositive(-0.5 * *v);
    }
}

/// Cells handled together by [`kernel_tile`].
pub const TILE_CELLS: usize = 8;
/// Training columns per step of [`kernel_tile`] (one 512-bit vector of `f32`); the columns of
/// its inputs are zero-padded to a multiple.
pub const TILE_LANES: usize = 16;

/// Where [`TileSpec::points_t`] keeps coordinate `d` of training column `i`: blocks of
/// [`TILE_LANES`] columns one after another, each `k × TILE_LANES` row-major, so that one step
/// of the kernel pass reads one contiguous block.
pub fn blocked_point(k: usize, i: usize, d: usize) -> usize {
    (i / TILE_LANES) * k * TILE_LANES + d * TILE_LANES + i % TILE_LANES
}

/// How one GP's descriptor kernel follows from the squared distance `D` that [`kernel_tile`]
/// computes in the first GP's units (their lengthscales proportional, `ℓ_g = ℓ_0 / √p`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KernelPower {
    /// `exp(−D/2)^p`, by `p − 1` multiplications (the second GP of the defaults: `p = 4`).
    Whole(u32),
    /// `exp(−p·D/2)`.
    Scaled(f32),
}

/// What [`kernel_tile`] computes for one GP.
#[derive(Debug, Clone, Copy)]
pub struct TileOutput {
    pub power: KernelPower,
    /// Leading columns of the kernel rows to store (a multiple of [`TILE_LANES`]).
    pub stored: usize,
}

/// What stays the same across the tiles of one prediction: the training points, the GPs and
/// the weight vectors.
#[derive(Debug, Clone, Copy)]
pub struct TileSpec<'a> {
    /// Training points in blocks of [`TILE_LANES`] columns ([`blocked_point`]; `columns` a
    /// multiple of [`TILE_LANES`], zero padding).
    pub points_t: &'a [f32],
    pub columns: usize,
    /// One per GP.
    pub outputs: &'a [TileOutput],
    /// Weight vectors, `columns` long each, one after another.
    pub weights: &'a [f32],
    /// The GP (index into `outputs`) of each weight vector.
    pub weight_gp: &'a [usize],
}

/// For [`TILE_CELLS`] cells `x` (`TILE_CELLS × k`) against the training points of `spec`:
/// the squared distances `D`, then for each GP `g` of `outputs` its kernel values, of which the first `stored` columns go
/// to `kernels` (GP after GP, each `TILE_CELLS` rows of `stored`), and the running sums of
/// each weight vector `w` (`columns` long, belonging to GP `weight_gp[w]`) times its GP's
/// kernel row, lane by lane, into `sums` (`TILE_CELLS × weights × TILE_LANES`, overwritten).
/// One pass over the training points serves every GP and every weight vector: the shared
/// distance is computed once, and the kernel values never leave the registers for the sums.
pub fn kernel_tile(spec: &TileSpec, x: &[f32], kernels: &mut [f32], sums: &mut [f32]) {
    check_tile_shapes(spec, x, kernels, sums);
    match isa() {
        // Safe: each variant runs only where `isa()` found its instructions, and the shapes
        // were checked above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { kernel_tile_avx512(spec, x, kernels, sums) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { kernel_tile_avx2(spec, x, kernels, sums) },
        _ => kernel_tile_body(spec, x, kernels, sums),
    }
}

fn check_tile_shapes(spec: &TileSpec, x: &[f32], kernels: &[f32], sums: &[f32]) {
    let TileSpec { points_t, columns, outputs, weights, weight_gp } = *spec;
    const L: usize = TILE_LANES;
    let k = x.len() / TILE_CELLS;
    let stored_total: usize = outputs.iter().map(|o| o.stored).sum();
    assert!(
        columns.is_multiple_of(L)
            && x.len() == TILE_CELLS * k
            && points_t.len() >= k * columns
            && outputs.iter().all(|o| o.stored.is_multiple_of(L) && o.stored <= columns)
            && kernels.len() >= TILE_CELLS * stored_total
            && weights.len() >= weight_gp.len() * columns
            && weight_gp.iter().all(|&g| g < outputs.len())
            && sums.len() >= TILE_CELLS * weight_gp.len() * L,
        "kernel_tile: shapes do not fit"
    );
}

/// `exp(−s/2)` for eight `s ≥ 0` at once: the same reduction as [`exp_neg_half`] (the
/// rounding constant, then the exponent bits), with fused multiply-adds for the polynomial.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp_neg_half_avx2(s: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    const ROUND: f32 = 12_582_912.0;
    let t = _mm256_max_ps(_mm256_mul_ps(s, _mm256_set1_ps(-0.5 * std::f32::consts::LOG2_E)), _mm256_set1_ps(-126.0));
    let big = _mm256_add_ps(t, _mm256_set1_ps(ROUND));
    let r = _mm256_sub_ps(big, _mm256_set1_ps(ROUND));
    let exponent = _mm256_sub_epi32(_mm256_castps_si256(big), _mm256_set1_epi32(ROUND.to_bits() as i32));
    let f = _mm256_mul_ps(_mm256_sub_ps(t, r), _mm256_set1_ps(std::f32::consts::LN_2));
    let mut p = _mm256_set1_ps(1.0 / 720.0);
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(c));
    }
    let scale = _mm256_slli_epi32::<23>(_mm256_add_epi32(exponent, _mm256_set1_epi32(127)));
    _mm256_mul_ps(p, _mm256_castsi256_ps(scale))
}

/// [`exp_neg_half_avx2`] of four vectors, step by step across the four: the steps of one
/// exponential depend on each other (about forty cycles from input to output), and written one
/// exponential after another they left the machine waiting.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp_neg_half_avx2_x4(s: [std::arch::x86_64::__m256; 4]) -> [std::arch::x86_64::__m256; 4] {
    use std::arch::x86_64::*;
    const ROUND: f32 = 12_582_912.0;
    let (scale_in, floor, round) =
        (_mm256_set1_ps(-0.5 * std::f32::consts::LOG2_E), _mm256_set1_ps(-126.0), _mm256_set1_ps(ROUND));
    let mut t = [_mm256_setzero_ps(); 4];
    let mut big = t;
    let mut f = t;
    let mut p = t;
    for i in 0..4 {
        t[i] = _mm256_max_ps(_mm256_mul_ps(s[i], scale_in), floor);
        big[i] = _mm256_add_ps(t[i], round);
    }
    for i in 0..4 {
        let r = _mm256_sub_ps(big[i], round);
        f[i] = _mm256_mul_ps(_mm256_sub_ps(t[i], r), _mm256_set1_ps(std::f32::consts::LN_2));
        p[i] = _mm256_set1_ps(1.0 / 720.0);
    }
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        let c = _mm256_set1_ps(c);
        for i in 0..4 {
            p[i] = _mm256_fmadd_ps(p[i], f[i], c);
        }
    }
    let bias = _mm256_set1_epi32(127 - ROUND.to_bits() as i32);
    let mut out = p;
    for i in 0..4 {
        // The exponent bits: (big − ROUND's bits) + 127, shifted into place.
        let exponent = _mm256_add_epi32(_mm256_castps_si256(big[i]), bias);
        out[i] = _mm256_mul_ps(p[i], _mm256_castsi256_ps(_mm256_slli_epi32::<23>(exponent)));
    }
    out
}

/// [`kernel_tile`] with AVX2, two cells at a time: first the two cells' whole kernel rows (one
/// per GP) into a scratch row, then each weight vector's running sums over its GP's row while
/// the row is in the L1 cache, then the leading `stored` entries copied out. Computing the
/// sums beside the exponentials, as the AVX-512 version does, needs more than AVX2's sixteen
/// registers (that version executed about 1.5 times the instructions per kernel value here),
/// and one cell at a time waits on the latency of its distance and exponential chains.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn kernel_tile_avx2(spec: &TileSpec, x: &[f32], kernels: &mut [f32], sums: &mut [f32]) {
    thread_local! {
        static ROWS: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    ROWS.with_borrow_mut(|rows| {
        let need = PAIR * spec.outputs.len() * spec.columns;
        if rows.len() < need {
            rows.resize(need, 0.0);
        }
        // The descriptor length of the defaults (k-means centres) as a constant, so that the
        // loop over the coordinates unrolls.
        if x.len() == TILE_CELLS * 8 {
            kernel_tile_avx2_rows::<8>(spec, x, kernels, sums, rows)
        } else {
            kernel_tile_avx2_rows::<0>(spec, x, kernels, sums, rows)
        }
    })
}

/// Cells per pass of [`kernel_tile_avx2`].
const PAIR: usize = 2;
const _: () = assert!(TILE_CELLS.is_multiple_of(PAIR));

/// [`kernel_tile_avx2`] with the descriptor length `K` fixed, or read from `x` when `K` is 0.
/// `rows` holds `PAIR × outputs` rows of `columns` (row `c · outputs + g`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn kernel_tile_avx2_rows<const K: usize>(
    spec: &TileSpec,
    x: &[f32],
    kernels: &mut [f32],
    sums: &mut [f32],
    rows: &mut [f32],
) {
    let TileSpec { points_t, columns, outputs, weights, weight_gp } = *spec;
    use std::arch::x86_64::*;
    const L: usize = TILE_LANES;
    const C: usize = TILE_CELLS;
    let k = if K == 0 { x.len() / C } else { K };
    let (nw, no) = (weight_gp.len(), outputs.len());
    let (pp, rp, wp, xp) = (points_t.as_ptr(), rows.as_mut_ptr(), weights.as_ptr(), x.as_ptr());
    for first_cell in (0..C).step_by(PAIR) {
        // A block of sixteen columns per step, as two halves of eight, for both cells: four
        // distances, each summed in two chains (even and odd coordinates), and four
        // exponentials in flight.
        for block in (0..columns).step_by(L) {
            // In bounds: the block's k × 16 points lie below k · columns (checked by
            // `check_tile_shapes`), and the pair's coordinates below C · k.
            let pb = unsafe { pp.add(block * k) };
            let mut chains = [[[_mm256_setzero_ps(); 2]; 2]; PAIR];
            for d in 0..k {
                let p = unsafe { [_mm256_loadu_ps(pb.add(d * L)), _mm256_loadu_ps(pb.add(d * L + 8))] };
                for (c, chains_c) in chains.iter_mut().enumerate() {
                    let xd = _mm256_set1_ps(unsafe { *xp.add((first_cell + c) * k + d) });
                    for (half, chain) in chains_c.iter_mut().enumerate() {
                        let e = _mm256_sub_ps(xd, p[half]);
                        chain[d % 2] = _mm256_fmadd_ps(e, e, chain[d % 2]);
                    }
                }
            }
            // Plain loops, not closures: a closure does not inherit the target features, and
            // its intrinsics would not inline.
            const _: () = assert!(PAIR == 2);
            let mut dist = [[_mm256_setzero_ps(); 2]; PAIR];
            for c in 0..PAIR {
                for half in 0..2 {
                    dist[c][half] = _mm256_add_ps(chains[c][half][0], chains[c][half][1]);
                }
            }
            let [b00, b01, b10, b11] = exp_neg_half_avx2_x4([dist[0][0], dist[0][1], dist[1][0], dist[1][1]]);
            let base = [[b00, b01], [b10, b11]];
            for (g, output) in outputs.iter().enumerate() {
                let mut e = base;
                match output.power {
                    // The powers of the defaults without a loop (its counter cost more than
                    // the multiplications).
                    KernelPower::Whole(1) => {}
                    KernelPower::Whole(4) => {
                        for c in 0..PAIR {
                            for half in 0..2 {
                                let square = _mm256_mul_ps(base[c][half], base[c][half]);
                                e[c][half] = _mm256_mul_ps(square, square);
                            }
                        }
                    }
                    KernelPower::Whole(p) => {
                        for _ in 1..p {
                            for c in 0..PAIR {
                                for half in 0..2 {
                                    e[c][half] = _mm256_mul_ps(e[c][half], base[c][half]);
                                }
                            }
                        }
                    }
                    KernelPower::Scaled(f) => {
                        for c in 0..PAIR {
                            for half in 0..2 {
                                e[c][half] = exp_neg_half_avx2(_mm256_mul_ps(_mm256_set1_ps(f), dist[c][half]));
                            }
                        }
                    }
                }
                for (c, e_c) in e.iter().enumerate() {
                    // In bounds: (c · no + g) · columns + block + 16 ≤ PAIR · no · columns ≤ rows.len().
                    unsafe {
                        let row = rp.add((c * no + g) * columns + block);
                        _mm256_storeu_ps(row, e_c[0]);
                        _mm256_storeu_ps(row.add(8), e_c[1]);
                    }
                }
            }
        }
        // The weight vectors' sums: both cells' in one pass over the columns, two chains
        // each. Column i goes to lane i mod 16, as in the other versions.
        for (w, &g) in weight_gp.iter().enumerate() {
            let mut acc = [[_mm256_setzero_ps(); 2]; PAIR];
            for column in (0..columns).step_by(L) {
                // In bounds: column + 16 ≤ columns; g < outputs; w < nw.
                unsafe {
                    let wv = wp.add(w * columns + column);
                    let (w0, w1) = (_mm256_loadu_ps(wv), _mm256_loadu_ps(wv.add(8)));
                    for (c, acc_c) in acc.iter_mut().enumerate() {
                        let row = rp.add((c * no + g) * columns + column);
                        acc_c[0] = _mm256_fmadd_ps(_mm256_loadu_ps(row), w0, acc_c[0]);
                        acc_c[1] = _mm256_fmadd_ps(_mm256_loadu_ps(row.add(8)), w1, acc_c[1]);
                    }
                }
            }
            for (c, acc_c) in acc.iter().enumerate() {
                let at = ((first_cell + c) * nw + w) * L;
                // In bounds: at + 16 ≤ C · nw · 16 ≤ sums.len().
                unsafe {
                    _mm256_storeu_ps(sums.as_mut_ptr().add(at), acc_c[0]);
                    _mm256_storeu_ps(sums.as_mut_ptr().add(at + 8), acc_c[1]);
                }
            }
        }
        let mut offset = 0;
        for (g, output) in outputs.iter().enumerate() {
            for c in 0..PAIR {
                let cell = first_cell + c;
                let row = (c * no + g) * columns;
                kernels[offset + cell * output.stored..offset + (cell + 1) * output.stored]
                    .copy_from_slice(&rows[row..row + output.stored]);
            }
            offset += C * output.stored;
        }
    }
}

/// `exp(−s/2)` for sixteen `s ≥ 0` at once: the same reduction as [`exp_neg_half`], with fused
/// multiply-adds for the polynomial and `vscalefps` for the power of two.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn exp_neg_half_avx512(s: std::arch::x86_64::__m512) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let t = _mm512_max_ps(_mm512_mul_ps(s, _mm512_set1_ps(-0.5 * std::f32::consts::LOG2_E)), _mm512_set1_ps(-126.0));
    let r = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(t);
    let f = _mm512_mul_ps(_mm512_sub_ps(t, r), _mm512_set1_ps(std::f32::consts::LN_2));
    let mut p = _mm512_set1_ps(1.0 / 720.0);
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(c));
    }
    _mm512_scalef_ps(p, r)
}

/// [`kernel_tile`] with the tile's cells' distances and exponentials in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn kernel_tile_avx512(spec: &TileSpec, x: &[f32], kernels: &mut [f32], sums: &mut [f32]) {
    let TileSpec { points_t, columns, outputs, weights, weight_gp } = *spec;
    use std::arch::x86_64::*;
    const L: usize = TILE_LANES;
    const C: usize = TILE_CELLS;
    let k = x.len() / C;
    let nw = weight_gp.len();
    sums[..C * nw * L].fill(0.0);
    let (pp, kp, wp, sp) = (points_t.as_ptr(), kernels.as_mut_ptr(), weights.as_ptr(), sums.as_mut_ptr());
    for chunk in (0..columns).step_by(L) {
        let mut dist = [_mm512_setzero_ps(); C];
        for d in 0..k {
            // In bounds: d < k, chunk + 16 ≤ columns (checked by `check_tile_shapes`).
            let p = unsafe { _mm512_loadu_ps(pp.add(chunk * k + d * L)) };
            for (c, dc) in dist.iter_mut().enumerate() {
                let e = _mm512_sub_ps(_mm512_set1_ps(x[c * k + d]), p);
                *dc = _mm512_fmadd_ps(e, e, *dc);
            }
        }
        let base = dist.map(|dc| exp_neg_half_avx512(dc));
        let mut offset = 0;
        for (g, output) in outputs.iter().enumerate() {
            let e: [__m512; C] = match output.power {
                KernelPower::Whole(p) => {
                    let mut e = base;
                    for _ in 1..p {
                        for (ec, bc) in e.iter_mut().zip(&base) {
                            *ec = _mm512_mul_ps(*ec, *bc);
                        }
                    }
                    e
                }
                KernelPower::Scaled(f) => dist.map(|dc| exp_neg_half_avx512(_mm512_mul_ps(_mm512_set1_ps(f), dc))),
            };
            if chunk < output.stored {
                for (c, ec) in e.iter().enumerate() {
                    // In bounds: offset + (c + 1) · stored ≤ C · Σ stored ≤ kernels.len().
                    unsafe { _mm512_storeu_ps(kp.add(offset + c * output.stored + chunk), *ec) };
                }
            }
            offset += C * output.stored;
            for (w, _) in weight_gp.iter().enumerate().filter(|&(_, &wg)| wg == g) {
                // In bounds: w < nw, chunk + 16 ≤ columns, (c · nw + w + 1) · 16 ≤ sums.len().
                let wv = unsafe { _mm512_loadu_ps(wp.add(w * columns + chunk)) };
                for (c, ec) in e.iter().enumerate() {
                    unsafe {
                        let at = sp.add((c * nw + w) * L);
                        _mm512_storeu_ps(at, _mm512_fmadd_ps(*ec, wv, _mm512_loadu_ps(at)));
                    }
                }
            }
        }
    }
}

#[inline(always)]
fn kernel_tile_body(spec: &TileSpec, x: &[f32], kernels: &mut [f32], sums: &mut [f32]) {
    let TileSpec { points_t, columns, outputs, weights, weight_gp } = *spec;
    const L: usize = TILE_LANES;
    let k = x.len() / TILE_CELLS;
    let nw = weight_gp.len();
    sums[..TILE_CELLS * nw * L].fill(0.0);
    for chunk in (0..columns).step_by(L) {
        let mut dist = [[0.0f32; L]; TILE_CELLS];
        for d in 0..k {
            let p = &points_t[chunk * k + d * L..chunk * k + (d + 1) * L];
            for (c, row) in dist.iter_mut().enumerate() {
                let xd = x[c * k + d];
                for l in 0..L {
                    let e = xd - p[l];
                    row[l] += e * e;
                }
            }
        }
        // Every cell's exponential in one loop nest: four independent chains, not one after
        // another (each is a dozen dependent operations).
        let mut base = [[0.0f32; L]; TILE_CELLS];
        for (b, row) in base.iter_mut().zip(&dist) {
            for l in 0..L {
                b[l] = exp_neg_half(row[l]);
            }
        }
        let mut offset = 0;
        for (g, output) in outputs.iter().enumerate() {
            let mut e = base;
            match output.power {
                KernelPower::Whole(p) => {
                    for _ in 1..p {
                        for (ec, bc) in e.iter_mut().zip(&base) {
                            for l in 0..L {
                                ec[l] *= bc[l];
                            }
                        }
                    }
                }
                KernelPower::Scaled(f) => {
                    for (ec, row) in e.iter_mut().zip(&dist) {
                        for l in 0..L {
                            ec[l] = exp_neg_half(f * row[l]);
                        }
                    }
                }
            }
            if chunk < output.stored {
                for (c, ec) in e.iter().enumerate() {
                    let at = offset + c * output.stored + chunk;
                    kernels[at..at + L].copy_from_slice(ec);
                }
            }
            offset += TILE_CELLS * output.stored;
            for (w, _) in weight_gp.iter().enumerate().filter(|&(_, &wg)| wg == g) {
                let wv = &weights[w * columns + chunk..w * columns + chunk + L];
                for (c, ec) in e.iter().enumerate() {
                    let s = &mut sums[(c * nw + w) * L..(c * nw + w + 1) * L];
                    for l in 0..L {
                        s[l] += ec[l] * wv[l];
                    }
                }
            }
        }
    }
}

/// The sum of one lane set of [`kernel_tile`]'s running sums, halving in a fixed order.
pub fn reduce_lanes(lanes: &[f32]) -> f32 {
    let mut acc = [0.0f32; TILE_LANES];
    acc.copy_from_slice(&lanes[..TILE_LANES]);
    let mut width = TILE_LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] += acc[l + width];
        }
    }
    acc[0]
}

/// Rows handled together by [`sum_of_squared_products`]; callers pad blocks to a multiple.
pub const PRODUCT_ROWS: usize = 12;
/// Column multiple of the right-hand matrix of [`sum_of_squared_products`] (zero-padded).
pub const PRODUCT_COLUMNS: usize = 32;

/// `W` (`depth × width`, row-major) in the layout [`sum_of_squared_products`] reads: panels of
/// [`PRODUCT_COLUMNS`] columns one after another, each `depth × PRODUCT_COLUMNS` row-major, so
/// that the product streams through memory in order.
pub fn panel_major(w: &[f32], depth: usize, width: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; depth * width];
    for p in 0..depth {
        for j in 0..width {
            let (panel, within) = (j / PRODUCT_COLUMNS, j % PRODUCT_COLUMNS);
            out[panel * depth * PRODUCT_COLUMNS + p * PRODUCT_COLUMNS + within] = w[p * width + j];
        }
    }
    out
}

/// `W` (`depth × width`) for [`sum_of_squared_products`]: laid out by [`panel_major`], and
/// **lower trapezoidal**: `W[p, j] = 0` for `p < j` and for `j ≥ rank`. The product skips those
/// zeros (a column group starting at `j` reads `A` from depth `j` on, and groups at or past
/// `rank` are not visited), which for a square-ish `W` is about a third of the multiply-adds.
/// Skipping a term that is exactly zero changes no sum, so the result is the full product's.
#[derive(Debug, Clone, Copy)]
pub struct Trapezoid<'a> {
    pub panels: &'a [f32],
    pub depth: usize,
    /// A multiple of [`PRODUCT_COLUMNS`].
    pub width: usize,
    /// Columns that may be non-zero (`≤ width`).
    pub rank: usize,
}

/// `q[i] = Σ_j (Σ_p a[i·stride + p] · W[p, j])²` for `i < rows`: the squared norm of each row
/// of the product `A · W`, without storing the product. `rows` must be a multiple of
/// [`PRODUCT_ROWS`].
pub fn sum_of_squared_products(a: &[f32], rows: usize, stride: usize, w: &Trapezoid, q: &mut [f32]) {
    assert!(
        rows.is_multiple_of(PRODUCT_ROWS)
            && w.width.is_multiple_of(PRODUCT_COLUMNS)
            && w.rank <= w.width
            && w.depth <= stride
            && a.len() >= rows * stride
            && w.panels.len() >= w.depth * w.width
            && q.len() >= rows,
        "sum_of_squared_products: shapes do not fit"
    );
    match isa() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { sum_of_squared_products_avx512(a, rows, stride, w, q) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { sum_of_squared_products_avx2(a, rows, stride, w, q) },
        _ => sum_of_squared_products_body(a, rows, stride, w, q),
    }
}

#[inline(always)]
fn sum_of_squared_products_body(a: &[f32], rows: usize, stride: usize, w: &Trapezoid, q: &mut [f32]) {
    const COLS: usize = 16;
    let Trapezoid { panels: w, depth, rank, .. } = *w;
    for i in 0..rows {
        let mut total = 0.0f32;
        for j in (0..rank).step_by(COLS) {
            let mut acc = [0.0f32; COLS];
            let panel = (j / PRODUCT_COLUMNS) * depth * PRODUCT_COLUMNS + j % PRODUCT_COLUMNS;
            for p in j.min(depth)..depth {
                let av = a[i * stride + p];
                let wr = &w[panel + p * PRODUCT_COLUMNS..panel + p * PRODUCT_COLUMNS + COLS];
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

/// Depth of the slices of `W` that the intrinsics versions of [`sum_of_squared_products`] keep
/// in the L1 cache while every row group of a block passes over them.
const DEPTH_SLICE: usize = 64;

/// A 6-row × 16-column tile of accumulators (12 of the 16 ymm registers) per step of `p`: two
/// loads of `W`, six broadcasts of `A`, twelve fused multiply-adds. The auto-vectorised body
/// keeps one row's accumulators only, so it loads `W` once per multiply-add and runs at a fifth
/// of the machine's peak; this tile reuses each load six times.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sum_of_squared_products_avx2(a: &[f32], rows: usize, stride: usize, w: &Trapezoid, q: &mut [f32]) {
    use std::arch::x86_64::*;
    const TILE_ROWS: usize = 6;
    const HALF: usize = PRODUCT_COLUMNS / 2;
    const _: () = assert!(PRODUCT_ROWS.is_multiple_of(TILE_ROWS) && HALF == 16);
    let Trapezoid { panels: w, depth, width, rank } = *w;
    let (ap, wp) = (a.as_ptr(), w.as_ptr());
    // The same traversal as the AVX-512 version (see there), with each 32-column panel taken
    // as two halves of sixteen columns, each half from depth `j + half·16` on.
    let groups = rows / TILE_ROWS;
    let mut state = vec![[_mm256_setzero_ps(); 2]; rows];
    q[..rows].fill(0.0);
    for j in (0..width).step_by(PRODUCT_COLUMNS) {
        for half in 0..2 {
            let start = j + half * HALF;
            if start >= rank {
                break;
            }
            let panel = j * depth + half * HALF;
            state.iter_mut().for_each(|s| *s = [_mm256_setzero_ps(); 2]);
            for first in (start.min(depth)..depth).step_by(DEPTH_SLICE) {
                let last = (first + DEPTH_SLICE).min(depth);
                for g in 0..groups {
                    let i = g * TILE_ROWS;
                    let mut acc = [[_mm256_setzero_ps(); 2]; TILE_ROWS];
                    acc.copy_from_slice(&state[i..i + TILE_ROWS]);
                    for p in first..last {
                        // In bounds: p < depth, j + 32 ≤ width, i + 6 ≤ rows (checked by the caller's assert).
                        let (b0, b1) = unsafe {
                            let base = wp.add(panel + p * PRODUCT_COLUMNS);
                            (_mm256_loadu_ps(base), _mm256_loadu_ps(base.add(8)))
                        };
                        for (r, acc_r) in acc.iter_mut().enumerate() {
                            let av = _mm256_set1_ps(unsafe { *ap.add((i + r) * stride + p) });
                            acc_r[0] = _mm256_fmadd_ps(av, b0, acc_r[0]);
                            acc_r[1] = _mm256_fmadd_ps(av, b1, acc_r[1]);
                        }
                    }
                    state[i..i + TILE_ROWS].copy_from_slice(&acc);
                }
            }
            for (total, acc_r) in q.iter_mut().zip(&state) {
                let s = _mm256_fmadd_ps(acc_r[1], acc_r[1], _mm256_mul_ps(acc_r[0], acc_r[0]));
                // A fixed halving order: 8 → 4 → 2 → 1 lanes.
                let s4 = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
                let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
                let s1 = _mm_add_ss(s2, _mm_shuffle_ps::<1>(s2, s2));
                *total += _mm_cvtss_f32(s1);
            }
        }
    }
}

/// A 12-row × 32-column tile of accumulators (24 of the 32 zmm registers) per step of `p`:
/// two loads of `W`, twelve broadcasts of `A`, twenty-four fused multiply-adds (an 8-row tile,
/// with fewer multiply-adds per load, was no faster in any run here).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn sum_of_squared_products_avx512(a: &[f32], rows: usize, stride: usize, w: &Trapezoid, q: &mut [f32]) {
    use std::arch::x86_64::*;
    let Trapezoid { panels: w, depth, width, rank } = *w;
    let (ap, wp) = (a.as_ptr(), w.as_ptr());
    // Column panels outermost, and within a panel the depth in slices of DEPTH_SLICE: a slice
    // of the panel (DEPTH_SLICE × 32) and of the rows stays in the L1 cache while every row
    // group passes over it, its accumulators parked in `state` between slices. Each
    // accumulator still adds its terms in ascending `p`, and each row's total the panels in
    // ascending order, so the slicing changes no result.
    let groups = rows / PRODUCT_ROWS;
    let mut state = vec![[_mm512_setzero_ps(); 2]; rows];
    q[..rows].fill(0.0);
    for j in (0..width.min(rank.next_multiple_of(PRODUCT_COLUMNS))).step_by(PRODUCT_COLUMNS) {
        let panel = j * depth;
        state.iter_mut().for_each(|s| *s = [_mm512_setzero_ps(); 2]);
        for first in (j.min(depth)..depth).step_by(DEPTH_SLICE) {
            let last = (first + DEPTH_SLICE).min(depth);
            for g in 0..groups {
                let i = g * PRODUCT_ROWS;
                let mut acc = [[_mm512_setzero_ps(); 2]; PRODUCT_ROWS];
                acc.copy_from_slice(&state[i..i + PRODUCT_ROWS]);
                for p in first..last {
                    // In bounds: p < depth, j + 32 ≤ width, i + 12 ≤ rows (checked by the caller's assert).
                    let (b0, b1) = unsafe {
                        let base = wp.add(panel + p * PRODUCT_COLUMNS);
                        (_mm512_loadu_ps(base), _mm512_loadu_ps(base.add(16)))
                    };
                    for (r, acc_r) in acc.iter_mut().enumerate() {
                        let av = _mm512_set1_ps(unsafe { *ap.add((i + r) * stride + p) });
                        acc_r[0] = _mm512_fmadd_ps(av, b0, acc_r[0]);
                        acc_r[1] = _mm512_fmadd_ps(av, b1, acc_r[1]);
                    }
                }
                state[i..i + PRODUCT_ROWS].copy_from_slice(&acc);
            }
        }
        for (total, acc_r) in q.iter_mut().zip(&state) {
            let s = _mm512_fmadd_ps(acc_r[1], acc_r[1], _mm512_mul_ps(acc_r[0], acc_r[0]));
            *total += _mm512_reduce_add_ps(s);
        }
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

    /// The product by every version this machine can run (the dispatch picks one only).
    fn product_by_every_isa(a: &[f32], rows: usize, w: &Trapezoid) -> Vec<(&'static str, Vec<f32>)> {
        let mut out = vec![];
        let mut q = vec![0.0; rows];
        sum_of_squared_products_body(a, rows, w.depth, w, &mut q);
        out.push(("baseline", q.clone()));
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                unsafe { sum_of_squared_products_avx2(a, rows, w.depth, w, &mut q) };
                out.push(("avx2", q.clone()));
            }
            if std::is_x86_feature_detected!("avx512f") {
                unsafe { sum_of_squared_products_avx512(a, rows, w.depth, w, &mut q) };
                out.push(("avx512", q.clone()));
            }
        }
        out
    }

    #[test]
    fn exp_nonpositive_matches_libm() {
        let mut worst = 0.0f64;
        for i in 0..400_000 {
            let x = -(i as f64) * 1.77e-3;
            let exact = x.exp();
            if exact > 1e-300 {
                worst = worst.max(((exp_nonpositive(x) - exact) / exact).abs());
            }
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-1e6) < 1e-300);
        let mut values = vec![0.0, 1.0, 4.0, 50.0];
        kernel_of_squared_distances(&mut values);
        for (v, s) in values.iter().zip([0.0f64, 1.0, 4.0, 50.0]) {
            assert!((v - (-0.5 * s).exp()).abs() <= 1e-15 * (-0.5 * s).exp());
        }
    }

    #[test]
    fn the_product_matches_a_plain_double_precision_sum() {
        // Three depth slices (the last one short), three column panels, the last one partly
        // past the rank; W lower trapezoidal, as the product requires.
        let (rows, depth, width, rank) = (2 * PRODUCT_ROWS, 150, 3 * PRODUCT_COLUMNS, 2 * PRODUCT_COLUMNS + 5);
        let a: Vec<f32> = (0..rows * depth).map(|i| ((i * 7919) % 113) as f32 / 113.0 - 0.5).collect();
        let w: Vec<f32> = (0..depth * width)
            .map(|i| {
                let (p, j) = (i / width, i % width);
                if p < j || j >= rank {
                    0.0
                } else {
                    ((i * 104_729) % 97) as f32 / 97.0 - 0.5
                }
            })
            .collect();
        let panels = panel_major(&w, depth, width);
        let trapezoid = Trapezoid { panels: &panels, depth, width, rank };
        let mut dispatched = vec![0.0; rows];
        sum_of_squared_products(&a, rows, depth, &trapezoid, &mut dispatched);
        let mut versions = product_by_every_isa(&a, rows, &trapezoid);
        versions.push(("dispatched", dispatched));
        for (name, q) in &versions {
            for i in 0..rows {
                let mut exact = 0.0f64;
                for j in 0..width {
                    let s: f64 = (0..depth).map(|p| a[i * depth + p] as f64 * w[p * width + j] as f64).sum();
                    exact += s * s;
                }
                assert!((q[i] as f64 - exact).abs() < 1e-5 * exact.max(1.0), "{name}, row {i}: {} vs {exact}", q[i]);
            }
        }
        // The baseline skips the zeros; a dense sum of every term in the same order (the same
        // per-column running sums of sixteen lanes) gives the same bits.
        for i in 0..rows {
            let mut total = 0.0f32;
            for j in (0..width).step_by(16) {
                let mut acc = [0.0f32; 16];
                for p in 0..depth {
                    for l in 0..16 {
                        acc[l] += a[i * depth + p] * w[p * width + j + l];
                    }
                }
                for v in acc {
                    total += v * v;
                }
            }
            assert_eq!(total.to_bits(), versions[0].1[i].to_bits(), "row {i}: skipping zeros changed a sum");
        }
    }

    #[test]
    fn the_kernel_tile_matches_double_precision_for_each_power() {
        // k = 8 (the defaults' descriptor length) takes the AVX2 version's unrolled path, k = 5
        // its general one.
        for k in [5usize, 8] {
            kernel_tile_matches_double_precision(k);
        }
    }

    fn kernel_tile_matches_double_precision(k: usize) {
        let n = 37usize;
        let columns = n.div_ceil(TILE_LANES) * TILE_LANES;
        let mut pts = vec![0.0f32; k * columns];
        for d in 0..k {
            for i in 0..n {
                pts[blocked_point(k, i, d)] = ((d * 31 + i * 17) % 23) as f32 * 0.15 - 1.6;
            }
        }
        let x: Vec<f32> = (0..TILE_CELLS * k).map(|i| ((i * 13) % 19) as f32 * 0.12 - 1.0).collect();
        let outputs = [
            TileOutput { power: KernelPower::Whole(1), stored: 16 },
            TileOutput { power: KernelPower::Whole(4), stored: 32 },
            TileOutput { power: KernelPower::Scaled(0.3), stored: 48 },
        ];
        let weight_gp = [0usize, 1, 1, 2];
        let weights: Vec<f32> = (0..weight_gp.len() * columns)
            .map(|i| if i % columns < n { ((i * 7) % 11) as f32 * 0.2 - 1.0 } else { 0.0 })
            .collect();
        let stored: usize = outputs.iter().map(|o| o.stored).sum();
        let (mut kernels, mut sums) =
            (vec![0.0; TILE_CELLS * stored], vec![0.0; TILE_CELLS * weight_gp.len() * TILE_LANES]);
        let (mut kernels_base, mut sums_base) = (kernels.clone(), sums.clone());
        let spec = TileSpec { points_t: &pts, columns, outputs: &outputs, weights: &weights, weight_gp: &weight_gp };
        kernel_tile(&spec, &x, &mut kernels, &mut sums);
        kernel_tile_body(&spec, &x, &mut kernels_base, &mut sums_base);
        let mut versions = vec![(kernels, sums), (kernels_base, sums_base)];
        // Every version this machine can run, not only the one the dispatch picks.
        #[cfg(target_arch = "x86_64")]
        {
            let (mut k2, mut s2) = (versions[1].0.clone(), versions[1].1.clone());
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                unsafe { kernel_tile_avx2(&spec, &x, &mut k2, &mut s2) };
                versions.push((k2.clone(), s2.clone()));
            }
            if std::is_x86_feature_detected!("avx512f") {
                unsafe { kernel_tile_avx512(&spec, &x, &mut k2, &mut s2) };
                versions.push((k2, s2));
            }
        }
        let exact = |c: usize, g: usize, i: usize| -> f64 {
            let dist: f64 = (0..k).map(|d| (x[c * k + d] as f64 - pts[blocked_point(k, i, d)] as f64).powi(2)).sum();
            match outputs[g].power {
                KernelPower::Whole(p) => (-0.5 * dist).exp().powi(p as i32),
                KernelPower::Scaled(f) => (-0.5 * f as f64 * dist).exp(),
            }
        };
        for (got_k, got_s) in &versions {
            let mut offset = 0;
            for (g, o) in outputs.iter().enumerate() {
                for c in 0..TILE_CELLS {
                    for i in 0..o.stored.min(n) {
                        let got = got_k[offset + c * o.stored + i] as f64;
                        assert!((got - exact(c, g, i)).abs() < 2e-6, "GP {g} cell {c} column {i}: {got}");
                    }
                }
                offset += TILE_CELLS * o.stored;
            }
            for c in 0..TILE_CELLS {
                for (w, &g) in weight_gp.iter().enumerate() {
                    let expected: f64 = (0..n).map(|i| exact(c, g, i) * weights[w * columns + i] as f64).sum();
                    let lanes = &got_s[(c * weight_gp.len() + w) * TILE_LANES..];
                    let got = reduce_lanes(lanes) as f64;
                    assert!(
                        (got - expected).abs() < 1e-5 * expected.abs().max(1.0),
                        "sum {w} of cell {c}: {got} vs {expected}"
                    );
                }
            }
        }
    }
}
