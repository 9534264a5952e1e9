//! The CPU forward pass of DINOv2's transformer, in plain Rust on the `gemm` crate.
//!
//! Why not candle: measured side by side, candle's graph spent most of its time outside the
//! matrix products (layout copies for every head split and transpose, scalar `exp` and `erf`,
//! a full T × T score matrix per head). Here:
//! - every product is one `gemm` call on strided views, so the heads are read in place from the
//!   fused q-k-v rows and written in place into the attention output (no copies);
//! - weights are stored transposed once at load, `(in, out)`, and biases are written into the
//!   destination before the product accumulates onto them;
//! - attention runs in blocks of query rows, one (head, block) per task, so a block's scores
//!   stay in the core's L2 cache (`attention_query_block`);
//! - softmax, GELU, LayerNorm and the layer-scaled residual are single passes over rows,
//!   vectorised for AVX-512 or AVX2 + FMA where the machine has them (picked at run time, the
//!   same bits every way), the residual fused with the next LayerNorm;
//! - with `precision = "int8"` the linear layers are [`crate::int8`]'s.
//!
//! Determinism: each output value is computed by the same operations in the same order whatever
//! the thread count (the products split rows and columns, never the sum; the row passes sum in
//! fixed lanes), so the same input gives the same features bit for bit on a machine.

#![allow(unsafe_code)] // the `gemm` crate's raw-pointer interface, behind the bounds checks of `product`

use crate::int8::Int8Dense;
use rayon::prelude::*;
use salon_core::simd::{exp_neg_half, isa, Isa};

/// A dense layer: `y = x · w + b` with `w` stored `(inp, out)` row-major.
pub struct Dense {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub inp: usize,
    pub out: usize,
}

/// A block's linear layer, in float32 or with int8 weights and activations.
pub enum Layer {
    Float(Dense),
    Int8(Int8Dense),
}

impl Layer {
    pub fn out(&self) -> usize {
        match self {
            Layer::Float(d) => d.out,
            Layer::Int8(q) => q.out,
        }
    }
    /// `y = x · w + b` for `rows` rows (`threads` for the float product; the int8 one splits
    /// rows over the pool).
    pub fn apply(&self, x: &[f32], rows: usize, y: &mut [f32], threads: usize) {
        match self {
            Layer::Float(d) => d.apply(x, rows, y, threads),
            Layer::Int8(q) => q.apply(x, rows, y),
        }
    }
}

/// One transformer block's parameters (pre-norm, layer scale, GELU MLP).
pub struct VitBlock {
    pub norm1: (Vec<f32>, Vec<f32>),
    /// q, k and v side by side: `(dim, 3 · dim)`.
    pub qkv: Layer,
    pub proj: Layer,
    pub ls1: Vec<f32>,
    pub norm2: (Vec<f32>, Vec<f32>),
    pub fc1: Layer,
    pub fc2: Layer,
    pub ls2: Vec<f32>,
}

/// The transformer's settings that are not weights.
#[derive(Debug, Clone, Copy)]
pub struct VitSettings {
    pub dim: usize,
    pub heads: usize,
    pub layer_norm_eps: f32,
    /// Query rows per attention task (their scores, rows × tokens, should fit the L2 cache).
    pub attention_query_block: usize,
}

