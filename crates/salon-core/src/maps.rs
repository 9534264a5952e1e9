//! From the descriptor map and the experience buffer to the costmap, the
//! speedmap and the out-of-distribution mask (paper §III-D/E, reference §5, §7).
//!
//! * cost GP: `p(R | O, S)` at one speed for every known cell, risk-adjusted by CVaR at α_C;
//! * speed GP: `p(S | O, R = R_max)`, risk-adjusted by CVaR at the adaptive α_S,
//!   then (optionally) max-pooled 3 × 3 over known cells;
//! * OOD: a known cell whose smallest descriptor entry, over `residual_max`,
//!   exceeds `threshold` is far from every cluster; the mask is opened (centred
//!   erosion, then dilation) to remove speckle, and OOD cells are lethal.

use crate::bev::BevMap;
use crate::buffer::ExperienceBuffer;
use crate::error::{check_positive, CoreError, Result};
use crate::gp::{ExactGp, GpConfig, Hyperparameters, ZScore};
use crate::risk::{cvar_factor, cvar_with_factor, CvarForm};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapsConfig {
    /// The roughness the user tolerates, for the speedmap (`max_cost`). Reference ATV: 0.25.
    pub r_max: f64,
    /// Speedmap ceiling (m/s). Reference ATV: 6.
    pub max_velocity_mps: f64,
    /// Cost of a cell never observed. Reference: 0.1.
    pub unknown_cost: f64,
    /// Speed limit of a cell never observed (m/s). Reference: 5.
    pub unknown_speed_mps: f64,
    /// Speed limit of known cells while the buffer has fewer than `min_rows_for_speed` data rows. Reference: 4.5.
    pub warmup_speed_mps: f64,
    /// Data rows needed before the cost GP is used. Reference: 5.
    pub min_rows_for_cost: usize,
    /// Data rows needed before the speed GP is used. Reference: 30.
    pub min_rows_for_speed: usize,
    /// α_C of the costmap's CVaR. Reference: 0.03.
    pub cost_alpha: f64,
    /// σ (Gaussian CVaR, default) or σ² (the reference's form).
    pub cvar_form: CvarForm,
    /// The predicted roughness is multiplied by this. The reference halves it (0.5).
    pub cost_scale: f64,
    /// Cost written on out-of-distribution cells.
    pub lethal_cost: f64,
    /// 3 × 3 max-pool of the speedmap over known cells. Reference: on.
    pub maxpool_speedmap: bool,
    /// Added to each column's std when z-scoring the buffer.
    pub normalisation_epsilon: f64,
}

impl Default for MapsConfig {
    fn default() -> Self {
        MapsConfig {
            r_max: 0.25,
            max_velocity_mps: 6.0,
            unknown_cost: 0.1,
            unknown_speed_mps: 5.0,
            warmup_speed_mps: 4.5,
            min_rows_for_cost: 5,
            min_rows_for_speed: 30,
            cost_alpha: 0.03,
            cvar_form: CvarForm::Sigma,
            cost_scale: 1.0,
            lethal_cost: 1.0,
            maxpool_speedmap: true,
            normalisation_epsilon: 1e-6,
        }
    }
}

