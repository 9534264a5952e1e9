//! Small dense solves for the rivals' fits (a few dozen unknowns at most), on the workspace's one
//! Cholesky (`salon_core::gp::cholesky_lower`).

/// Lower-triangular `L` with `L Lᵀ = a` (row-major `n × n`), or `None` if `a` is not positive definite.
pub(crate) fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = a.to_vec();
    salon_core::gp::cholesky_lower(&mut l, n).then_some(l)
}

/// `x` with `a x = b`, from `a`'s factor `l`.
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut x = b.to_vec();
    salon_core::gp::cholesky_solve_in_place(l, n, &mut x);
    x
}