/// A row-major matrix view into a slice: element `(r, c)` at `offset + r · row_stride + c · col_stride`.
#[derive(Clone, Copy)]
struct View {
    offset: usize,
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl View {
    fn dense(rows: usize, cols: usize) -> View {
        View { offset: 0, rows, cols, row_stride: cols, col_stride: 1 }
    }
    /// The largest index the view touches, plus one (0 when empty).
    fn extent(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            return 0;
        }
        self.offset + (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride + 1
    }
    fn transposed(self) -> View {
        View { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride, ..self }
    }
}

/// `dst (+)= a · b` on views, split over `threads` (1: this thread only). With `accumulate`, the
/// product is added to what `dst` holds (a bias written there first).
#[allow(clippy::too_many_arguments)] // three (slice, view) pairs and how to run
fn product(dst: &mut [f32], d: View, a: &[f32], av: View, b: &[f32], bv: View, accumulate: bool, threads: usize) {
    assert!(av.cols == bv.rows && d.rows == av.rows && d.cols == bv.cols, "product shapes do not agree");
    assert!(d.extent() <= dst.len() && av.extent() <= a.len() && bv.extent() <= b.len(), "product view out of bounds");
    if d.rows == 0 || d.cols == 0 {
        return;
    }
    let parallelism = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: the three views lie inside their slices (checked above), and `dst` is borrowed
    // mutably, so it overlaps neither input.
    unsafe {
        gemm::gemm(
            d.rows,
            d.cols,
            av.cols,
            dst.as_mut_ptr().add(d.offset),
            d.col_stride as isize,
            d.row_stride as isize,
            accumulate,
            a.as_ptr().add(av.offset),
            av.col_stride as isize,
            av.row_stride as isize,
            b.as_ptr().add(bv.offset),
            bv.col_stride as isize,
            bv.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

impl Dense {
    /// `y = x · w + b` for `rows` rows.
    pub fn apply(&self, x: &[f32], rows: usize, y: &mut [f32], threads: usize) {
        for r in y[..rows * self.out].chunks_exact_mut(self.out) {
            r.copy_from_slice(&self.b);
        }
        product(
            y,
            View::dense(rows, self.out),
            x,
            View::dense(rows, self.inp),
            &self.w,
            View::dense(self.inp, self.out),
            true,
            threads,
        );
    }
}

/// Declares `fn $name` running `$body` compiled for AVX-512 or AVX2 + FMA where the machine
/// has them, and for the baseline target otherwise (the same operations in the same order
/// every way, so the same bits).
macro_rules! vectorised {
    ($name:ident => $body:ident ($($arg:ident : $ty:ty),*)) => {
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            unsafe fn widest($($arg: $ty),*) {
                $body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn wide($($arg: $ty),*) {
                $body($($arg),*)
            }
            // SAFETY: `isa()` found the instructions on this machine.
            #[cfg(target_arch = "x86_64")]
            match isa() {
                Isa::Avx512 => return unsafe { widest($($arg),*) },
                Isa::Avx2 => return unsafe { wide($($arg),*) },
                Isa::Baseline => {}
            }
            $body($($arg),*)
        }
    };
}

const LANES: usize = 8;

/// Sum in eight fixed lanes (so that it vectorises and its order never changes).
#[inline(always)]
fn lane_sum(xs: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            acc[i] += f(c[i]);
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for &v in rest {
        s += f(v);
    }
    s
}

#[inline(always)]
fn layer_norm_row_body(x: &[f32], y: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
    let n = x.len() as f32;
    let mean = lane_sum(x, |v| v) / n;
    let var = lane_sum(x, |v| (v - mean) * (v - mean)) / n;
    let inv = 1.0 / (var + eps).sqrt();
    for (((o, &v), &wi), &bi) in y.iter_mut().zip(x).zip(w).zip(b) {
        *o = (v - mean) * inv * wi + bi;
    }
}
vectorised!(layer_norm_row => layer_norm_row_body(x: &[f32], y: &mut [f32], w: &[f32], b: &[f32], eps: f32));

/// `x += scale ∘ delta`, then `y = LayerNorm(x)` (when a norm is given), one row.
#[inline(always)]
fn residual_row_body(x: &mut [f32], delta: &[f32], scale: &[f32], y: &mut [f32], norm: Option<(&[f32], &[f32], f32)>) {
    for ((v, &d), &s) in x.iter_mut().zip(delta).zip(scale) {
        *v += s * d;
    }
    if let Some((w, b, eps)) = norm {
        layer_norm_row_body(x, y, w, b, eps);
    }
}
vectorised!(residual_row => residual_row_body(x: &mut [f32], delta: &[f32], scale: &[f32], y: &mut [f32], norm: Option<(&[f32], &[f32], f32)>));

/// `erf(x)`, Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7), branch-free.
#[inline(always)]
fn erf(x: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_7, -1.453_152_1, 1.061_405_4];
    let a = x.abs();
    let t = 1.0 / (1.0 + P * a);
    let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
    let e = 1.0 - poly * exp_neg_half(2.0 * a * a);
    e.copysign(x)
}

/// GELU with the exact erf form (the one DINOv2 trains with), in place.
#[inline(always)]
fn gelu_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = 0.5 * *v * (1.0 + erf(*v * std::f32::consts::FRAC_1_SQRT_2));
    }
}
vectorised!(gelu => gelu_body(x: &mut [f32]));

/// Softmax of `scale · row`, in place: the scalar definition (the baseline's, and the AVX2
/// version's tail).
#[inline(always)]
fn softmax_row_body(row: &mut [f32], scale: f32) {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let chunks = row.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            acc[i] = acc[i].max(c[i]);
        }
    }
    let max = rest.iter().fold(acc.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)), |m, &v| m.max(v));
    // exp(scale · (v − max)) = exp(−s / 2) with s = 2 · scale · (max − v) ≥ 0.
    let k = 2.0 * scale;
    for v in row.iter_mut() {
        *v = exp_neg_half(k * (max - *v));
    }
    let inv = 1.0 / lane_sum(row, |v| v);
    for v in row.iter_mut() {
        *v *= inv;
    }
}

