//! The masks that make cells lethal whatever their cost: out of distribution, and tall obstacles.

use super::config::OodConfig;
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
