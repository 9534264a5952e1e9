//! Courses: waypoint lists in world coordinates.

/// The paper's figure-8: two loops that cross at `centre`, waypoints about
/// `spacing_m` apart (50 m in the paper), loop radius `radius_m`.
pub fn figure_eight(centre: [f64; 2], radius_m: f64, spacing_m: f64) -> Vec<[f64; 2]> {
    // A lemniscate of Gerono-like shape: x = 2r·sin t, y = r·sin 2t, traced once.
    let point = |t: f64| [centre[0] + 2.0 * radius_m * t.sin(), centre[1] + radius_m * (2.0 * t).sin()];
    densify_closed(point, spacing_m)
}

/// A circular loop.
pub fn circle(centre: [f64; 2], radius_m: f64, spacing_m: f64) -> Vec<[f64; 2]> {
    let point = |t: f64| [centre[0] + radius_m * t.cos(), centre[1] + radius_m * t.sin()];
    densify_closed(point, spacing_m)
}

/// Samples a closed parametric curve (t ∈ [0, 2π)) at roughly equal arc-length spacing.
fn densify_closed(point: impl Fn(f64) -> [f64; 2], spacing_m: f64) -> Vec<[f64; 2]> {
    let fine = 4096;
    let pts: Vec<[f64; 2]> = (0..fine).map(|i| point(std::f64::consts::TAU * i as f64 / fine as f64)).collect();
    let mut out = vec![pts[0]];
    let mut since = 0.0;
    for w in pts.windows(2) {
        since += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if since >= spacing_m {
            out.push(w[1]);
            since = 0.0;
        }
    }
    out
}

/// Length of a closed polyline.
pub fn closed_length(points: &[[f64; 2]]) -> f64 {
    (0..points.len()).map(|i| distance(points[i], points[(i + 1) % points.len()])).sum()
}

pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Distance from `p` to the closed polyline.
pub fn distance_to_closed(points: &[[f64; 2]], p: [f64; 2]) -> f64 {
    nearest_on_closed(points, p).0
}

/// Distance from `p` to the closed polyline, and where along it (0 to 1 of its length) the nearest point lies.
pub fn nearest_on_closed(points: &[[f64; 2]], p: [f64; 2]) -> (f64, f64) {
    nearest_on_closed_of_length(points, closed_length(points), p)
}

/// [`nearest_on_closed`] with the polyline's [`closed_length`] worked out once by the caller.
pub fn nearest_on_closed_of_length(points: &[[f64; 2]], length: f64, p: [f64; 2]) -> (f64, f64) {
    let total = length.max(1e-12);
    let mut best = (f64::INFINITY, 0.0);
    // A bound on the squared distance a segment must beat, a little loose against rounding, so
    // that the exact distance (a `hypot`) is only taken where it may win.
    let mut best_squared = f64::INFINITY;
    let mut along = 0.0;
    for i in 0..points.len() {
        let (a, b) = (points[i], points[(i + 1) % points.len()]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if len2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let nearest = [a[0] + t * ab[0], a[1] + t * ab[1]];
        let (dx, dy) = (p[0] - nearest[0], p[1] - nearest[1]);
        if dx * dx + dy * dy > best_squared {
            along += len2.sqrt();
            continue;
        }
        let d = distance(p, nearest);
        if d < best.0 {
            best_squared = d * d * (1.0 + 1e-9);
            best = (d, (along + t * len2.sqrt()) / total);
        }
        along += len2.sqrt();
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figure_eight_has_the_requested_spacing_and_crosses_at_the_centre() {
        let c = figure_eight([100.0, 100.0], 30.0, 50.0);
        assert!(c.len() >= 5);
        for i in 0..c.len() - 1 {
            let d = distance(c[i], c[i + 1]);
            // 50 m of arc between waypoints; the chord is shorter on the bends.
            assert!((30.0..51.0).contains(&d), "spacing {d}");
        }
        let dense = figure_eight([100.0, 100.0], 30.0, 1.0);
        assert!(distance_to_closed(&dense, [100.0, 100.0]) < 0.5);
        let loop_ = circle([0.0, 0.0], 10.0, 1.0);
        assert!((closed_length(&loop_) - std::f64::consts::TAU * 10.0).abs() < 0.5);
    }
}
