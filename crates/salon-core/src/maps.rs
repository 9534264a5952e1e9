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
use crate::gp_fast::{self, FastGp, Predictions, Projection};
use crate::risk::{cvar_factor, cvar_with_factor, CvarForm};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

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
    /// A known cell is lethal when its highest point stands this far (m) above the lowest point
    /// of the cells around it: a tree trunk or a wall the camera's descriptor does not tell from
    /// the ground (docs/deviations.md). 0 turns the mask off, as in the paper, where only the
    /// click and OOD make cells lethal. Default 2.0: above the tallest ground cover a robot
    /// drives through, below a tree.
    pub obstacle_step_m: f64,
    /// Half-width of the square of cells whose lowest point is the ground for that test
    /// (1: the 3 × 3 around the cell).
    pub obstacle_neighbourhood_cells: usize,
    /// Costs below zero are written as zero: a roughness cannot be negative, and a negative cost
    /// (the GP's mean overshooting between a label row and the data) rewards the planner for
    /// driving there. false keeps the GP's value, as the reference does.
    pub clamp_negative_cost: bool,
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
            obstacle_step_m: 2.0,
            obstacle_neighbourhood_cells: 1,
            clamp_negative_cost: true,
        }
    }
}

impl MapsConfig {
    /// A predicted cost as the maps hold it ([`Self::clamp_negative_cost`]).
    pub fn written_cost(&self, cost: f32) -> f32 {
        if self.clamp_negative_cost {
            cost.max(0.0)
        } else {
            cost
        }
    }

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
            ("maps.obstacle_step_m", self.obstacle_step_m),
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
        if self.kernel_cells == 0 || self.kernel_cells.is_multiple_of(2) {
            return Err(CoreError::config("ood.kernel_cells", "must be odd (the element is centred)"));
        }
        Ok(())
    }
}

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

const DESCRIPTORS_MAGIC: &[u8; 8] = b"SALONXD\0";

/// Serialises cell descriptors (`cells × k`, f32) as `SALONXD\0`, u32 k, u32 cells, then the
/// values little-endian (`docs/formats.md`): a map update's inputs, for benchmarks and tests.
pub fn descriptors_to_bytes(descriptors: &[f32], k: usize) -> Vec<u8> {
    let cells = descriptors.len() / k.max(1);
    let mut out = Vec::with_capacity(16 + 4 * descriptors.len());
    out.extend_from_slice(DESCRIPTORS_MAGIC);
    out.extend_from_slice(&(k as u32).to_le_bytes());
    out.extend_from_slice(&(cells as u32).to_le_bytes());
    for v in &descriptors[..cells * k] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Reads what [`descriptors_to_bytes`] wrote: `(k, descriptors)`.
pub fn descriptors_from_bytes(bytes: &[u8]) -> Result<(usize, Vec<f32>)> {
    let what = "cell descriptors";
    let mut r = crate::bytes::Reader::new(bytes, what);
    if r.take(8)? != DESCRIPTORS_MAGIC {
        return Err(CoreError::decode(what, "not a salon descriptor file (bad magic)"));
    }
    let k = r.u32()? as usize;
    let cells = r.u32()? as usize;
    if k == 0 {
        return Err(CoreError::decode(what, "descriptor length 0"));
    }
    let values = cells.checked_mul(k).ok_or_else(|| CoreError::decode(what, "size overflow"))?;
    let descriptors = r.f32_vec(values)?;
    r.finish()?;
    crate::error::check_finite(what, descriptors.iter().map(|&v| v as f64))?;
    Ok((k, descriptors))
}

/// Which of the two GPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Which {
    Cost,
    Speed,
}

/// Conditions (cost speeds, tolerated roughness) remembered per GP: the planner's two cost
/// speeds, the speedmap's R_max and one more.
const CACHED_CONDITIONS: usize = 4;

/// One GP's predictions at one condition for the cells of a map, by the cell's storage index.
/// `valid[key]` says the values were made from the descriptor the cache holds for `key`.
#[derive(Debug)]
struct CacheSlot {
    which: Which,
    condition_bits: u64,
    means: Vec<f64>,
    variances: Vec<f64>,
    valid: Vec<bool>,
    last_used: u64,
}

/// The predictions of one fitted model for the cells of a map, with the descriptor each cell
/// had when they were made: a cell whose descriptor has not changed since is not predicted
/// again. Valid for one fitted model only (a refit makes a new model).
#[derive(Debug, Default)]
struct PredictionCache {
    /// `key_space × k` descriptor bits, shared by every slot.
    descriptors: Vec<u32>,
    slots: Vec<CacheSlot>,
    clock: u64,
}

