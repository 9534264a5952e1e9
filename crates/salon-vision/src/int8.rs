//! The ViT's linear layers in int8 (`precision = "int8"`), on the CPU's VNNI dot products, or
//! AVX2's where it has no VNNI.
//!
//! - Weights are rounded once, at load, to signed 8 bits per output column (symmetric: the
//!   column's largest magnitude maps to 127).
//! - Activations are rounded per token (row) as each product starts, to unsigned 8 bits with a
//!   zero point (the row's range, zero included, maps to 0..=255), so the skewed GELU outputs
//!   that feed the second MLP layer keep all 256 levels.
//! - The products are `u8 × i8` sums in 32-bit integers, exact: VNNI's `vpdpbusd` (AVX-512 VNNI
//!   on 16 lanes, or AVX-VNNI on 8) multiplies four byte pairs and adds them to a lane. A sum of
//!   3,072 terms is below 3,072 · 255 · 127 < 2³¹, so it never overflows.
//! - Each output is then `(Σ q_x q_w − z_x Σ q_w) · (s_x s_w) + b` in float32.
//! - On a CPU with AVX2 but no VNNI a third kernel runs: `vpmaddubsw` + `vpmaddwd`, with the
//!   activations in 7 bits (0..=127), since its 16-bit pair sums would saturate on full bytes.
//!   Measured 1.6× our float32 there (docs/benchmarks.md); the result differs from VNNI's.
//!
//! Attention, softmax, GELU and LayerNorm stay float32 (`crate::vit`).
//!
//! Determinism: the integer sums are exact and the float epilogue is the same four operations
//! on every path, so the result is the same bit for bit whatever the thread count and whichever
//! of the two VNNI instruction sets runs it; the AVX2 kernel's 7-bit activations give other
//! results, as repeatable (the tests check all three kernels against the scalar definition).

#![allow(unsafe_code)] // the VNNI intrinsics and raw row pointers, behind the shape checks of `apply`

use rayon::prelude::*;
use salon_core::simd::{isa, Isa};
use std::sync::OnceLock;

/// Output columns per packed block: three 16-lane vectors (AVX-512) or six 8-lane ones (AVX-VNNI, AVX2).
const BLOCK_COLUMNS: usize = 48;
/// Input values per VNNI lane step: each 32-bit lane sums four byte products.
const GROUP: usize = 4;
/// Rows per task (their bytes stay in the core's L2 cache while every column block passes).
const ROWS_PER_TASK: usize = 32;
/// Rows of one register tile: 8 on AVX-512 (24 accumulators of 32 registers), 4 on AVX-VNNI
/// and AVX2 (8 of 16). Task rows are padded to a multiple of 8.
const TILE_ROWS: usize = 8;
/// Adding 1.5 · 2²³ to a float in [0, 2²²) rounds it to the nearest integer (ties to even),
/// which its low mantissa bits then hold.
const ROUNDING: f32 = 12_582_912.0;

/// The instructions an int8 product runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Int8Isa {
    /// AVX-512 VNNI (with AVX-512 F and BW): 16 lanes.
    Avx512Vnni,
    /// AVX-VNNI (the VEX form, on CPUs with or without AVX-512): 8 lanes.
    AvxVnni,
    /// AVX2 without VNNI: `vpmaddubsw` then `vpmaddwd`, 8 lanes. Its 16-bit pair sums would
    /// saturate on full bytes, so activations keep 7 bits (0..=127).
    Avx2,
}

impl Int8Isa {
    pub fn name(self) -> &'static str {
        match self {
            Int8Isa::Avx512Vnni => "avx512_vnni",
            Int8Isa::AvxVnni => "avx_vnni",
            Int8Isa::Avx2 => "avx2",
        }
    }
    /// The largest activation byte: 255 with VNNI, 127 without (see [`Int8Isa::Avx2`]).
    fn top(self) -> i32 {
        match self {
            Int8Isa::Avx2 => 127,
            _ => 255,
        }
    }
}