/// Adding and subtracting 1.5 · 2²³ rounds a float to an integer (the intrinsic softmaxes' `2^r`).
#[cfg(target_arch = "x86_64")]
const EXP_ROUND: f32 = 12_582_912.0;
/// The degree-6 Taylor coefficients of `exp(f)`, highest first, as `exp_neg_half` evaluates them.
#[cfg(target_arch = "x86_64")]
const EXP_COEFFICIENTS: [f32; 7] = [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0];

/// The softmax with AVX2 intrinsics: the same operations as [`softmax_row_body`] lane for lane
/// (so the same bits), with the exponentials summed as they are made (the compiler would not
/// vectorise that loop: three times slower).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn softmax_row_avx2(row: &mut [f32], scale: f32) {
    use std::arch::x86_64::*;
    let n = row.len() / LANES * LANES;
    let p = row.as_mut_ptr();
    // SAFETY (every load and store below): offsets stay below `n` ≤ `row.len()`.
    let mut vmax = _mm256_set1_ps(f32::NEG_INFINITY);
    for i in (0..n).step_by(LANES) {
        vmax = _mm256_max_ps(vmax, _mm256_loadu_ps(p.add(i)));
    }
    let mut lanes = [0.0f32; LANES];
    _mm256_storeu_ps(lanes.as_mut_ptr(), vmax);
    let max = row[n..].iter().fold(lanes.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)), |m, &v| m.max(v));
    let k = 2.0 * scale;
    let (vk, vm) = (_mm256_set1_ps(k), _mm256_set1_ps(max));
    let (c, floor, round) =
        (_mm256_set1_ps(-0.5 * std::f32::consts::LOG2_E), _mm256_set1_ps(-126.0), _mm256_set1_ps(EXP_ROUND));
    let ln2 = _mm256_set1_ps(std::f32::consts::LN_2);
    let coef = EXP_COEFFICIENTS.map(|v| _mm256_set1_ps(v));
    let bias = _mm256_set1_epi32(127 - EXP_ROUND.to_bits() as i32);
    let mut sum = _mm256_setzero_ps();
    for i in (0..n).step_by(LANES) {
        let v = _mm256_loadu_ps(p.add(i));
        let s = _mm256_mul_ps(vk, _mm256_sub_ps(vm, v));
        let t = _mm256_max_ps(_mm256_mul_ps(c, s), floor);
        let big = _mm256_add_ps(t, round);
        let r = _mm256_sub_ps(big, round);
        let f = _mm256_mul_ps(_mm256_sub_ps(t, r), ln2);
        let mut poly = coef[0];
        for &a in &coef[1..] {
            poly = _mm256_add_ps(a, _mm256_mul_ps(f, poly));
        }
        let two_r = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(_mm256_castps_si256(big), bias), 23));
        let e = _mm256_mul_ps(poly, two_r);
        _mm256_storeu_ps(p.add(i), e);
        sum = _mm256_add_ps(sum, e);
    }
    let mut acc = [0.0f32; LANES];
    _mm256_storeu_ps(acc.as_mut_ptr(), sum);
    let mut total = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for v in &mut row[n..] {
        *v = exp_neg_half(k * (max - *v));
        total += *v;
    }
    let inv = 1.0 / total;
    let vinv = _mm256_set1_ps(inv);
    for i in (0..n).step_by(LANES) {
        _mm256_storeu_ps(p.add(i), _mm256_mul_ps(_mm256_loadu_ps(p.add(i)), vinv));
    }
    for v in &mut row[n..] {
        *v *= inv;
    }
}