/// The fast path's projections of one fitted model, by GP and condition: they depend on the
/// model only, so clones share them.
type Projections = Arc<Mutex<Vec<(Which, u64, Arc<Projection>)>>>;

/// The two GPs conditioned on one snapshot of the buffer.
#[derive(Debug)]
pub struct TraversabilityModel {
    k: usize,
    zscore: ZScore,
    cost_gp: ExactGp,
    speed_gp: Option<ExactGp>,
    cost_fast: Option<FastGp>,
    speed_fast: Option<FastGp>,
    projections: Projections,
    cache: Mutex<PredictionCache>,
    pub data_rows: usize,
    pub label_rows: usize,
}

impl Clone for TraversabilityModel {
    /// A clone starts with an empty prediction cache (it may predict on another map); it shares
    /// the projections, which depend on the model only.
    fn clone(&self) -> Self {
        TraversabilityModel {
            k: self.k,
            zscore: self.zscore.clone(),
            cost_gp: self.cost_gp.clone(),
            speed_gp: self.speed_gp.clone(),
            cost_fast: self.cost_fast.clone(),
            speed_fast: self.speed_fast.clone(),
            projections: Arc::clone(&self.projections),
            cache: Mutex::new(PredictionCache::default()),
            data_rows: self.data_rows,
            label_rows: self.label_rows,
        }
    }
}