/// The instructions this machine offers for int8 products: AVX-512 VNNI, else AVX-VNNI, else
/// AVX2 alone; none without AVX2. `SALON_SIMD` narrows the choice as it does for the float
/// loops (`avx2`: no AVX-512 VNNI; `baseline`: none), and `SALON_INT8=avx_vnni` or `avx2` picks
/// that kernel where the CPU has it (to measure the kernels on one machine).
pub fn int8_isa() -> Option<Int8Isa> {
    static FOUND: OnceLock<Option<Int8Isa>> = OnceLock::new();
    *FOUND.get_or_init(|| {
        let asked = std::env::var("SALON_INT8").ok();
        match (isa(), asked.as_deref()) {
            (Isa::Baseline, _) => None,
            (_, Some("avx2")) if has(Int8Isa::Avx2) => Some(Int8Isa::Avx2),
            (_, Some("avx_vnni")) if has(Int8Isa::AvxVnni) => Some(Int8Isa::AvxVnni),
            (Isa::Avx512, _) if has(Int8Isa::Avx512Vnni) => Some(Int8Isa::Avx512Vnni),
            _ if has(Int8Isa::AvxVnni) => Some(Int8Isa::AvxVnni),
            _ if has(Int8Isa::Avx2) => Some(Int8Isa::Avx2),
            _ => None,
        }
    })
}

/// Whether this CPU has the instructions of `isa` (whatever `SALON_SIMD` says).
pub fn has(isa: Int8Isa) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match isa {
            Int8Isa::Avx512Vnni => {
                std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512vnni")
            }
            Int8Isa::AvxVnni => std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("avxvnni"),
            Int8Isa::Avx2 => std::is_x86_feature_detected!("avx2"),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        false
    }
}

/// A dense layer `y = x · w + b` with `w` in int8 (see the module's notes).
pub struct Int8Dense {
    /// The rounded weights, `[column block][input group][48 columns][4 inputs]`, zero-padded.
    packed: Vec<i8>,
    /// Per output column (padded to whole blocks with zeros): the weights' scale, the sum of the
    /// column's rounded weights (what the activations' zero point adds), the bias.
    scale: Vec<f32>,
    column_sum: Vec<i32>,
    bias: Vec<f32>,
    pub inp: usize,
    pub out: usize,
    /// Input groups of four: `inp` rounded up, divided by 4.
    groups: usize,
    isa: Int8Isa,
}

/// Rows of activations rounded to bytes: `rows × stride` bytes (`stride = 4 · groups`, the tail
/// zero), each row with its scale and zero point.
#[derive(Default)]
struct ByteRows {
    bytes: Vec<u8>,
    scale: Vec<f32>,
    zero: Vec<i32>,
}

/// Signed 8-bit rounding of one column: the scale, and `round(w / scale)` in −127..=127.
fn round_column(column: &[f32]) -> (f32, Vec<i8>) {
    let largest = column.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let scale = if largest > 0.0 { largest / 127.0 } else { 1.0 };
    (scale, column.iter().map(|v| (v / scale).round().clamp(-127.0, 127.0) as i8).collect())
}

/// Unsigned 8-bit rounding of one row into `out` (its first `x.len()` bytes): the scale and the
/// zero point. Plain loops the compiler vectorises (fixed lanes for the range).
#[inline(always)]
fn round_row_body(x: &[f32], out: &mut [u8], top: i32) -> (f32, i32) {
    const LANES: usize = 16;
    let (mut lo, mut hi) = ([0.0f32; LANES], [0.0f32; LANES]);
    let chunks = x.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            lo[i] = lo[i].min(c[i]);
            hi[i] = hi[i].max(c[i]);
        }
    }
    let lo = rest.iter().fold(lo.iter().fold(0.0f32, |m, &v| m.min(v)), |m, &v| m.min(v));
    let hi = rest.iter().fold(hi.iter().fold(0.0f32, |m, &v| m.max(v)), |m, &v| m.max(v));
    let (scale, inv, zero) = scale_and_zero(lo, hi, top);
    round_tail(x, out, inv, zero, top);
    (scale, zero)
}

