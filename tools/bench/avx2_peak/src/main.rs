//! Multiply-adds per second on one core: float32 FMA (`vfmadd231ps`, 8 per instruction) against
//! u8 × i8 products (`vpmaddubsw` then `vpmaddwd` into i32, 32 per pair) and i16 × i16
//! (`vpmaddwd`, 16). Twelve independent accumulators each, so that latency does not limit them;
//! every product has its own operands, so the compiler can fold none away.

use std::arch::x86_64::*;
use std::time::Instant;

const ITERATIONS: usize = 50_000_000;
const CHAINS: usize = 12;

#[target_feature(enable = "avx2,fma")]
unsafe fn f32_fma(x: f32) -> f32 {
    let a = _mm256_set1_ps(x);
    let b: [__m256; CHAINS] = std::array::from_fn(|k| _mm256_set1_ps(1.0 + k as f32 * 1e-4));
    let mut acc = [_mm256_setzero_ps(); CHAINS];
    for _ in 0..ITERATIONS {
        for k in 0..CHAINS {
            acc[k] = _mm256_fmadd_ps(a, b[k], acc[k]);
        }
    }
    let mut out = [0.0f32; 8];
    _mm256_storeu_ps(out.as_mut_ptr(), acc.iter().fold(_mm256_setzero_ps(), |s, &v| _mm256_add_ps(s, v)));
    out[0]
}

#[target_feature(enable = "avx2,fma")]
unsafe fn u8_i8(x: i8) -> i32 {
    let mut a = _mm256_set1_epi8(x);
    let step = _mm256_set1_epi8(1);
    let ones = _mm256_set1_epi16(1);
    let b: [__m256i; CHAINS] = std::array::from_fn(|k| _mm256_set1_epi8(3 + k as i8));
    let mut acc = [_mm256_setzero_si256(); CHAINS];
    for _ in 0..ITERATIONS {
        a = _mm256_add_epi8(a, step);
        for k in 0..CHAINS {
            let pairs = _mm256_maddubs_epi16(a, b[k]);
            acc[k] = _mm256_add_epi32(acc[k], _mm256_madd_epi16(pairs, ones));
        }
    }
    _mm256_extract_epi32(acc.iter().fold(_mm256_setzero_si256(), |s, &v| _mm256_add_epi32(s, v)), 0)
}

#[target_feature(enable = "avx2,fma")]
unsafe fn i16_i16(x: i16) -> i32 {
    let mut a = _mm256_set1_epi16(x);
    let step = _mm256_set1_epi16(1);
    let b: [__m256i; CHAINS] = std::array::from_fn(|k| _mm256_set1_epi16(3 + k as i16));
    let mut acc = [_mm256_setzero_si256(); CHAINS];
    for _ in 0..ITERATIONS {
        a = _mm256_add_epi16(a, step);
        for k in 0..CHAINS {
            acc[k] = _mm256_add_epi32(acc[k], _mm256_madd_epi16(a, b[k]));
        }
    }
    _mm256_extract_epi32(acc.iter().fold(_mm256_setzero_si256(), |s, &v| _mm256_add_epi32(s, v)), 0)
}

fn rate(macs_per_iteration: usize, f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    (ITERATIONS * macs_per_iteration) as f64 / t.elapsed().as_secs_f64() / 1e9
}

fn main() {
    assert!(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"), "needs AVX2 and FMA");
    let x = std::env::args().count(); // an operand the compiler cannot know
    println!("| round | f32 FMA (G MAC/s) | u8 × i8 (G MAC/s) | i16 × i16 (G MAC/s) | u8 × i8 / f32 |");
    println!("|---|---|---|---|---|");
    for round in 1..=3 {
        let f = rate(CHAINS * 8, || {
            std::hint::black_box(unsafe { f32_fma(x as f32) });
        });
        let q = rate(CHAINS * 32, || {
            std::hint::black_box(unsafe { u8_i8(x as i8) });
        });
        let h = rate(CHAINS * 16, || {
            std::hint::black_box(unsafe { i16_i16(x as i16) });
        });
        println!("| {round} | {f:.1} | {q:.1} | {h:.1} | {:.2}× |", q / f);
    }
}