/// The softmax with AVX-512 intrinsics, 16 exponentials at a time: the same bits as
/// [`softmax_row_body`] (each 16 are added to the eight running sums as two halves in order, as
/// the eight-lane loops add them).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn softmax_row_avx512(row: &mut [f32], scale: f32) {
    use std::arch::x86_64::*;
    let wide = row.len() / 16 * 16;
    let n = row.len() / LANES * LANES;
    let p = row.as_mut_ptr();
    // SAFETY (every load and store below): offsets stay below `n` ≤ `row.len()`.
    let mut vmax = _mm512_set1_ps(f32::NEG_INFINITY);
    for i in (0..wide).step_by(16) {
        vmax = _mm512_max_ps(vmax, _mm512_loadu_ps(p.add(i)));
    }
    let mut max = _mm512_reduce_max_ps(vmax);
    for &v in &row[wide..] {
        max = max.max(v);
    }
    let k = 2.0 * scale;
    let (vk, vm) = (_mm512_set1_ps(k), _mm512_set1_ps(max));
    let (c, floor, round) =
        (_mm512_set1_ps(-0.5 * std::f32::consts::LOG2_E), _mm512_set1_ps(-126.0), _mm512_set1_ps(EXP_ROUND));
    let ln2 = _mm512_set1_ps(std::f32::consts::LN_2);
    let coef = EXP_COEFFICIENTS.map(|v| _mm512_set1_ps(v));
    let bias = _mm512_set1_epi32(127 - EXP_ROUND.to_bits() as i32);
    let exp = |v: __m512| {
        let s = _mm512_mul_ps(vk, _mm512_sub_ps(vm, v));
        let t = _mm512_max_ps(_mm512_mul_ps(c, s), floor);
        let big = _mm512_add_ps(t, round);
        let r = _mm512_sub_ps(big, round);
        let f = _mm512_mul_ps(_mm512_sub_ps(t, r), ln2);
        let mut poly = coef[0];
        for &a in &coef[1..] {
            poly = _mm512_add_ps(a, _mm512_mul_ps(f, poly));
        }
        let two_r = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(_mm512_castps_si512(big), bias), 23));
        _mm512_mul_ps(poly, two_r)
    };
    let mut sum = _mm256_setzero_ps();
    for i in (0..wide).step_by(16) {
        let e = exp(_mm512_loadu_ps(p.add(i)));
        _mm512_storeu_ps(p.add(i), e);
        sum = _mm256_add_ps(sum, _mm512_castps512_ps256(e));
        sum = _mm256_add_ps(sum, _mm512_extractf32x8_ps::<1>(e));
    }
    if n > wide {
        // One chunk of eight: in the low half of a vector, the high half masked off.
        let e = exp(_mm512_maskz_loadu_ps(0x00ff, p.add(wide)));
        _mm512_mask_storeu_ps(p.add(wide), 0x00ff, e);
        sum = _mm256_add_ps(sum, _mm512_castps512_ps256(e));
    }
    let mut acc = [0.0f32; LANES];
    _mm256_storeu_ps(acc.as_mut_ptr(), sum);
    let mut total = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for v in &mut row[n..] {
        *v = exp_neg_half(k * (max - *v));
        total += *v;
    }
    let inv = 1.0 / total;
    let vinv = _mm512_set1_ps(inv);
    for i in (0..wide).step_by(16) {
        _mm512_storeu_ps(p.add(i), _mm512_mul_ps(_mm512_loadu_ps(p.add(i)), vinv));
    }
    for v in &mut row[wide..] {
        *v *= inv;
    }
}