/// The range of a row and its scale and zero point, from the range (shared by every path).
/// (`max` then `min` rather than `clamp` here and in [`round_tail`]: a NaN becomes 0, as the
/// vector `max` makes it.)
#[inline(always)]
#[allow(clippy::manual_clamp)]
fn scale_and_zero(lo: f32, hi: f32, top: i32) -> (f32, f32, i32) {
    let scale = if hi > lo { (hi - lo) / top as f32 } else { 1.0 };
    let inv = 1.0 / scale;
    let zero = ((-lo * inv).max(0.0).min(top as f32) + ROUNDING).to_bits() & 0xff;
    (scale, inv, zero as i32)
}

/// [`round_row_body`] with AVX-512 intrinsics: the same bytes (the conversion rounds to
/// nearest, ties to even, as the body's addition of [`ROUNDING`] does).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn round_row_avx512(x: &[f32], out: &mut [u8], top: i32) -> (f32, i32) {
    use std::arch::x86_64::*;
    let n = x.len() / 16 * 16;
    let p = x.as_ptr();
    // SAFETY (every load and store below): offsets stay below `n` ≤ `x.len()` ≤ `out.len()`.
    let (mut lo, mut hi) = (_mm512_setzero_ps(), _mm512_setzero_ps());
    for i in (0..n).step_by(16) {
        let v = _mm512_loadu_ps(p.add(i));
        lo = _mm512_min_ps(lo, v);
        hi = _mm512_max_ps(hi, v);
    }
    let lo = x[n..].iter().fold(_mm512_reduce_min_ps(lo), |m, &v| m.min(v));
    let hi = x[n..].iter().fold(_mm512_reduce_max_ps(hi), |m, &v| m.max(v));
    let (scale, inv, zero) = scale_and_zero(lo, hi, top);
    let (vinv, vzero, vtop) = (_mm512_set1_ps(inv), _mm512_set1_ps(zero as f32), _mm512_set1_ps(top as f32));
    for i in (0..n).step_by(16) {
        let t = _mm512_add_ps(_mm512_mul_ps(_mm512_loadu_ps(p.add(i)), vinv), vzero);
        let t = _mm512_min_ps(_mm512_max_ps(t, _mm512_setzero_ps()), vtop);
        _mm_storeu_si128(out.as_mut_ptr().add(i) as *mut __m128i, _mm512_cvtepi32_epi8(_mm512_cvtps_epi32(t)));
    }
    round_tail(&x[n..], &mut out[n..x.len()], inv, zero, top);
    (scale, zero)
}

/// The bytes of the values past the last whole vector.
#[inline(always)]
#[allow(clippy::manual_clamp)]
fn round_tail(x: &[f32], out: &mut [u8], inv: f32, zero: i32, top: i32) {
    let (zf, tf) = (zero as f32, top as f32);
    for (o, &v) in out.iter_mut().zip(x) {
        let t = (v * inv + zf).max(0.0).min(tf);
        *o = ((t + ROUNDING).to_bits() & 0xff) as u8;
    }
}

fn round_row(x: &[f32], out: &mut [u8], top: i32) -> (f32, i32) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn avx2(x: &[f32], out: &mut [u8], top: i32) -> (f32, i32) {
        round_row_body(x, out, top)
    }
    // Safe: each variant runs only where its instructions were found (the bytes are the same
    // on every path). `SALON_SIMD` narrows the choice, as for the float loops.
    #[cfg(target_arch = "x86_64")]
    match isa() {
        Isa::Avx512 if has(Int8Isa::Avx512Vnni) => return unsafe { round_row_avx512(x, out, top) },
        Isa::Avx512 | Isa::Avx2 => return unsafe { avx2(x, out, top) },
        _ => {}
    }
    round_row_body(x, out, top)
}

