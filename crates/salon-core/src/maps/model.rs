//! The two-GP traversability model: the cost GP p(R | O, S) and the speed GP p(S | O, R), with the
//! predictions cached per cell and condition.

use super::config::MapsConfig;
use crate::buffer::ExperienceBuffer;
use crate::error::{CoreError, Result};
use crate::gp::{ExactGp, GpConfig, Hyperparameters, ZScore};
use crate::gp_low_rank::{self, FastGp, Predictions, Projection};
use crate::risk::{cvar_factor, cvar_with_factor, CvarForm};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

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
        // that one pass over the kernel rows serves both (`gp_low_rank::predict_together`).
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
            for ((r, _, _), predictions) in fast_parts.iter().zip(gp_low_rank::predict_together(&parts, &z)?) {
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