fn softmax_row(row: &mut [f32], scale: f32) {
    #[cfg(target_arch = "x86_64")]
    match isa() {
        // SAFETY: `isa()` found AVX-512 F (AVX2 and FMA) on this machine.
        Isa::Avx512 => return unsafe { softmax_row_avx512(row, scale) },
        Isa::Avx2 => return unsafe { softmax_row_avx2(row, scale) },
        Isa::Baseline => {}
    }
    softmax_row_body(row, scale)
}

/// Rows per task in the row passes (enough work to be worth a task).
const ROWS_PER_TASK: usize = 16;

/// Scratch buffers of one forward pass, sized for `tokens`.
pub struct Scratch {
    tokens: usize,
    normed: Vec<f32>,
    qkv: Vec<f32>,
    attended: Vec<f32>,
    delta: Vec<f32>,
    hidden: Vec<f32>,
}

impl Scratch {
    pub fn tokens(&self) -> usize {
        self.tokens
    }
    /// The value columns of the last block's fused q-k-v rows: `tokens × dim`.
    pub fn values(&self, dim: usize) -> Vec<f32> {
        self.qkv[..self.tokens * 3 * dim].chunks_exact(3 * dim).flat_map(|r| r[2 * dim..].iter().copied()).collect()
    }
    pub fn new(tokens: usize, dim: usize, hidden: usize) -> Scratch {
        Scratch {
            tokens,
            normed: vec![0.0; tokens * dim],
            qkv: vec![0.0; tokens * 3 * dim],
            attended: vec![0.0; tokens * dim],
            delta: vec![0.0; tokens * dim],
            hidden: vec![0.0; tokens * hidden],
        }
    }
}

/// LayerNorm of every row of `x` into `y`.
pub fn layer_norm(x: &[f32], y: &mut [f32], dim: usize, w: &[f32], b: &[f32], eps: f32) {
    y.par_chunks_mut(dim * ROWS_PER_TASK).zip(x.par_chunks(dim * ROWS_PER_TASK)).for_each(|(yc, xc)| {
        for (yr, xr) in yc.chunks_exact_mut(dim).zip(xc.chunks_exact(dim)) {
            layer_norm_row(xr, yr, w, b, eps);
        }
    });
}

/// `x += scale ∘ delta` over rows, and `y = LayerNorm(x)` when a norm is given.
fn residual(
    x: &mut [f32],
    delta: &[f32],
    scale: &[f32],
    y: &mut [f32],
    dim: usize,
    norm: Option<(&[f32], &[f32], f32)>,
) {
    let chunk = dim * ROWS_PER_TASK;
    x.par_chunks_mut(chunk).zip(delta.par_chunks(chunk)).zip(y.par_chunks_mut(chunk)).for_each(|((xc, dc), yc)| {
        for ((xr, dr), yr) in xc.chunks_exact_mut(dim).zip(dc.chunks_exact(dim)).zip(yc.chunks_exact_mut(dim)) {
            residual_row(xr, dr, scale, yr, norm);
        }
    });
}

impl VitSettings {
    fn threads(&self) -> usize {
        rayon::current_num_threads()
    }