impl ByteRows {
    /// Rounds `rows` rows of `x` (each `inp` long), padding to a multiple of [`TILE_ROWS`] rows
    /// of zeros.
    fn fill(&mut self, x: &[f32], rows: usize, inp: usize, stride: usize, top: i32) {
        let padded = rows.div_ceil(TILE_ROWS) * TILE_ROWS;
        self.bytes.clear();
        self.bytes.resize(padded * stride, 0);
        self.scale.clear();
        self.zero.clear();
        for (xr, br) in x.chunks_exact(inp).take(rows).zip(self.bytes.chunks_exact_mut(stride)) {
            let (s, z) = round_row(xr, br, top);
            self.scale.push(s);
            self.zero.push(z);
        }
        self.scale.resize(padded, 0.0);
        self.zero.resize(padded, 0);
    }
}

impl Int8Dense {
    /// The layer `y = x · w + b` (`w` stored `(inp, out)` row-major, as `crate::vit::Dense`
    /// holds it) with its weights rounded, for the product on `isa`; none where this CPU lacks
    /// its instructions.
    pub fn new(w: &[f32], b: &[f32], inp: usize, out: usize, isa: Int8Isa) -> Option<Int8Dense> {
        assert!(w.len() == inp * out && b.len() == out, "int8 layer: weights do not fit {inp} × {out}");
        if !has(isa) {
            return None;
        }
        let groups = inp.div_ceil(GROUP);
        let blocks = out.div_ceil(BLOCK_COLUMNS);
        let padded_out = blocks * BLOCK_COLUMNS;
        let mut packed = vec![0i8; blocks * groups * BLOCK_COLUMNS * GROUP];
        let (mut scale, mut column_sum, mut bias) =
            (vec![0.0f32; padded_out], vec![0i32; padded_out], vec![0.0f32; padded_out]);
        let mut column = vec![0.0f32; inp];
        for n in 0..out {
            for (k, c) in column.iter_mut().enumerate() {
                *c = w[k * out + n];
            }
            let (s, q) = round_column(&column);
            scale[n] = s;
            column_sum[n] = q.iter().map(|&v| v as i32).sum();
            bias[n] = b[n];
            let (block, within) = (n / BLOCK_COLUMNS, n % BLOCK_COLUMNS);
            for (k, &v) in q.iter().enumerate() {
                packed[((block * groups + k / GROUP) * BLOCK_COLUMNS + within) * GROUP + k % GROUP] = v;
            }
        }
        Some(Int8Dense { packed, scale, column_sum, bias, inp, out, groups, isa })
    }

    /// The weight of input `k`, output `n`, as rounded (for the scalar definition in tests).
    #[cfg(test)]
    fn weight(&self, k: usize, n: usize) -> i8 {
        let (block, within) = (n / BLOCK_COLUMNS, n % BLOCK_COLUMNS);
        self.packed[((block * self.groups + k / GROUP) * BLOCK_COLUMNS + within) * GROUP + k % GROUP]
    }

    /// `y = x · w + b` for `rows` rows of `x` (each `inp` long) into `y` (each `out` long).
    pub fn apply(&self, x: &[f32], rows: usize, y: &mut [f32]) {
        assert!(x.len() >= rows * self.inp && y.len() >= rows * self.out, "int8 product: shapes do not fit");
        if rows == 0 || self.out == 0 {
            return;
        }
        let stride = self.groups * GROUP;
        y[..rows * self.out]
            .par_chunks_mut(ROWS_PER_TASK * self.out)
            .zip(x[..rows * self.inp].par_chunks(ROWS_PER_TASK * self.inp))
            .for_each_init(ByteRows::default, |bytes, (yc, xc)| {
                let task_rows = yc.len() / self.out;
                bytes.fill(xc, task_rows, self.inp, stride, self.isa.top());
                // SAFETY: `bytes` holds a multiple of TILE_ROWS rows of `stride` bytes covering
                // `task_rows`, `packed` every block's groups, and `yc` exactly `task_rows` rows;
                // `new` made this layer only where the CPU has `self.isa`'s instructions.
                #[cfg(target_arch = "x86_64")]
                unsafe {
                    match self.isa {
                        Int8Isa::Avx512Vnni => rows_avx512(self, bytes, task_rows, yc),
                        Int8Isa::AvxVnni => rows_avx_vnni(self, bytes, task_rows, yc),
                        Int8Isa::Avx2 => rows_avx2(self, bytes, task_rows, yc),
                    }
                }
            });
    }
}