/// Risk-adjusted costmaps, one per cost speed, and the speedmap once there is a speed GP.
pub type CostsAndSpeed = (Vec<Vec<f64>>, Option<Vec<f64>>);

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
        // The two GPs are independent: one per thread, each fitted and factorised. Then the
        // speed GP's rows go after the cost GP's pivots, and the cost GP takes that order, so
        // that one pass over the kernel rows serves both (`gp_fast::predict_together`).
        let with_speed = data_rows >= maps.min_rows_for_speed;
        let fit_and_factor = |x: &[f64], y: &[f64], cfg: &GpConfig| -> Result<(ExactGp, Option<FastGp>)> {
            let gp = fit_one(x, y, cfg)?;
            let fast = if cfg.fast { Some(FastGp::new(&gp, cfg, &[])?) } else { None };
            Ok((gp, fast))
        };
        let (cost_part, speed_part) = rayon::join(
            || fit_and_factor(&cost_x, &cost_y, cost),
            || if with_speed { fit_and_factor(&speed_x, &speed_y, speed).map(Some) } else { Ok(None) },
        );
        let (cost_gp, mut cost_fast) = cost_part?;
        let (speed_gp, mut speed_fast) = speed_part?.map_or((None, None), |(gp, fast)| (Some(gp), fast));
        if let Some(fast) = speed_fast.as_mut() {
            fast.put_first(cost_fast.as_ref().map_or(&[][..], |c| c.pivots()));
            if let Some(c) = cost_fast.as_mut() {
                c.share_order_of(fast)?;
            }
        }
        Ok(Some(TraversabilityModel {
            k,
            zscore,
            cost_gp,
            speed_gp,
            cost_fast,
            speed_fast,
            projections: Projections::default(),
            cache: Mutex::new(PredictionCache::default()),
            data_rows,
            label_rows: buffer.label_count(),
        }))
    }

    pub fn has_speed_model(&self) -> bool {
        self.speed_gp.is_some()
    }

    /// The fast path's factorisations (cost GP, speed GP), when configured: for reports.
    pub fn fast_ranks(&self) -> (Option<usize>, Option<usize>) {
        (self.cost_fast.as_ref().map(FastGp::rank), self.speed_fast.as_ref().map(FastGp::rank))
    }

    /// Makes the fast path's projections for the cost GP at `cost_speeds_mps` and the speed
    /// GP at `r_max` now (in parallel), so that the map updates after a refit do not: the
    /// refit's part of the work, which the first update would otherwise do.
    pub fn prepare(&self, cost_speeds_mps: &[f64], r_max: f64) -> Result<()> {
        crate::error::check_finite("GP condition", cost_speeds_mps.iter().copied().chain([r_max]))?;
        // The speed GP's projection first: it is the largest (its rank is about twice the
        // cost GP's), and rayon's split of the list then gives it a thread of its own while
        // the other thread makes the cost GP's.
        let mut wanted: Vec<(Which, f64)> = vec![];
        if self.speed_gp.is_some() {
            wanted.push((Which::Speed, r_max));
        }
        wanted.extend(cost_speeds_mps.iter().map(|&s| (Which::Cost, s)));
        wanted.par_iter().for_each(|&(which, c)| {
            self.projection(which, c);
        });
        Ok(())
    }

    /// The fast path's projection of one GP at a condition (raw units), made once per model.
    fn projection(&self, which: Which, condition: f64) -> Option<Arc<Projection>> {
        let (_, fast, column) = self.parts(which)?;
        let fast = fast?;
        let bits = condition.to_bits();
        let find = |list: &[(Which, u64, Arc<Projection>)]| {
            list.iter().find(|(w, b, _)| *w == which && *b == bits).map(|(_, _, p)| Arc::clone(p))
        };
        if let Some(p) = find(&self.projections.lock().unwrap_or_else(|e| e.into_inner())) {
            return Some(p);
        }
        // Made outside the lock (it takes milliseconds); a race makes the same value twice.
        let made = Arc::new(fast.projection(self.zscore.apply(column, condition)));
        let mut list = self.projections.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = find(&list) {
            return Some(p);
        }
        // Keep the planner's few conditions; a caller sweeping speeds must not grow it forever.
        if list.len() >= 4 * CACHED_CONDITIONS {
            list.remove(0);
        }
        list.push((which, bits, Arc::clone(&made)));
        Some(made)
    }

    /// Takes over the prediction cache's memory from the model this one replaces, every entry
    /// invalid (they belong to the old model): a refit then does not pay for fresh pages.
    pub fn reuse_cache_of(&self, old: &TraversabilityModel) {
        let mut theirs = old.cache.lock().unwrap_or_else(|e| e.into_inner());
        let mut mine = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if mine.slots.is_empty() {
            mine.slots = std::mem::take(&mut theirs.slots);
            mine.slots.iter_mut().for_each(|slot| slot.valid.fill(false));
            mine.descriptors = std::mem::take(&mut theirs.descriptors);
        }
    }

    fn check_descriptors(&self, descriptors: &[f32]) -> Result<()> {
        if !descriptors.len().is_multiple_of(self.k) {
            return Err(CoreError::Dimension {
                what: "descriptors (multiple of k)".into(),
                expected: self.k,
                got: descriptors.len(),
            });
        }
        Ok(())
    }

    fn inputs(&self, descriptors: &[f32], last: f64, last_column: usize) -> Result<Vec<f64>> {
        self.check_descriptors(descriptors)?;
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

    fn parts(&self, which: Which) -> Option<(&ExactGp, Option<&FastGp>, usize)> {
        match which {
            Which::Cost => Some((&self.cost_gp, self.cost_fast.as_ref(), self.k)),
            Which::Speed => self.speed_gp.as_ref().map(|gp| (gp, self.speed_fast.as_ref(), self.k + 1)),
        }
    }

    /// Z-scored means and variances at `descriptors`, for each request (a GP and its
    /// conditions in raw units: m/s for the cost GP, roughness for the speed GP):
    /// `out[request][condition]`. With `keys` (each cell's storage index, all below
    /// `key_space`), cells whose descriptor is unchanged since the last call at the same
    /// condition are taken from the cache; the others are predicted for every request at once.
    fn predict(
        &self,
        requests: &[(Which, &[f64])],
        descriptors: &[f32],
        keys: Option<(&[usize], usize)>,
    ) -> Result<Vec<Predictions>> {
        self.check_descriptors(descriptors)?;
        // Every cell of a map on each update: a plain pass first (it vectorises), and the
        // index-naming check only when it finds a bad value.
        if !descriptors.iter().fold(true, |ok, v| ok & v.is_finite()) {
            crate::error::check_finite("GP descriptors", descriptors.iter().map(|&v| v as f64))?;
        }
        for (which, conditions) in requests {
            crate::error::check_finite("GP condition", conditions.iter().copied())?;
            if self.parts(*which).is_none() {
                return Err(CoreError::Empty("no speed GP yet".into()));
            }
        }
        let k = self.k;
        let cells = descriptors.len() / k;
        let Some((keys, key_space)) = keys else {
            return self.compute(requests, descriptors);
        };
        if keys.len() != cells || keys.iter().any(|&key| key >= key_space) {
            return Err(CoreError::Dimension { what: "cell keys".into(), expected: cells, got: keys.len() });
        }
        let mut guard = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let cache = &mut *guard;
        if cache.descriptors.len() != key_space * k {
            // Another map size: nothing stored applies.
            cache.descriptors = vec![0; key_space * k];
            cache.slots.iter_mut().for_each(|slot| slot.valid.clear());
        }
        cache.clock += 1;
        let clock = cache.clock;
        // One slot per (GP, condition): found, or made (evicting the least recently used).
        let mut slot_of = vec![];
        for &(which, conditions) in requests {
            for &c in conditions {
                let bits = c.to_bits();
                let found = cache.slots.iter().position(|s| s.which == which && s.condition_bits == bits);
                let index = match found {
                    Some(i) => i,
                    None if cache.slots.len() < CACHED_CONDITIONS * 2 => {
                        cache.slots.push(CacheSlot {
                            which,
                            condition_bits: bits,
                            means: vec![],
                            variances: vec![],
                            valid: vec![],
                            last_used: clock,
                        });
                        cache.slots.len() - 1
                    }
                    None => {
                        let used = |i: usize| if slot_of.contains(&i) { u64::MAX } else { cache.slots[i].last_used };
                        let oldest = (0..cache.slots.len()).min_by_key(|&i| used(i)).unwrap_or(0);
                        let slot = &mut cache.slots[oldest];
                        (slot.which, slot.condition_bits) = (which, bits);
                        slot.valid.fill(false);
                        oldest
                    }
                };
                let slot = &mut cache.slots[index];
                slot.last_used = clock;
                if slot.valid.len() != key_space {
                    slot.means = vec![0.0; key_space];
                    slot.variances = vec![0.0; key_space];
                    slot.valid = vec![false; key_space];
                }
                slot_of.push(index);
            }
        }
        // A cell is predicted again when its descriptor changed or a requested slot lacks it.
        let same_descriptor = |stored: &[u32], key: usize, d: &[f32]| {
            stored[key * k..(key + 1) * k].iter().zip(d).all(|(&a, b)| a == b.to_bits())
        };
        let stale: Vec<bool> = descriptors
            .par_chunks_exact(k)
            .zip(keys.par_iter())
            .with_min_len(1024)
            .map(|(d, &key)| {
                !same_descriptor(&cache.descriptors, key, d) || slot_of.iter().any(|&s| !cache.slots[s].valid[key])
            })
            .collect();
        let todo: Vec<usize> = (0..cells).filter(|&c| stale[c]).collect();
        if !todo.is_empty() {
            let fresh = if todo.len() == cells {
                self.compute(requests, descriptors)?
            } else {
                let mut subset = Vec::with_capacity(todo.len() * k);
                for &c in &todo {
                    subset.extend_from_slice(&descriptors[c * k..(c + 1) * k]);
                }
                self.compute(requests, &subset)?
            };
            // A changed descriptor makes the slots not asked for now stale at that cell.
            for &c in &todo {
                let (key, d) = (keys[c], &descriptors[c * k..(c + 1) * k]);
                if !same_descriptor(&cache.descriptors, key, d) {
                    for (dst, v) in cache.descriptors[key * k..(key + 1) * k].iter_mut().zip(d) {
                        *dst = v.to_bits();
                    }
                    for (s, slot) in cache.slots.iter_mut().enumerate() {
                        if !slot_of.contains(&s) && slot.valid.len() == key_space {
                            slot.valid[key] = false;
                        }
                    }
                }
            }
            for (&s, (means, vars)) in slot_of.iter().zip(fresh.into_iter().flatten()) {
                let slot = &mut cache.slots[s];
                for (t, &c) in todo.iter().enumerate() {
                    let key = keys[c];
                    (slot.means[key], slot.variances[key]) = (means[t], vars[t]);
                    slot.valid[key] = true;
                }
            }
        }
        let mut slots = slot_of.iter();
        Ok(requests
            .iter()
            .map(|(_, conditions)| {
                conditions
                    .iter()
                    .filter_map(|_| slots.next())
                    .map(|&s| {
                        let slot = &cache.slots[s];
                        let means = keys.par_iter().map(|&key| slot.means[key]).collect();
                        let variances = keys.par_iter().map(|&key| slot.variances[key]).collect();
                        (means, variances)
                    })
                    .collect()
            })
            .collect())
    }

    /// The fast or the exact predictions, without a cache: the requests whose GP has a fast
    /// path together (one pass over the kernel rows), the others exactly.
    fn compute(&self, requests: &[(Which, &[f64])], descriptors: &[f32]) -> Result<Vec<Predictions>> {
        let mut out: Vec<Option<Predictions>> = vec![None; requests.len()];
        let mut fast_parts = vec![];
        for (r, &(which, conditions)) in requests.iter().enumerate() {
            let Some((gp, fast, column)) = self.parts(which) else {
                return Err(CoreError::Empty("no speed GP yet".into()));
            };
            match fast {
                Some(fast) => {
                    let projections: Vec<Arc<Projection>> =
                        conditions.iter().filter_map(|&c| self.projection(which, c)).collect();
                    fast_parts.push((r, fast, projections));
                }
                None => {
                    let exact: Result<Predictions> =
                        conditions.iter().map(|&c| gp.predict(&self.inputs(descriptors, c, column)?)).collect();
                    out[r] = Some(exact?);
                }
            }
        }
        if !fast_parts.is_empty() {
            let z: Vec<f32> = descriptors
                .chunks_exact(self.k)
                .flat_map(|d| d.iter().enumerate().map(|(c, &v)| self.zscore.apply(c, v as f64) as f32))
                .collect();
            let refs: Vec<Vec<&Projection>> =
                fast_parts.iter().map(|(_, _, p)| p.iter().map(|p| &**p).collect()).collect();
            let parts: Vec<(&FastGp, &[&Projection])> =
                fast_parts.iter().zip(&refs).map(|((_, fast, _), p)| (*fast, p.as_slice())).collect();
            for ((r, _, _), predictions) in fast_parts.iter().zip(gp_fast::predict_together(&parts, &z)?) {
                out[*r] = Some(predictions);
            }
        }
        out.into_iter().map(|o| o.ok_or_else(|| CoreError::Empty("a GP prediction is missing".into()))).collect()
    }

    fn risk_adjusted(
        &self,
        predictions: Vec<(Vec<f64>, Vec<f64>)>,
        column: usize,
        alpha: f64,
        form: CvarForm,
    ) -> Vec<Vec<f64>> {
        let factor = cvar_factor(alpha);
        predictions
            .into_iter()
            .map(|(m, v)| {
                m.par_iter()
                    .zip(&v)
                    .with_min_len(1024)
                    .map(|(&m, &v)| self.zscore.invert(column, cvar_with_factor(m, v, factor, form)))
                    .collect()
            })
            .collect()
    }

    /// Risk-adjusted roughness of each descriptor at `speed_mps`: mean and (z-scored) variance
    /// through CVaR at `alpha`, then back to roughness units.
    pub fn cost(&self, descriptors: &[f32], speed_mps: f64, alpha: f64, form: CvarForm) -> Result<Vec<f64>> {
        let p = self.predict(&[(Which::Cost, &[speed_mps])], descriptors, None)?.remove(0);
        Ok(self.risk_adjusted(p, self.k + 1, alpha, form).remove(0))
    }

    /// [`cost`](Self::cost) at several speeds at once (the kernel rows are shared), with the
    /// cache when `keys` names each cell's storage index.
    pub fn costs(
        &self,
        descriptors: &[f32],
        speeds_mps: &[f64],
        alpha: f64,
        form: CvarForm,
        keys: Option<(&[usize], usize)>,
    ) -> Result<Vec<Vec<f64>>> {
        let p = self.predict(&[(Which::Cost, speeds_mps)], descriptors, keys)?.remove(0);
        Ok(self.risk_adjusted(p, self.k + 1, alpha, form))
    }

    /// Risk-adjusted speed at roughness `r_max` (upper tail: larger α_S is more optimistic).
    pub fn speed(&self, descriptors: &[f32], r_max: f64, alpha: f64, form: CvarForm) -> Result<Option<Vec<f64>>> {
        self.speed_keyed(descriptors, r_max, alpha, form, None)
    }

    /// [`speed`](Self::speed) with the cache when `keys` names each cell's storage index.
    pub fn speed_keyed(
        &self,
        descriptors: &[f32],
        r_max: f64,
        alpha: f64,
        form: CvarForm,
        keys: Option<(&[usize], usize)>,
    ) -> Result<Option<Vec<f64>>> {
        if self.speed_gp.is_none() {
            return Ok(None);
        }
        let p = self.predict(&[(Which::Speed, &[r_max])], descriptors, keys)?.remove(0);
        Ok(Some(self.risk_adjusted(p, self.k, alpha, form).remove(0)))
    }

    /// [`costs`](Self::costs) and [`speed_keyed`](Self::speed_keyed) in one pass over the
    /// kernel rows: the costs at `speeds_mps` (CVaR at `cost_alpha`) and, once there is a
    /// speed GP, the speed at `r_max` (CVaR at `speed_alpha`).
    #[allow(clippy::too_many_arguments)]
    pub fn costs_and_speed(
        &self,
        descriptors: &[f32],
        speeds_mps: &[f64],
        cost_alpha: f64,
        r_max: f64,
        speed_alpha: f64,
        form: CvarForm,
        keys: Option<(&[usize], usize)>,
    ) -> Result<CostsAndSpeed> {
        let r_max = [r_max];
        let mut requests: Vec<(Which, &[f64])> = vec![(Which::Cost, speeds_mps)];
        if self.speed_gp.is_some() {
            requests.push((Which::Speed, &r_max));
        }
        let mut p = self.predict(&requests, descriptors, keys)?.into_iter();
        let costs = self.risk_adjusted(p.next().unwrap_or_default(), self.k + 1, cost_alpha, form);
        let speed = p.next().map(|s| self.risk_adjusted(s, self.k, speed_alpha, form).remove(0));
        Ok((costs, speed))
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
    /// Costmaps at further speeds, when asked for ([`predict_maps_at`]): (speed, costmap).
    pub costs_at: Vec<(f64, Vec<f32>)>,
    pub speed_mps: Vec<f32>,
    pub ood: Vec<bool>,
    /// Cells lethal for a tall obstacle ([`MapsConfig::obstacle_step_m`]); their costs are
    /// `lethal_cost`, as OOD cells' are.
    pub obstacle: Vec<bool>,
    pub known: Vec<bool>,
    /// The α_S the speedmap was computed with.
    pub alpha_s: f64,
    /// The speed the costmap is conditioned on.
    pub cost_speed_mps: f64,
}

impl Maps {
    /// Whether a cell is lethal by a mask, whatever its cost: out of distribution, or a tall
    /// obstacle.
    pub fn masked_lethal(&self, idx: usize) -> bool {
        self.ood[idx] || self.obstacle[idx]
    }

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
    predict_maps_at(bev, model, &[cost_speed_mps], alpha_s, maps, ood)
}

/// As [`predict_maps`], with the costmap at `cost_speeds_mps[0]` and, in
/// [`Maps::costs_at`], at each further speed (one evaluation of the kernel serves all).
/// Cells whose descriptor is unchanged since the model's last prediction at a speed are not
/// predicted again.
pub fn predict_maps_at(
    bev: &BevMap,
    model: Option<&TraversabilityModel>,
    cost_speeds_mps: &[f64],
    alpha_s: f64,
    maps: &MapsConfig,
    ood: &OodConfig,
) -> Result<Maps> {
    let Some(&cost_speed_mps) = cost_speeds_mps.first() else {
        return Err(CoreError::Empty("predict_maps_at needs at least one cost speed".into()));
    };
    let grid = bev.grid();
    let size = grid.size();
    let k = bev.descriptor_len();
    let cells = grid.cell_count();
    let known_layer = grid
        .layer_index(crate::bev::KNOWN_LAYER)
        .ok_or_else(|| CoreError::Empty("BEV map lacks its known layer".into()))?;
    // Map order from the circular storage, row by row in parallel; each row is at most two
    // contiguous runs of the storage.
    let nx = size[0];
    let mut descriptors = vec![0.0f32; cells * k];
    let mut known = vec![false; cells];
    let mut storage = vec![0usize; cells];
    let (mut top, mut bottom) = (vec![0.0f32; cells], vec![0.0f32; cells]);
    let layers: Vec<&[f32]> = (0..k).map(|c| grid.raw(c)).collect();
    let known_raw = grid.raw(known_layer);
    let height_layer =
        |name: &str| grid.layer_index(name).ok_or_else(|| CoreError::Empty(format!("BEV map lacks its {name} layer")));
    let (top_raw, bottom_raw) =
        (grid.raw(height_layer(crate::bev::TOP_LAYER)?), grid.raw(height_layer(crate::bev::BOTTOM_LAYER)?));
    descriptors
        .par_chunks_mut(nx * k)
        .zip(known.par_chunks_mut(nx))
        .zip(storage.par_chunks_mut(nx))
        .zip(top.par_chunks_mut(nx).zip(bottom.par_chunks_mut(nx)))
        .enumerate()
        .for_each(|(j, (((row_descriptors, row_known), row_storage), (row_top, row_bottom)))| {
            let positions = grid.buffer_row(j).into_iter().flat_map(|(start, len)| start..start + len);
            for (i, b) in positions.enumerate() {
                row_storage[i] = b;
                row_known[i] = known_raw[b] > 0.5;
                (row_top[i], row_bottom[i]) = (top_raw[b], bottom_raw[b]);
                for (c, layer) in layers.iter().enumerate() {
                    row_descriptors[i * k + c] = layer[b];
                }
            }
        });
    let known_idx: Vec<usize> = (0..cells).filter(|&idx| known[idx]).collect();
    let keys: Vec<usize> = known_idx.par_iter().map(|&idx| storage[idx]).collect();
    let mut known_desc = vec![0.0f32; known_idx.len() * k];
    known_desc.par_chunks_mut(k.max(1)).zip(&known_idx).with_min_len(1024).for_each(|(out, &idx)| {
        out.copy_from_slice(&descriptors[idx * k..(idx + 1) * k]);
    });

    let n_costs = cost_speeds_mps.len();
    let mut costs = vec![vec![maps.unknown_cost as f32; cells]; n_costs];
    let mut speed = vec![maps.unknown_speed_mps as f32; cells];
    if let Some(model) = model {
        let keyed = Some((keys.as_slice(), cells));
        let (c, s) = model.costs_and_speed(
            &known_desc,
            cost_speeds_mps,
            maps.cost_alpha,
            maps.r_max,
            alpha_s,
            maps.cvar_form,
            keyed,
        )?;
        // A non-finite prediction is treated as unknown (the reference writes 0, i.e. free).
        let finite_or = |v: f64, unknown: f64| if v.is_finite() { v as f32 } else { unknown as f32 };
        costs.par_iter_mut().zip(&c).for_each(|(map, predicted)| {
            for (&idx, &v) in known_idx.iter().zip(predicted) {
                map[idx] = maps.written_cost(finite_or(maps.cost_scale * v, maps.unknown_cost));
            }
        });
        match &s {
            Some(s) => known_idx.iter().zip(s).for_each(|(&idx, &v)| speed[idx] = finite_or(v, maps.unknown_speed_mps)),
            None => known_idx.iter().for_each(|&idx| speed[idx] = maps.warmup_speed_mps as f32),
        }
        if maps.maxpool_speedmap && model.has_speed_model() {
            speed = maxpool_known(&speed, &known, size);
        }
    }
    let ood_cells = ood_mask(&descriptors, k, &known, size, ood);
    let obstacle = if maps.obstacle_step_m > 0.0 {
        obstacle_mask(&top, &bottom, &known, size, maps.obstacle_step_m, maps.obstacle_neighbourhood_cells)
    } else {
        vec![false; cells]
    };
    let lethal = |idx: usize| ood_cells[idx] || obstacle[idx];
    costs.par_iter_mut().for_each(|map| {
        map.par_chunks_mut(nx).enumerate().for_each(|(j, row)| {
            for (i, v) in row.iter_mut().enumerate() {
                if lethal(j * nx + i) {
                    *v = maps.lethal_cost as f32;
                }
            }
        })
    });
    let top_speed = maps.max_velocity_mps as f32;
    speed.par_iter_mut().with_min_len(4096).for_each(|v| *v = v.clamp(0.0, top_speed));
    let mut costs = costs.into_iter();
    let cost = costs.next().unwrap_or_default();
    Ok(Maps {
        size,
        resolution_m: grid.resolution_m(),
        origin_m: grid.origin_m(),
        cost,
        costs_at: cost_speeds_mps[1..].iter().copied().zip(costs).collect(),
        speed_mps: speed,
        ood: ood_cells,
        obstacle,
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

    /// The window by its definition: every in-map cell of the square around each cell.
    fn brute_window<T: Copy>(size: [usize; 2], r: usize, cell: [usize; 2], get: impl Fn(usize) -> T) -> Vec<T> {
        let [nx, ny] = size;
        let mut out = vec![];
        for y in cell[1].saturating_sub(r)..=(cell[1] + r).min(ny - 1) {
            for x in cell[0].saturating_sub(r)..=(cell[0] + r).min(nx - 1) {
                out.push(get(y * nx + x));
            }
        }
        out
    }

    #[test]
    fn the_separable_passes_match_the_windows_by_definition() {
        let mut rng = crate::rng::SeededRng::new(3);
        for (size, kernel) in [([17, 9], 3), ([5, 23], 5), ([1, 6], 3), ([12, 12], 7)] {
            let cells = size[0] * size[1];
            let mask: Vec<bool> = (0..cells).map(|_| rng.uniform() < 0.6).collect();
            let values: Vec<f32> = (0..cells).map(|_| rng.uniform() as f32).collect();
            let known: Vec<bool> = (0..cells).map(|_| rng.uniform() < 0.7).collect();
            let (eroded, dilated) = (morphology(&mask, size, kernel, true), morphology(&mask, size, kernel, false));
            let pooled = maxpool_known(&values, &known, size);
            for j in 0..size[1] {
                for i in 0..size[0] {
                    let idx = j * size[0] + i;
                    let window = brute_window(size, kernel / 2, [i, j], |c| mask[c]);
                    assert_eq!(eroded[idx], window.iter().all(|&v| v), "erosion at {i},{j}");
                    assert_eq!(dilated[idx], window.iter().any(|&v| v), "dilation at {i},{j}");
                    let near = brute_window(size, 1, [i, j], |c| (known[c], values[c]));
                    let expected = if known[idx] {
                        near.iter().filter(|(k, _)| *k).map(|&(_, v)| v).fold(f32::NEG_INFINITY, f32::max)
                    } else {
                        values[idx]
                    };
                    assert_eq!(pooled[idx], expected, "max-pool at {i},{j}");
                }
            }
        }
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

    #[test]
    fn a_post_is_an_obstacle_and_a_bank_of_grass_is_not() {
        let lethal = |m: &[bool]| m.iter().enumerate().filter(|(_, &x)| x).map(|(i, _)| i).collect::<Vec<_>>();
        // 5 × 3 cells on flat ground (bottom 0): a 3 m post in the middle, a 1.2 m bank of tall
        // grass on the left, a 2.5 m point in an unknown cell on the right.
        let size = [5, 3];
        let mut top = vec![0.1f32; 15];
        let bottom = vec![0.0f32; 15];
        let mut known = vec![true; 15];
        top[7] = 3.0;
        top[5] = 1.2;
        top[9] = 2.5;
        known[9] = false;
        assert_eq!(lethal(&obstacle_mask(&top, &bottom, &known, size, 2.0, 1)), vec![7]);
        // The ground is the lowest point around: a cell on a 2.5 m shelf is not an obstacle
        // against itself alone, but is against its neighbours' lower ground.
        let shelf_bottom: Vec<f32> = (0..15).map(|i| if i == 2 { 2.5 } else { 0.0 }).collect();
        let shelf_top: Vec<f32> = (0..15).map(|i| if i == 2 { 2.6 } else { 0.1 }).collect();
        assert!(lethal(&obstacle_mask(&shelf_top, &shelf_bottom, &known, size, 2.0, 0)).is_empty());
        assert_eq!(lethal(&obstacle_mask(&shelf_top, &shelf_bottom, &known, size, 2.0, 1)), vec![2]);
        // A step of 0 turns the mask off (the paper).
        assert!(lethal(&obstacle_mask(&top, &bottom, &known, size, 0.0, 1)).is_empty());
    }

    #[test]
    fn the_maps_make_a_tall_obstacle_lethal_unless_turned_off() {
        use crate::bev::{FusionConfig, MapConfig};
        let map = MapConfig { resolution_m: 1.0, length_m: 5.0 };
        let mut bev = BevMap::new(&map, &FusionConfig::default(), 2, [0.0, 0.0]).unwrap();
        // Ground points in every cell, and a trunk 4 m tall in the cell at (0.5, 0.5).
        let mut points = vec![];
        for j in -2..3 {
            for i in -2..3 {
                points.push([i as f64 + 0.5, j as f64 + 0.5, 0.0]);
            }
        }
        points.extend([[0.5, 0.5, 1.0], [0.5, 0.5, 4.0]]);
        let descriptors = vec![5.0f32; points.len() * 2];
        bev.fuse(0.0, &points, &descriptors, 0.0).unwrap();
        let config = MapsConfig::default();
        let maps = predict_maps(&bev, None, 1.0, 0.0, &config, &OodConfig::default()).unwrap();
        let trunk = maps.index(maps.cell_of([0.5, 0.5]).unwrap());
        assert_eq!(maps.obstacle.iter().filter(|&&x| x).count(), 1);
        assert!(maps.obstacle[trunk] && maps.cost[trunk] == config.lethal_cost as f32);
        let off = MapsConfig { obstacle_step_m: 0.0, ..config.clone() };
        let maps = predict_maps(&bev, None, 1.0, 0.0, &off, &OodConfig::default()).unwrap();
        assert!(!maps.obstacle[trunk] && maps.cost[trunk] == off.unknown_cost as f32);
    }

    #[test]
    fn negative_costs_are_written_as_zero_unless_asked_to_keep_them() {
        let clamped = MapsConfig::default();
        assert_eq!((clamped.written_cost(-0.3), clamped.written_cost(0.4)), (0.0, 0.4));
        let kept = MapsConfig { clamp_negative_cost: false, ..MapsConfig::default() };
        assert_eq!(kept.written_cost(-0.3), -0.3);
    }
}