    /// Multi-head self-attention of the fused `qkv` rows (`tokens × 3 · dim`) into `out`
    /// (`tokens × dim`), one task per (head, block of query rows).
    fn attention(&self, qkv: &[f32], tokens: usize, out: &mut [f32]) {
        let (dim, heads) = (self.dim, self.heads);
        let hd = dim / heads;
        let block = self.attention_query_block.max(1);
        let scale = 1.0 / (hd as f32).sqrt();
        let tasks: Vec<(usize, usize)> =
            (0..heads).flat_map(|h| (0..tokens).step_by(block).map(move |q0| (h, q0))).collect();
        let results: Vec<(usize, usize, usize, Vec<f32>)> = tasks
            .par_iter()
            .map_init(
                || vec![0.0f32; block * tokens],
                |scores, &(h, q0)| {
                    let rows = block.min(tokens - q0);
                    let row3 = 3 * dim;
                    let q = View { offset: q0 * row3 + h * hd, rows, cols: hd, row_stride: row3, col_stride: 1 };
                    let k = View { offset: dim + h * hd, rows: tokens, cols: hd, row_stride: row3, col_stride: 1 };
                    let v = View { offset: 2 * dim + h * hd, rows: tokens, cols: hd, row_stride: row3, col_stride: 1 };
                    let s = View::dense(rows, tokens);
                    product(scores, s, qkv, q, qkv, k.transposed(), false, 1);
                    for row in scores[..rows * tokens].chunks_exact_mut(tokens) {
                        softmax_row(row, scale);
                    }
                    let mut o = vec![0.0f32; rows * hd];
                    product(&mut o, View::dense(rows, hd), scores, s, qkv, v, false, 1);
                    (h, q0, rows, o)
                },
            )
            .collect();
        for (h, q0, rows, o) in results {
            for r in 0..rows {
                out[(q0 + r) * dim + h * hd..(q0 + r) * dim + (h + 1) * hd].copy_from_slice(&o[r * hd..(r + 1) * hd]);
            }
        }
    }

    /// The value projection of a block's input (its normed tokens), `tokens × dim`.
    pub fn values(&self, block: &VitBlock, x: &[f32], tokens: usize, scratch: &mut Scratch) -> Vec<f32> {
        self.normed_qkv(block, x, tokens, scratch);
        scratch.values(self.dim)
    }

    /// LayerNorm 1 of `x` into `scratch.normed`, and its fused q-k-v into `scratch.qkv`.
    fn normed_qkv(&self, block: &VitBlock, x: &[f32], tokens: usize, scratch: &mut Scratch) {
        let dim = self.dim;
        layer_norm(x, &mut scratch.normed[..tokens * dim], dim, &block.norm1.0, &block.norm1.1, self.layer_norm_eps);
        block.qkv.apply(&scratch.normed, tokens, &mut scratch.qkv, self.threads());
    }

    /// One block on `x` (`tokens × dim`) in place; afterwards [`Scratch::values`] holds the
    /// value projection of the block's input.
    pub fn block(&self, block: &VitBlock, x: &mut [f32], tokens: usize, scratch: &mut Scratch) {
        assert_eq!(scratch.tokens, tokens, "scratch sized for another token count");
        let dim = self.dim;
        let eps = self.layer_norm_eps;
        let threads = self.threads();
        self.normed_qkv(block, x, tokens, scratch);
        self.attention(&scratch.qkv, tokens, &mut scratch.attended);
        block.proj.apply(&scratch.attended, tokens, &mut scratch.delta, threads);
        residual(x, &scratch.delta, &block.ls1, &mut scratch.normed, dim, Some((&block.norm2.0, &block.norm2.1, eps)));
        block.fc1.apply(&scratch.normed, tokens, &mut scratch.hidden, threads);
        let hidden = block.fc1.out();
        scratch.hidden[..tokens * hidden].par_chunks_mut(hidden * ROWS_PER_TASK).for_each(gelu);
        block.fc2.apply(&scratch.hidden, tokens, &mut scratch.delta, threads);
        residual(x, &scratch.delta, &block.ls2, &mut scratch.normed, dim, None);
    }
}