/// Every column block of `rows` rounded rows, 8 rows × 48 columns at a time, into `y`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
unsafe fn rows_avx512(layer: &Int8Dense, bytes: &ByteRows, rows: usize, y: &mut [f32]) {
    use std::arch::x86_64::*;
    let stride = layer.groups * GROUP;
    let block_bytes = layer.groups * BLOCK_COLUMNS * GROUP;
    for block in 0..layer.out.div_ceil(BLOCK_COLUMNS) {
        let b = layer.packed.as_ptr().add(block * block_bytes);
        for r0 in (0..rows).step_by(TILE_ROWS) {
            let a = bytes.bytes.as_ptr().add(r0 * stride);
            let mut acc = [[_mm512_setzero_si512(); 3]; TILE_ROWS];
            for g in 0..layer.groups {
                let bg = b.add(g * BLOCK_COLUMNS * GROUP);
                let w = [
                    _mm512_loadu_si512(bg as *const _),
                    _mm512_loadu_si512(bg.add(64) as *const _),
                    _mm512_loadu_si512(bg.add(128) as *const _),
                ];
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_epi32((a.add(r * stride + g * GROUP) as *const i32).read_unaligned());
                    for (v, acc_rv) in acc_r.iter_mut().enumerate() {
                        *acc_rv = _mm512_dpbusd_epi32(*acc_rv, x, w[v]);
                    }
                }
            }
            for (r, acc_r) in acc.iter().enumerate().take(rows - r0) {
                let (sx, zx) = (_mm512_set1_ps(bytes.scale[r0 + r]), _mm512_set1_epi32(bytes.zero[r0 + r]));
                let out_row = y.as_mut_ptr().add((r0 + r) * layer.out);
                for (v, &sum) in acc_r.iter().enumerate() {
                    let col = block * BLOCK_COLUMNS + v * 16;
                    if col >= layer.out {
                        break;
                    }
                    let centred = _mm512_sub_epi32(
                        sum,
                        _mm512_mullo_epi32(zx, _mm512_loadu_si512(layer.column_sum.as_ptr().add(col) as *const _)),
                    );
                    let scale = _mm512_mul_ps(sx, _mm512_loadu_ps(layer.scale.as_ptr().add(col)));
                    let value = _mm512_add_ps(
                        _mm512_mul_ps(_mm512_cvtepi32_ps(centred), scale),
                        _mm512_loadu_ps(layer.bias.as_ptr().add(col)),
                    );
                    let valid = (layer.out - col).min(16);
                    _mm512_mask_storeu_ps(out_row.add(col), ((1u32 << valid) - 1) as u16, value);
                }
            }
        }
    }
}

/// [`rows_eight_lanes`] on AVX-VNNI.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avxvnni")]
unsafe fn rows_avx_vnni(layer: &Int8Dense, bytes: &ByteRows, rows: usize, y: &mut [f32]) {
    rows_eight_lanes::<true>(layer, bytes, rows, y)
}

/// [`rows_eight_lanes`] on AVX2 alone (7-bit activations).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rows_avx2(layer: &Int8Dense, bytes: &ByteRows, rows: usize, y: &mut [f32]) {
    rows_eight_lanes::<false>(layer, bytes, rows, y)
}

