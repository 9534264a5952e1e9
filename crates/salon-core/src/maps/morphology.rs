//! Grid morphology: erosion and dilation of masks, and the speedmap's max-pool over known cells.

use rayon::prelude::*;

/// Binary erosion (`erode = true`) or dilation with a centred square of side `kernel`.
/// Outside the map counts as neutral: it neither erodes nor dilates. The square is a row
/// window times a column window, so it runs as a pass along rows and one along columns.
pub fn morphology(mask: &[bool], size: [usize; 2], kernel: usize, erode: bool) -> Vec<bool> {
    // An empty mask stays empty either way, and a full one stays full.
    if mask.iter().all(|&v| v == erode) {
        return mask.to_vec();
    }
    let [nx, ny] = size;
    let r = kernel / 2;
    // Erosion is an AND over the window, dilation an OR.
    fn combine(erode: bool, mut window: impl Iterator<Item = bool>) -> bool {
        if erode {
            window.all(|v| v)
        } else {
            window.any(|v| v)
        }
    }
    // Rows in parallel, then columns (each output row reads the window of rows around it).
    let mut rows = vec![false; mask.len()];
    rows.par_chunks_mut(nx).zip(mask.par_chunks(nx)).for_each(|(out, line)| {
        for (i, v) in out.iter_mut().enumerate() {
            let (lo, hi) = (i.saturating_sub(r), (i + r).min(nx - 1));
            *v = combine(erode, line[lo..=hi].iter().copied());
        }
    });
    let mut out = vec![false; mask.len()];
    out.par_chunks_mut(nx).enumerate().for_each(|(j, line)| {
        let (lo, hi) = (j.saturating_sub(r), (j + r).min(ny - 1));
        for (i, v) in line.iter_mut().enumerate() {
            *v = combine(erode, (lo..=hi).map(|y| rows[y * nx + i]));
        }
    });
    out
}

/// 3 × 3 max-pool over known cells only (unknown cells neither give nor take): a pass along
/// rows, then one along columns, unknown cells entering as −∞.
pub fn maxpool_known(values: &[f32], known: &[bool], size: [usize; 2]) -> Vec<f32> {
    let [nx, ny] = size;
    let entry: Vec<f32> = values.iter().zip(known).map(|(&v, &k)| if k { v } else { f32::NEG_INFINITY }).collect();
    let mut rows = vec![f32::NEG_INFINITY; values.len()];
    rows.par_chunks_mut(nx).zip(entry.par_chunks(nx)).for_each(|(out, line)| {
        for (i, v) in out.iter_mut().enumerate() {
            let (lo, hi) = (i.saturating_sub(1), (i + 1).min(nx - 1));
            *v = line[lo..=hi].iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        }
    });
    let mut out = values.to_vec();
    out.par_chunks_mut(nx).zip(known.par_chunks(nx)).enumerate().for_each(|(j, (line, known_line))| {
        let (lo, hi) = (j.saturating_sub(1), (j + 1).min(ny - 1));
        for (i, (v, &kn)) in line.iter_mut().zip(known_line).enumerate() {
            if kn {
                *v = (lo..=hi).map(|y| rows[y * nx + i]).fold(f32::NEG_INFINITY, f32::max);
            }
        }
    });
    out
}