/// The patches of a `(3, H, W)` image as rows of `3 · 14 · 14` in (channel, row, column) order,
/// the order of the patch projection's weights.
pub fn patch_rows(pixels: &[f32], height: usize, width: usize, patch: usize) -> Vec<f32> {
    let (gh, gw) = (height / patch, width / patch);
    let row_len = 3 * patch * patch;
    let mut out = vec![0.0f32; gh * gw * row_len];
    out.par_chunks_mut(row_len).enumerate().for_each(|(p, row)| {
        let (py, px) = (p / gw, p % gw);
        for c in 0..3 {
            for ky in 0..patch {
                let src = c * height * width + (py * patch + ky) * width + px * patch;
                let dst = (c * patch + ky) * patch;
                row[dst..dst + patch].copy_from_slice(&pixels[src..src + patch]);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|l| a[i * k + l] as f64 * b[l * n + j] as f64).sum::<f64>() as f32;
            }
        }
        c
    }

    #[test]
    fn products_on_strided_views_match_the_definition() {
        let (m, k, n) = (37, 19, 23);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.1).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 5 % 11) as f32 - 5.0) * 0.1).collect();
        let want = naive(&a, &b, m, k, n);
        // bᵀ stored (n, k), read through a transposed view.
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        for threads in [1, 2] {
            let mut c = vec![0.0f32; m * n];
            product(
                &mut c,
                View::dense(m, n),
                &a,
                View::dense(m, k),
                &bt,
                View::dense(n, k).transposed(),
                false,
                threads,
            );
            for (g, w) in c.iter().zip(&want) {
                assert!((g - w).abs() < 1e-5, "{g} against {w}");
            }
        }
    }

    #[test]
    fn erf_softmax_and_layer_norm_match_their_definitions() {
        // erf against known values (Abramowitz & Stegun table 7.1): the formula's 1.5e-7 plus
        // single-precision rounding.
        for (x, want) in [(0.0f32, 0.0f64), (0.5, 0.520_499_877_8), (1.0, 0.842_700_792_9), (-2.0, -0.995_322_265_0)] {
            assert!((erf(x) as f64 - want).abs() < 5e-7, "erf({x}) = {}", erf(x));
        }
        let mut row: Vec<f32> = (0..19).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let want: Vec<f64> = {
            let e: Vec<f64> = row.iter().map(|&v| (0.5 * v as f64).exp()).collect();
            let s: f64 = e.iter().sum();
            e.iter().map(|v| v / s).collect()
        };
        let mut scalar = row.clone();
        softmax_row(&mut row, 0.5);
        for (g, w) in row.iter().zip(&want) {
            assert!((*g as f64 - w).abs() < 1e-6, "{g} against {w}");
        }
        // The vectorised version gives the definition's bits.
        softmax_row_body(&mut scalar, 0.5);
        assert_eq!(
            row.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            scalar.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        // So does each intrinsic version the machine has, at lengths with every kind of tail
        // (a chunk of 8 after the 16s, single values after that).
        let bits = |r: &[f32]| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        #[cfg(target_arch = "x86_64")]
        for len in [5, 8, 19, 27, 64, 257, 1279] {
            let row: Vec<f32> = (0..len).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
            let mut want = row.clone();
            softmax_row_body(&mut want, 0.125);
            for (name, found) in [("AVX-512", isa() == Isa::Avx512), ("AVX2", isa() != Isa::Baseline)] {
                if !found {
                    eprintln!("skipped the {name} softmax: not on this CPU (run-time detection)");
                    continue;
                }
                let mut got = row.clone();
                // SAFETY: `isa()` found the instructions.
                unsafe {
                    match name {
                        "AVX-512" => softmax_row_avx512(&mut got, 0.125),
                        _ => softmax_row_avx2(&mut got, 0.125),
                    }
                }
                assert_eq!(bits(&got), bits(&want), "{name} softmax of {len} values");
            }
        }
        let x: Vec<f32> = (0..21).map(|i| i as f32 * 0.5 - 3.0).collect();
        let (w, b) = (vec![2.0f32; 21], vec![1.0f32; 21]);
        let mut y = vec![0.0f32; 21];
        layer_norm_row(&x, &mut y, &w, &b, 1e-6);
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / 21.0;
        let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 21.0;
        for (g, &v) in y.iter().zip(&x) {
            let want = (v as f64 - mean) / (var + 1e-6).sqrt() * 2.0 + 1.0;
            assert!((*g as f64 - want).abs() < 1e-5, "{g} against {want}");
        }
    }
}