/// Every column block of `rows` rounded rows, 4 rows × 16 columns at a time, into `y`, with
/// AVX-VNNI's dot product (`VNNI`) or AVX2's two-step one (exact for 7-bit activations: a pair
/// sums to at most 2 · 127 · 127 < 2¹⁵).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn rows_eight_lanes<const VNNI: bool>(layer: &Int8Dense, bytes: &ByteRows, rows: usize, y: &mut [f32]) {
    use std::arch::x86_64::*;
    let ones = _mm256_set1_epi16(1);
    const ROWS: usize = 4;
    // Two vectors of columns: 8 accumulators, leaving registers for the operands and AVX2's
    // intermediate products. Three (12 accumulators) spilled: 1.4–1.5× slower with AVX-VNNI,
    // 1.3–1.6× with AVX2 alone, measured.
    const COLS: usize = 2;
    let stride = layer.groups * GROUP;
    let block_bytes = layer.groups * BLOCK_COLUMNS * GROUP;
    for block in 0..layer.out.div_ceil(BLOCK_COLUMNS) {
        for part in 0..BLOCK_COLUMNS / (8 * COLS) {
            let b = layer.packed.as_ptr().add(block * block_bytes + part * 8 * COLS * GROUP);
            for r0 in (0..rows).step_by(ROWS) {
                let a = bytes.bytes.as_ptr().add(r0 * stride);
                let mut acc = [[_mm256_setzero_si256(); COLS]; ROWS];
                for g in 0..layer.groups {
                    let bg = b.add(g * BLOCK_COLUMNS * GROUP);
                    let mut w = [_mm256_setzero_si256(); COLS];
                    for (v, wv) in w.iter_mut().enumerate() {
                        *wv = _mm256_loadu_si256(bg.add(32 * v) as *const _);
                    }
                    for (r, acc_r) in acc.iter_mut().enumerate() {
                        let x = _mm256_set1_epi32((a.add(r * stride + g * GROUP) as *const i32).read_unaligned());
                        for (v, acc_rv) in acc_r.iter_mut().enumerate() {
                            *acc_rv = if VNNI {
                                _mm256_dpbusd_avx_epi32(*acc_rv, x, w[v])
                            } else {
                                _mm256_add_epi32(*acc_rv, _mm256_madd_epi16(_mm256_maddubs_epi16(x, w[v]), ones))
                            };
                        }
                    }
                }
                for (r, acc_r) in acc.iter().enumerate().take(rows.saturating_sub(r0)) {
                    let (sx, zx) = (_mm256_set1_ps(bytes.scale[r0 + r]), _mm256_set1_epi32(bytes.zero[r0 + r]));
                    let out_row = y.as_mut_ptr().add((r0 + r) * layer.out);
                    for (v, &sum) in acc_r.iter().enumerate() {
                        let col = block * BLOCK_COLUMNS + part * 8 * COLS + v * 8;
                        if col >= layer.out {
                            break;
                        }
                        let centred = _mm256_sub_epi32(
                            sum,
                            _mm256_mullo_epi32(zx, _mm256_loadu_si256(layer.column_sum.as_ptr().add(col) as *const _)),
                        );
                        let scale = _mm256_mul_ps(sx, _mm256_loadu_ps(layer.scale.as_ptr().add(col)));
                        let value = _mm256_add_ps(
                            _mm256_mul_ps(_mm256_cvtepi32_ps(centred), scale),
                            _mm256_loadu_ps(layer.bias.as_ptr().add(col)),
                        );
                        let valid = (layer.out - col).min(8);
                        if valid == 8 {
                            _mm256_storeu_ps(out_row.add(col), value);
                        } else {
                            let mut lanes = [0.0f32; 8];
                            _mm256_storeu_ps(lanes.as_mut_ptr(), value);
                            std::ptr::copy_nonoverlapping(lanes.as_ptr(), out_row.add(col), valid);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product by its definition, in scalar code, from the rounded weights and bytes.
    fn definition(layer: &Int8Dense, x: &[f32], rows: usize) -> Vec<f32> {
        let stride = layer.groups * GROUP;
        let mut bytes = ByteRows::default();
        bytes.fill(x, rows, layer.inp, stride, layer.isa.top());
        let mut y = vec![0.0f32; rows * layer.out];
        for r in 0..rows {
            for n in 0..layer.out {
                let sum: i32 =
                    (0..layer.inp).map(|k| bytes.bytes[r * stride + k] as i32 * layer.weight(k, n) as i32).sum();
                let centred = sum - bytes.zero[r] * layer.column_sum[n];
                y[r * layer.out + n] = centred as f32 * (bytes.scale[r] * layer.scale[n]) + layer.bias[n];
            }
        }
        y
    }

    /// Random weights `(inp, out)` and biases.
    fn layer(inp: usize, out: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let w = (0..inp * out).map(|_| next()).collect();
        let b = (0..out).map(|_| next()).collect();
        (w, b)
    }

    fn inputs(rows: usize, inp: usize) -> Vec<f32> {
        // Skewed like GELU outputs in some rows, centred in others.
        (0..rows * inp)
            .map(|i| ((i * 37 % 101) as f32 / 101.0 - if (i / inp).is_multiple_of(2) { 0.1 } else { 0.5 }) * 3.0)
            .collect()
    }

    #[test]
    fn bytes_round_to_the_nearest_level_with_zero_exact() {
        let x = [-1.0f32, -0.5, 0.0, 0.25, 3.0, 1e-3];
        let mut out = [0u8; 6];
        let (s, z) = round_row_body(&x, &mut out, 255);
        assert!((s - 4.0 / 255.0).abs() < 1e-7);
        assert_eq!(z, 64); // round(1 / (4/255)) = round(63.75)
        for (&v, &q) in x.iter().zip(&out) {
            let want = ((v / s) as f64 + z as f64).round().clamp(0.0, 255.0) as u8;
            assert_eq!(q, want, "{v}");
            assert!(((q as f32 - z as f32) * s - v).abs() <= s / 2.0 + 1e-6, "{v} → {q}");
        }
        // A row of zeros: scale 1, zero point 0, all bytes 0.
        let (s, z) = round_row_body(&[0.0; 5], &mut out[..5], 255);
        assert_eq!((s, z, &out[..5]), (1.0, 0, &[0u8; 5][..]));
    }

    #[test]
    fn the_dispatched_rounding_gives_the_definitions_bytes() {
        for len in [1, 15, 16, 17, 100, 384, 3072] {
            let x: Vec<f32> = (0..len).map(|i| ((i * 7919 % 1009) as f32 / 1009.0 - 0.3) * 4.0 + 0.5).collect();
            for top in [255, 127] {
                let (mut got, mut want) = (vec![0u8; len], vec![0u8; len]);
                let (g, w) = (round_row(&x, &mut got, top), round_row_body(&x, &mut want, top));
                assert_eq!(g, w, "scale and zero, {len} values up to {top}");
                assert_eq!(got, want, "{len} values up to {top}");
                assert!(got.iter().all(|&b| b as i32 <= top));
            }
        }
    }

    #[test]
    fn each_vnni_kernel_gives_the_definition_bit_for_bit() {
        let mut ran = vec![];
        for isa in [Int8Isa::Avx512Vnni, Int8Isa::AvxVnni, Int8Isa::Avx2] {
            if !has(isa) {
                eprintln!("skipped: this CPU has no {} (run-time detection)", isa.name());
                continue;
            }
            // Shapes with tails everywhere: rows not a multiple of 8 or 32, columns not of 48
            // or 16, inputs not of 4.
            for (rows, inp, out) in [(37, 19, 23), (70, 64, 96), (5, 384, 50), (33, 130, 145)] {
                let (w, b) = layer(inp, out, (rows * inp + out) as u64);
                let q = Int8Dense::new(&w, &b, inp, out, isa).expect("detected above");
                let x = inputs(rows, inp);
                let want = definition(&q, &x, rows);
                let mut y = vec![f32::NAN; rows * out];
                q.apply(&x, rows, &mut y);
                assert_eq!(
                    y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "{} at {rows} × {inp} → {out}",
                    isa.name()
                );
                // And close to the float product (a few per cent of the output's spread).
                let exact: Vec<f32> = (0..rows * out)
                    .map(|i| {
                        let (r, n) = (i / out, i % out);
                        b[n] + (0..inp).map(|k| x[r * inp + k] * w[k * out + n]).sum::<f32>()
                    })
                    .collect();
                let spread = exact.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let worst = y.iter().zip(&exact).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(worst < 0.03 * spread, "{}: off by {worst} of {spread}", isa.name());
            }
            ran.push(isa.name());
        }
        eprintln!("int8 kernels checked: {ran:?}");
    }
}
