//! Bounded Nelder–Mead: a derivative-free minimiser for small problems
//! (roughness-parameter fitting, GP hyperparameters). Bounds are enforced by
//! clamping every trial point into the box.

use crate::rng::SeededRng;

#[derive(Debug, Clone, PartialEq)]
pub struct Minimum {
    pub x: Vec<f64>,
    pub value: f64,
    pub evaluations: usize,
}

fn clamp_into(x: &mut [f64], lower: &[f64], upper: &[f64]) {
    for ((v, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
        *v = v.clamp(*lo, *hi);
    }
}

/// Minimises `f` inside `[lower, upper]` from `start`, with an initial simplex
/// of `step_fraction` of each bound range. Non-finite values count as +∞.
pub fn nelder_mead(
    f: &mut dyn FnMut(&[f64]) -> f64,
    start: &[f64],
    lower: &[f64],
    upper: &[f64],
    step_fraction: f64,
    max_evaluations: usize,
    tolerance: f64,
) -> Minimum {
    let n = start.len();
    let mut evaluations = 0;
    let mut eval = |x: &[f64], evaluations: &mut usize| {
        *evaluations += 1;
        let v = f(x);
        if v.is_finite() {
            v
        } else {
            f64::INFINITY
        }
    };
    let mut simplex: Vec<Vec<f64>> = Vec::with_capacity(n + 1);
    let mut x0 = start.to_vec();
    clamp_into(&mut x0, lower, upper);
    simplex.push(x0.clone());
    for i in 0..n {
        let mut x = x0.clone();
        let range = upper[i] - lower[i];
        let step = if range.is_finite() { step_fraction * range } else { step_fraction * x0[i].abs().max(1.0) };
        x[i] = if x[i] + step <= upper[i] { x[i] + step } else { x[i] - step };
        clamp_into(&mut x, lower, upper);
        simplex.push(x);
    }
    let mut values: Vec<f64> = simplex.iter().map(|x| eval(x, &mut evaluations)).collect();
    while evaluations < max_evaluations {
        // Order best to worst (stable: ties keep their order, so runs are reproducible).
        let mut order: Vec<usize> = (0..=n).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        simplex = order.iter().map(|&i| simplex[i].clone()).collect();
        values = order.iter().map(|&i| values[i]).collect();
        if (values[n] - values[0]).abs() <= tolerance * (values[0].abs() + tolerance) {
            break;
        }
        let centroid: Vec<f64> = (0..n).map(|d| simplex[..n].iter().map(|x| x[d]).sum::<f64>() / n as f64).collect();
        let along = |t: f64| -> Vec<f64> {
            let mut x: Vec<f64> = (0..n).map(|d| centroid[d] + t * (simplex[n][d] - centroid[d])).collect();
            clamp_into(&mut x, lower, upper);
            x
        };
        let reflected = along(-1.0);
        let fr = eval(&reflected, &mut evaluations);
        if fr < values[0] {
            let expanded = along(-2.0);
            let fe = eval(&expanded, &mut evaluations);
            if fe < fr {
                simplex[n] = expanded;
                values[n] = fe;
            } else {
                simplex[n] = reflected;
                values[n] = fr;
            }
        } else if fr < values[n - 1] {
            simplex[n] = reflected;
            values[n] = fr;
        } else {
            let contracted = if fr < values[n] { along(-0.5) } else { along(0.5) };
            let fc = eval(&contracted, &mut evaluations);
            if fc < values[n].min(fr) {
                simplex[n] = contracted;
                values[n] = fc;
            } else {
                // Shrink towards the best point.
                for i in 1..=n {
                    let x: Vec<f64> = (0..n).map(|d| simplex[0][d] + 0.5 * (simplex[i][d] - simplex[0][d])).collect();
                    values[i] = eval(&x, &mut evaluations);
                    simplex[i] = x;
                }
            }
        }
    }
    let best = (0..=n).min_by(|&a, &b| values[a].total_cmp(&values[b])).unwrap_or(0);
    Minimum { x: simplex[best].clone(), value: values[best], evaluations }
}

/// Nelder–Mead from `start`, then from `restarts` seeded random points in the box; the best wins.
pub fn nelder_mead_restarts(
    f: &mut dyn FnMut(&[f64]) -> f64,
    start: &[f64],
    lower: &[f64],
    upper: &[f64],
    restarts: usize,
    evaluations_per_start: usize,
    seed: u64,
) -> Minimum {
    let mut rng = SeededRng::new(seed);
    let mut best = nelder_mead(f, start, lower, upper, 0.1, evaluations_per_start, 1e-10);
    let mut total = best.evaluations;
    for _ in 0..restarts {
        let x: Vec<f64> = lower
            .iter()
            .zip(upper)
            .zip(start)
            .map(|((lo, hi), s)| if lo.is_finite() && hi.is_finite() { lo + rng.uniform() * (hi - lo) } else { *s })
            .collect();
        let m = nelder_mead(f, &x, lower, upper, 0.1, evaluations_per_start, 1e-10);
        total += m.evaluations;
        if m.value < best.value {
            best = m;
        }
    }
    best.evaluations = total;
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_rosenbrock_minimum() {
        let mut f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let m = nelder_mead(&mut f, &[-1.2, 1.0], &[-5.0, -5.0], &[5.0, 5.0], 0.1, 5000, 1e-14);
        assert!((m.x[0] - 1.0).abs() < 1e-3 && (m.x[1] - 1.0).abs() < 1e-3, "{:?}", m.x);
    }

    #[test]
    fn respects_bounds_when_the_minimum_lies_outside() {
        let mut f = |x: &[f64]| (x[0] - 3.0).powi(2) + (x[1] + 2.0).powi(2);
        let m = nelder_mead(&mut f, &[0.0, 0.0], &[-1.0, -1.0], &[1.0, 1.0], 0.2, 2000, 1e-14);
        assert!((m.x[0] - 1.0).abs() < 1e-6 && (m.x[1] + 1.0).abs() < 1e-6, "{:?}", m.x);
    }

    #[test]
    fn restarts_escape_a_local_minimum() {
        // Two wells; the start sits in the shallow one.
        let mut f = |x: &[f64]| ((x[0] - 2.0).powi(2)).min((x[0] + 2.0).powi(2) - 1.0);
        let single = nelder_mead(&mut f, &[1.5], &[-4.0], &[4.0], 0.01, 500, 1e-14);
        let multi = nelder_mead_restarts(&mut f, &[1.5], &[-4.0], &[4.0], 8, 500, 1);
        assert!(single.value > -0.5 && (multi.value + 1.0).abs() < 1e-6);
    }
}
