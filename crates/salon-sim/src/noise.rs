//! Seeded value noise and fractal sums of it: the raw material of heights,
//! class layouts and textures. Pure functions of (seed, position).

/// A hash of a lattice point to [0, 1).
fn lattice(seed: u64, ix: i64, iy: i64) -> f64 {
    let mut h =
        seed ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// ⌊x⌋ for |x| < 2⁶³, without a libm call (the baseline x86-64 target has no rounding
/// instruction, and world generation takes millions).
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

/// Value noise in [0, 1) with features of size `scale` metres.
pub fn value(seed: u64, x: f64, y: f64, scale: f64) -> f64 {
    let (u, v) = (x / scale, y / scale);
    let (ix, iy) = (floor_i64(u), floor_i64(v));
    let (fx, fy) = (smooth(u - ix as f64), smooth(v - iy as f64));
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let top = a + (b - a) * fx;
    let bottom = c + (d - c) * fx;
    top + (bottom - top) * fy
}

/// Sum of `octaves` layers of value noise, halving scale and amplitude each time; in [0, 1).
pub fn fractal(seed: u64, x: f64, y: f64, scale: f64, octaves: u32) -> f64 {
    let mut sum = 0.0;
    let mut amplitude = 1.0;
    let mut total = 0.0;
    let mut s = scale;
    for o in 0..octaves {
        sum += amplitude * value(seed.wrapping_add(o as u64 * 7919), x, y, s);
        total += amplitude;
        amplitude *= 0.5;
        s *= 0.5;
    }
    sum / total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_continuous() {
        for i in 0..1000 {
            let (x, y) = (i as f64 * 0.37, i as f64 * -0.11);
            let v = fractal(5, x, y, 10.0, 4);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, fractal(5, x, y, 10.0, 4));
            assert!((value(5, x, y, 10.0) - value(5, x + 1e-4, y, 10.0)).abs() < 1e-3);
        }
        assert_ne!(value(1, 3.3, 4.4, 1.0), value(2, 3.3, 4.4, 1.0));
        for x in [-2.5, -2.0, -1e-12, -0.0, 0.0, 0.3, 1.0, 7.99, 1e15, -1e15] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
    }
}
