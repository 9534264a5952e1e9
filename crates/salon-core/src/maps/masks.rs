//! The masks that make cells lethal whatever their cost: out of distribution, tall obstacles, and
//! small obstacles on open ground.

use super::config::{MapsConfig, OodConfig};
use super::morphology::morphology;
use rayon::prelude::*;

/// The OOD mask over map-order descriptors (`cells × k`), opened by the configured element.
pub fn ood_mask(descriptors: &[f32], k: usize, known: &[bool], size: [usize; 2], config: &OodConfig) -> Vec<bool> {
    if !config.enabled {
        return vec![false; known.len()];
    }
    let raw: Vec<bool> = descriptors
        .par_chunks_exact(k)
        .zip(known)
        .with_min_len(1024)
        .map(|(d, &kn)| {
            kn && (d.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64 / config.residual_max) > config.threshold
        })
        .collect();
    if config.kernel_cells == 1 {
        return raw;
    }
    let eroded = morphology(&raw, size, config.kernel_cells, true);
    morphology(&eroded, size, config.kernel_cells, false)
}

/// The tall-obstacle mask over map-order point heights: a known cell whose highest point
/// (`top`) stands more than `step_m` above the lowest point (`bottom`) of the known cells within
/// `neighbourhood` cells of it. `step_m` 0 gives no mask.
pub fn obstacle_mask(
    top: &[f32],
    bottom: &[f32],
    known: &[bool],
    size: [usize; 2],
    step_m: f64,
    neighbourhood: usize,
) -> Vec<bool> {
    let cells = known.len();
    if step_m <= 0.0 {
        return vec![false; cells];
    }
    let [nx, ny] = size;
    let n = neighbourhood;
    let mut mask = vec![false; cells];
    mask.par_chunks_mut(nx).enumerate().for_each(|(j, row)| {
        for (i, lethal) in row.iter_mut().enumerate() {
            let idx = j * nx + i;
            if !known[idx] || !top[idx].is_finite() {
                continue;
            }
            let mut ground = f32::INFINITY;
            for v in j.saturating_sub(n)..(j + n + 1).min(ny) {
                for u in i.saturating_sub(n)..(i + n + 1).min(nx) {
                    let b = bottom[v * nx + u];
                    if known[v * nx + u] && b < ground {
                        ground = b;
                    }
                }
            }
            *lethal = (top[idx] - ground) as f64 > step_m;
        }
    });
    mask
}

/// Small obstacles on open ground (`maps.small_obstacle_*`): a cell raised more than
/// `small_obstacle_step_m` ([`obstacle_mask`]'s test, over `obstacle_neighbourhood_cells`) whose
/// ring of known cells `small_obstacle_ring_m` (inner, outer radius in metres, cells of
/// `resolution_m`) is at least `small_obstacle_open_share` open ground (not raised), with at
/// least 8 of the ring's cells known. A rock passes; a patch of tall ground cover, raised as much
/// but wider than the ring, does not, nor does its edge (half its ring is the patch).
pub fn small_obstacle_mask(
    top: &[f32],
    bottom: &[f32],
    known: &[bool],
    size: [usize; 2],
    resolution_m: f64,
    config: &MapsConfig,
) -> Vec<bool> {
    let (step_m, ring_m, open_share) =
        (config.small_obstacle_step_m, config.small_obstacle_ring_m, config.small_obstacle_open_share);
    let cells = known.len();
    if step_m <= 0.0 {
        return vec![false; cells];
    }
    let raised = obstacle_mask(top, bottom, known, size, step_m, config.obstacle_neighbourhood_cells);
    let [nx, ny] = size;
    let reach = (ring_m[1] / resolution_m).ceil() as usize;
    let (inner2, outer2) = ((ring_m[0] / resolution_m).powi(2), (ring_m[1] / resolution_m).powi(2));
    let mut mask = vec![false; cells];
    mask.par_chunks_mut(nx).enumerate().for_each(|(j, row)| {
        for (i, lethal) in row.iter_mut().enumerate() {
            if !raised[j * nx + i] {
                continue;
            }
            let (mut ring, mut open) = (0usize, 0usize);
            for v in j.saturating_sub(reach)..(j + reach + 1).min(ny) {
                for u in i.saturating_sub(reach)..(i + reach + 1).min(nx) {
                    let d2 = (u as f64 - i as f64).powi(2) + (v as f64 - j as f64).powi(2);
                    let idx = v * nx + u;
                    if d2 < inner2 || d2 > outer2 || !known[idx] {
                        continue;
                    }
                    ring += 1;
                    open += !raised[idx] as usize;
                }
            }
            *lethal = ring >= 8 && open as f64 >= open_share * ring as f64;
        }
    });
    mask
}