impl MapsConfig {
    pub fn validate(&self) -> Result<()> {
        check_positive("maps.max_velocity_mps", self.max_velocity_mps)?;
        check_positive("maps.cost_scale", self.cost_scale)?;
        if !(0.0..1.0).contains(&self.cost_alpha) {
            return Err(CoreError::config("maps.cost_alpha", "must lie in [0, 1)"));
        }
        for (f, v) in [
            ("maps.r_max", self.r_max),
            ("maps.unknown_cost", self.unknown_cost),
            ("maps.lethal_cost", self.lethal_cost),
            ("maps.unknown_speed_mps", self.unknown_speed_mps),
            ("maps.warmup_speed_mps", self.warmup_speed_mps),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CoreError::config(f, format!("must be a finite number ≥ 0, got {v}")));
            }
        }
        if self.min_rows_for_cost == 0 {
            return Err(CoreError::config("maps.min_rows_for_cost", "must be at least 1"));
        }
        if !(self.normalisation_epsilon >= 0.0) {
            return Err(CoreError::config("maps.normalisation_epsilon", "must be ≥ 0"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OodConfig {
    pub enabled: bool,
    /// Descriptor entries are divided by this before thresholding. Reference DINOv2 ViT-B: 26.
    pub residual_max: f64,
    /// A cell is OOD when `min_k d_k / residual_max` exceeds this. Reference: 0.85.
    pub threshold: f64,
    /// Side of the square structuring element (odd, centred); 1 disables the opening.
    pub kernel_cells: usize,
}

impl Default for OodConfig {
    fn default() -> Self {
        OodConfig { enabled: true, residual_max: 26.0, threshold: 0.85, kernel_cells: 3 }
    }
}

impl OodConfig {
    pub fn validate(&self) -> Result<()> {
        check_positive("ood.residual_max", self.residual_max)?;
        if !self.threshold.is_finite() {
            return Err(CoreError::config("ood.threshold", "must be finite"));
        }
        if self.kernel_cells == 0 || self.kernel_cells % 2 == 0 {
            return Err(CoreError::config("ood.kernel_cells", "must be odd (the element is centred)"));
        }
        Ok(())
    }
}

/// Binary erosion (`erode = true`) or dilation with a centred square of side `kernel`.
/// Outside the map counts as neutral: it neither erodes nor dilates.
pub fn morphology(mask: &[bool], size: [usize; 2], kernel: usize, erode: bool) -> Vec<bool> {
    let [nx, ny] = size;
    let r = (kernel / 2) as i64;
    let mut out = vec![false; mask.len()];
    for j in 0..ny {
        for i in 0..nx {
            let mut acc = erode;
            'scan: for dj in -r..=r {
                for di in -r..=r {
                    let (x, y) = (i as i64 + di, j as i64 + dj);
                    if x < 0 || y < 0 || x >= nx as i64 || y >= ny as i64 {
                        continue;
                    }
                    let v = mask[y as usize * nx + x as usize];
                    if erode && !v {
                        acc = false;
                        break 'scan;
                    }
                    if !erode && v {
                        acc = true;
                        break 'scan;
                    }
                }
            }
            out[j * nx + i] = acc;
        }
    }
    out
}

/// 3 × 3 max-pool over known cells only (unknown cells neither give nor take).
pub fn maxpool_known(values: &[f32], known: &[bool], size: [usize; 2]) -> Vec<f32> {
    let [nx, ny] = size;
    let mut out = values.to_vec();
    for j in 0..ny {
        for i in 0..nx {
            if !known[j * nx + i] {
                continue;
            }
            let mut m = values[j * nx + i];
            for y in j.saturating_sub(1)..=(j + 1).min(ny - 1) {
                for x in i.saturating_sub(1)..=(i + 1).min(nx - 1) {
                    if known[y * nx + x] {
                        m = m.max(values[y * nx + x]);
                    }
                }
            }
            out[j * nx + i] = m;
        }
    }
    out
}

/// The OOD mask over map-order descriptors (`cells × k`), opened by the configured element.
pub fn ood_mask(descriptors: &[f32], k: usize, known: &[bool], size: [usize; 2], config: &OodConfig) -> Vec<bool> {
    if !config.enabled {
        return vec![false; known.len()];
    }
    let raw: Vec<bool> = descriptors
        .chunks_exact(k)
        .zip(known)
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

/// The two GPs conditioned on one snapshot of the buffer.
#[derive(Debug, Clone)]
pub struct TraversabilityModel {
    k: usize,
    zscore: ZScore,
    cost_gp: ExactGp,
    speed_gp: Option<ExactGp>,
    pub data_rows: usize,
    pub label_rows: usize,
}

impl TraversabilityModel {
    /// Fits both GPs from the buffer, or returns `None` while it holds fewer
    /// than `min_rows_for_cost` data rows. The speed GP is fitted once there are
    /// `min_rows_for_speed` data rows.
    pub fn fit(
        buffer: &ExperienceBuffer,
        cost: &GpConfig,
        speed: &GpConfig,
        maps: &MapsConfig,
    ) -> Result<Option<TraversabilityModel>> {
        let data_rows = buffer.data_count();
        if data_rows < maps.min_rows_for_cost {
            return Ok(None);
        }
        let k = buffer.descriptor_len();
        let d = k + 2;
        let table = buffer.table();
        let zscore = ZScore::of_columns(&table, d, maps.normalisation_epsilon);
        let z: Vec<f64> = table
            .chunks_exact(d)
            .flat_map(|r| r.iter().enumerate().map(|(c, &v)| zscore.apply(c, v)).collect::<Vec<_>>())
            .collect();
        let n = table.len() / d;
        // Cost GP: [descriptor, speed] → roughness. Speed GP: [descriptor, roughness] → speed.
        let mut cost_x = Vec::with_capacity(n * (k + 1));
        let mut speed_x = Vec::with_capacity(n * (k + 1));
        let mut cost_y = Vec::with_capacity(n);
        let mut speed_y = Vec::with_capacity(n);
        for r in z.chunks_exact(d) {
            cost_x.extend_from_slice(&r[..=k]);
            speed_x.extend_from_slice(&r[..k]);
            speed_x.push(r[k + 1]);
            cost_y.push(r[k + 1]);
            speed_y.push(r[k]);
        }
        let fit_one = |x: &[f64], y: &[f64], cfg: &GpConfig| -> Result<ExactGp> {
            let h = Hyperparameters::from_config(cfg, k + 1)?;
            if cfg.fit_hyperparameters {
                ExactGp::fit_hyperparameters(x, y, k + 1, h, cfg)
            } else {
                ExactGp::fit(x, y, k + 1, h, cfg)
            }
        };
        let cost_gp = fit_one(&cost_x, &cost_y, cost)?;
        let speed_gp =
            if data_rows >= maps.min_rows_for_speed { Some(fit_one(&speed_x, &speed_y, speed)?) } else { None };
        Ok(Some(TraversabilityModel { k, zscore, cost_gp, speed_gp, data_rows, label_rows: buffer.label_count() }))
    }

    pub fn has_speed_model(&self) -> bool {
        self.speed_gp.is_some()
    }

    fn inputs(&self, descriptors: &[f32], last: f64, last_column: usize) -> Result<Vec<f64>> {
        if descriptors.len() % self.k != 0 {
            return Err(CoreError::Dimension {
                what: "descriptors (multiple of k)".into(),
                expected: self.k,
                got: descriptors.len(),
            });
        }
        let zl = self.zscore.apply(last_column, last);
        Ok(descriptors
            .chunks_exact(self.k)
            .flat_map(|d| {
                d.iter()
                    .enumerate()
                    .map(|(c, &v)| self.zscore.apply(c, v as f64))
                    .chain(std::iter::once(zl))
                    .collect::<Vec<_>>()
            })
            .collect())
    }

    /// Risk-adjusted roughness of each descriptor at `speed_mps`: mean and (z-scored) variance
    /// through CVaR at `alpha`, then back to roughness units.
    pub fn cost(&self, descriptors: &[f32], speed_mps: f64, alpha: f64, form: CvarForm) -> Result<Vec<f64>> {
        let x = self.inputs(descriptors, speed_mps, self.k)?;
        let (m, v) = self.cost_gp.predict(&x)?;
        let factor = cvar_factor(alpha);
        Ok(m.iter()
            .zip(&v)
            .map(|(&m, &v)| self.zscore.invert(self.k + 1, cvar_with_factor(m, v, factor, form)))
            .collect())
    }

    /// Risk-adjusted speed at roughness `r_max` (upper tail: larger α_S is more optimistic).
    pub fn speed(&self, descriptors: &[f32], r_max: f64, alpha: f64, form: CvarForm) -> Result<Option<Vec<f64>>> {
        let Some(gp) = &self.speed_gp else { return Ok(None) };
        let x = self.inputs(descriptors, r_max, self.k + 1)?;
        let (m, v) = gp.predict(&x)?;
        let factor = cvar_factor(alpha);
        Ok(Some(
            m.iter().zip(&v).map(|(&m, &v)| self.zscore.invert(self.k, cvar_with_factor(m, v, factor, form))).collect(),
        ))
    }
}

/// The maps a planner drives on, in map order (`j · size_x + i`).
#[derive(Debug, Clone, PartialEq)]
pub struct Maps {
    pub size: [usize; 2],
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell [0, 0].
    pub origin_m: [f64; 2],
    pub cost: Vec<f32>,
    pub speed_mps: Vec<f32>,
    pub ood: Vec<bool>,
    pub known: Vec<bool>,
    /// The α_S the speedmap was computed with.
    pub alpha_s: f64,
    /// The speed the costmap is conditioned on.
    pub cost_speed_mps: f64,
}

impl Maps {
    pub fn index(&self, cell: [usize; 2]) -> usize {
        cell[1] * self.size[0] + cell[0]
    }
    pub fn cell_of(&self, position: [f64; 2]) -> Option<[usize; 2]> {
        let i = ((position[0] - self.origin_m[0]) / self.resolution_m).floor();
        let j = ((position[1] - self.origin_m[1]) / self.resolution_m).floor();
        if i >= 0.0 && j >= 0.0 && (i as usize) < self.size[0] && (j as usize) < self.size[1] {
            Some([i as usize, j as usize])
        } else {
            None
        }
    }
}

/// Predicts all maps from the BEV map and an (optional) fitted model.
/// Without a model, every cell takes the unknown-cell defaults.
pub fn predict_maps(
    bev: &BevMap,
    model: Option<&TraversabilityModel>,
    cost_speed_mps: f64,
    alpha_s: f64,
    maps: &MapsConfig,
    ood: &OodConfig,
) -> Result<Maps> {
    let grid = bev.grid();
    let size = grid.size();
    let k = bev.descriptor_len();
    let cells = grid.cell_count();
    let mut descriptors = vec![0.0f32; cells * k];
    let mut known = vec![false; cells];
    let known_layer = grid
        .layer_index(crate::bev::KNOWN_LAYER)
        .ok_or_else(|| CoreError::Empty("BEV map lacks its known layer".into()))?;
    for j in 0..size[1] {
        for i in 0..size[0] {
            let idx = j * size[0] + i;
            known[idx] = grid.get(known_layer, [i, j]) > 0.5;
            for c in 0..k {
                descriptors[idx * k + c] = grid.get(c, [i, j]);
            }
        }
    }
    let known_idx: Vec<usize> = (0..cells).filter(|&i| known[i]).collect();
    let known_desc: Vec<f32> =
        known_idx.iter().flat_map(|&i| descriptors[i * k..(i + 1) * k].iter().copied()).collect();

    let mut cost = vec![maps.unknown_cost as f32; cells];
    let mut speed = vec![maps.unknown_speed_mps as f32; cells];
    if let Some(model) = model {
        let c = model.cost(&known_desc, cost_speed_mps, maps.cost_alpha, maps.cvar_form)?;
        let s = model.speed(&known_desc, maps.r_max, alpha_s, maps.cvar_form)?;
        for (n, &idx) in known_idx.iter().enumerate() {
            let v = maps.cost_scale * c[n];
            // A non-finite prediction is treated as unknown (the reference writes 0, i.e. free).
            cost[idx] = if v.is_finite() { v as f32 } else { maps.unknown_cost as f32 };
            speed[idx] = match &s {
                Some(s) if s[n].is_finite() => s[n] as f32,
                Some(_) => maps.unknown_speed_mps as f32,
                None => maps.warmup_speed_mps as f32,
            };
        }
        if maps.maxpool_speedmap && model.has_speed_model() {
            speed = maxpool_known(&speed, &known, size);
        }
    }
    let ood_cells = ood_mask(&descriptors, k, &known, size, ood);
    for idx in 0..cells {
        if ood_cells[idx] {
            cost[idx] = maps.lethal_cost as f32;
        }
        speed[idx] = speed[idx].clamp(0.0, maps.max_velocity_mps as f32);
    }
    Ok(Maps {
        size,
        resolution_m: grid.resolution_m(),
        origin_m: grid.origin_m(),
        cost,
        speed_mps: speed,
        ood: ood_cells,
        known,
        alpha_s,
        cost_speed_mps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rows: &[&str]) -> (Vec<bool>, [usize; 2]) {
        // rows[0] is the top (largest j)
        let ny = rows.len();
        let nx = rows[0].len();
        let mut m = vec![false; nx * ny];
        for (r, line) in rows.iter().enumerate() {
            for (i, ch) in line.chars().enumerate() {
                m[(ny - 1 - r) * nx + i] = ch == '#';
            }
        }
        (m, [nx, ny])
    }

    #[test]
    fn opening_removes_specks_and_keeps_blobs_in_place() {
        let (m, size) = mask(&["........", ".###....", ".###..#.", ".###....", "........"]);
        let eroded = morphology(&m, size, 3, true);
        let opened = morphology(&eroded, size, 3, false);
        // The 3 × 3 blob survives exactly where it was (no shift); the speck is gone.
        assert_eq!(opened, mask(&["........", ".###....", ".###....", ".###....", "........"]).0);
    }

    #[test]
    fn maxpool_ignores_unknown_cells() {
        let size = [3, 1];
        let v = [1.0, 2.0, 9.0];
        let known = [true, true, false];
        assert_eq!(maxpool_known(&v, &known, size), vec![2.0, 2.0, 9.0]);
    }

    #[test]
    fn ood_uses_the_normalised_minimum_distance() {
        let size = [3, 3];
        // All cells far (min distance 25 / 26 > 0.85) except none: the whole block is OOD.
        let d: Vec<f32> = (0..9).flat_map(|_| [25.0f32, 30.0]).collect();
        let known = vec![true; 9];
        let m = ood_mask(&d, 2, &known, size, &OodConfig::default());
        assert!(m.iter().all(|&x| x));
        let near: Vec<f32> = (0..9).flat_map(|_| [10.0f32, 30.0]).collect();
        assert!(ood_mask(&near, 2, &known, size, &OodConfig::default()).iter().all(|&x| !x));
    }
}
