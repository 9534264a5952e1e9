//! The codebook: k-means centres fitted on sampled pixel features, and the
//! per-pixel descriptor `d[k] = ‖f − F_k‖₁` (the paper's "VLAD" reduction;
//! reference §2.3 — it is a distance vector, not residual aggregation).
//!
//! Lower descriptor entries mean "closer to that cluster". The class of a
//! descriptor is its argmin, which the experience buffer balances over.

use crate::error::{CoreError, Result};
use crate::rng::SeededRng;
use crate::vecmath::{l1_distance, l2_norm, squared_l2_distance};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How points are compared while clustering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KMeansMetric {
    /// Squared Euclidean distance (scikit-learn's KMeans).
    Euclidean,
    /// Points L2-normalised, assigned by largest cosine similarity; centres are
    /// the plain means of their unit members (what the reference stores).
    Cosine,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KMeansConfig {
    /// Number of centres (the descriptor length). Reference: 8.
    pub k: usize,
    pub metric: KMeansMetric,
    /// Lloyd iterations per restart at most. Reference library default: 100.
    pub max_iterations: usize,
    /// Stop when the summed squared centre shift falls below
    /// `tolerance × mean per-feature variance` (scikit-learn's rule).
    pub tolerance: f64,
    /// Independent k-means++ restarts; the lowest inertia wins.
    pub restarts: usize,
    pub seed: u64,
    /// L2-normalise each feature before computing its descriptor (reference: yes).
    pub normalise_features: bool,
}

impl Default for KMeansConfig {
    fn default() -> Self {
        KMeansConfig {
            k: 8,
            metric: KMeansMetric::Euclidean,
            max_iterations: 100,
            tolerance: 1e-4,
            restarts: 3,
            seed: 0,
            normalise_features: false,
        }
    }
}

impl KMeansConfig {
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 {
            return Err(CoreError::config("codebook.k", "must be at least 1"));
        }
        if self.max_iterations == 0 {
            return Err(CoreError::config("codebook.max_iterations", "must be at least 1"));
        }
        if self.restarts == 0 {
            return Err(CoreError::config("codebook.restarts", "must be at least 1"));
        }
        if !(self.tolerance >= 0.0 && self.tolerance.is_finite()) {
            return Err(CoreError::config("codebook.tolerance", "must be a finite number ≥ 0"));
        }
        Ok(())
    }
}

/// Fitted centres plus what is needed to compute descriptors consistently.
#[derive(Debug, Clone, PartialEq)]
pub struct Codebook {
    /// `k × dim`, row-major.
    pub centres: Vec<f32>,
    pub k: usize,
    pub dim: usize,
    pub metric: KMeansMetric,
    pub normalise_features: bool,
    /// Free text recorded by whoever fitted it (backbone name and settings), so
    /// that a codebook is never silently used with features of another kind.
    pub metadata: String,
    /// Sum of squared Euclidean distances of the fitting points to their centre.
    pub inertia: f64,
    pub iterations: usize,
}

/// Rows are processed in fixed blocks so that partial sums, and therefore the
/// result, do not depend on how many threads rayon uses.
const BLOCK: usize = 1024;

fn normalised_copy(points: &[f32], dim: usize) -> Vec<f32> {
    let mut out = points.to_vec();
    for row in out.chunks_exact_mut(dim) {
        let n = l2_norm(row);
        if n > 0.0 {
            row.iter_mut().for_each(|x| *x /= n);
        }
    }
    out
}

/// Nearest centre under `metric` for one point (points already normalised in cosine mode).
fn nearest(point: &[f32], centres: &[f32], dim: usize, metric: KMeansMetric) -> (usize, f32) {
    let mut best = (0usize, f32::INFINITY);
    for (c, centre) in centres.chunks_exact(dim).enumerate() {
        let d = match metric {
            KMeansMetric::Euclidean => squared_l2_distance(point, centre),
            KMeansMetric::Cosine => {
                let n = l2_norm(centre);
                let dot: f32 = point.iter().zip(centre).map(|(a, b)| a * b).sum();
                if n > 0.0 {
                    1.0 - dot / n
                } else {
                    1.0
                }
            }
        };
        if d < best.1 {
            best = (c, d);
        }
    }
    best
}

fn assign(points: &[f32], centres: &[f32], dim: usize, metric: KMeansMetric) -> Vec<(usize, f32)> {
    points
        .par_chunks(BLOCK * dim)
        .flat_map_iter(|block| block.chunks_exact(dim).map(|p| nearest(p, centres, dim, metric)).collect::<Vec<_>>())
        .collect()
}

fn inertia_of(points: &[f32], centres: &[f32], dim: usize) -> f64 {
    let partial: Vec<f64> = points
        .par_chunks(BLOCK * dim)
        .map(|block| {
            block.chunks_exact(dim).map(|p| nearest(p, centres, dim, KMeansMetric::Euclidean).1 as f64).sum::<f64>()
        })
        .collect();
    partial.iter().sum()
}

/// Greedy k-means++ seeding (Arthur & Vassilvitskii, with scikit-learn's
/// 2 + ln k local trials per centre).
fn kmeans_plus_plus(points: &[f32], dim: usize, k: usize, rng: &mut SeededRng) -> Vec<f32> {
    let n = points.len() / dim;
    let trials = 2 + (k as f64).ln().floor() as usize;
    let mut centres = Vec::with_capacity(k * dim);
    let first = rng.below(n);
    centres.extend_from_slice(&points[first * dim..(first + 1) * dim]);
    let mut closest: Vec<f32> = points.par_chunks(dim).map(|p| squared_l2_distance(p, &centres[..dim])).collect();
    for _ in 1..k {
        let total: f64 = closest.iter().map(|&d| d as f64).sum();
        let mut best: Option<(f64, Vec<f32>, usize)> = None;
        for _ in 0..trials {
            let candidate = if total > 0.0 {
                let target = rng.uniform() * total;
                let mut acc = 0.0;
                let mut chosen = n - 1;
                for (i, &d) in closest.iter().enumerate() {
                    acc += d as f64;
                    if acc > target {
                        chosen = i;
                        break;
                    }
                }
                chosen
            } else {
                rng.below(n)
            };
            let c = &points[candidate * dim..(candidate + 1) * dim];
            let updated: Vec<f32> = points
                .par_chunks(dim)
                .zip(closest.par_iter())
                .map(|(p, &d)| d.min(squared_l2_distance(p, c)))
                .collect();
            let potential: f64 = updated.iter().map(|&d| d as f64).sum();
            if best.as_ref().is_none_or(|b| potential < b.0) {
                best = Some((potential, updated, candidate));
            }
        }
        if let Some((_, updated, chosen)) = best {
            centres.extend_from_slice(&points[chosen * dim..(chosen + 1) * dim]);
            closest = updated;
        }
    }
    centres
}

fn mean_feature_variance(points: &[f32], dim: usize) -> f64 {
    let n = (points.len() / dim) as f64;
    let mut mean = vec![0.0f64; dim];
    for row in points.chunks_exact(dim) {
        for (m, &x) in mean.iter_mut().zip(row) {
            *m += x as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = 0.0;
    for row in points.chunks_exact(dim) {
        for (m, &x) in mean.iter().zip(row) {
            var += (x as f64 - m).powi(2);
        }
    }
    var / (n * dim as f64)
}

fn lloyd(
    points: &[f32],
    dim: usize,
    mut centres: Vec<f32>,
    config: &KMeansConfig,
    tolerance: f64,
) -> (Vec<f32>, usize) {
    let k = config.k;
    let mut iterations = 0;
    for _ in 0..config.max_iterations {
        iterations += 1;
        let labels = assign(points, &centres, dim, config.metric);
        let mut sums = vec![0.0f64; k * dim];
        let mut counts = vec![0usize; k];
        for (p, &(c, _)) in points.chunks_exact(dim).zip(&labels) {
            counts[c] += 1;
            for (s, &x) in sums[c * dim..(c + 1) * dim].iter_mut().zip(p) {
                *s += x as f64;
            }
        }
        let mut new_centres = vec![0.0f32; k * dim];
        for c in 0..k {
            if counts[c] == 0 {
                // Re-seed an empty cluster at the point farthest from its centre.
                let far = labels
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1).then(b.0.cmp(&a.0)))
                    .map_or(0, |(i, _)| i);
                new_centres[c * dim..(c + 1) * dim].copy_from_slice(&points[far * dim..(far + 1) * dim]);
            } else {
                for d in 0..dim {
                    new_centres[c * dim + d] = (sums[c * dim + d] / counts[c] as f64) as f32;
                }
            }
        }
        let shift: f64 = centres.iter().zip(&new_centres).map(|(a, b)| ((a - b) as f64).powi(2)).sum();
        centres = new_centres;
        if shift <= tolerance {
            break;
        }
    }
    (centres, iterations)
}

impl Codebook {
    /// Fits `config.k` centres to `points` (`n × dim`, row-major).
    pub fn fit(points: &[f32], dim: usize, config: &KMeansConfig, metadata: &str) -> Result<Codebook> {
        config.validate()?;
        if dim == 0 || !points.len().is_multiple_of(dim) {
            return Err(CoreError::Dimension {
                what: "k-means points (length must be a multiple of dim)".into(),
                expected: dim,
                got: points.len(),
            });
        }
        let n = points.len() / dim;
        if n < config.k {
            return Err(CoreError::TooShort { what: "k-means".into(), needed: config.k, got: n });
        }
        crate::error::check_finite("k-means points", points.iter().map(|&x| x as f64))?;
        let data = match config.metric {
            KMeansMetric::Euclidean => points.to_vec(),
            KMeansMetric::Cosine => normalised_copy(points, dim),
        };
        let tolerance = config.tolerance * mean_feature_variance(&data, dim);
        let mut rng = SeededRng::new(config.seed);
        let mut best: Option<(f64, Vec<f32>, usize)> = None;
        for _ in 0..config.restarts {
            let seeds = kmeans_plus_plus(&data, dim, config.k, &mut rng);
            let (centres, iterations) = lloyd(&data, dim, seeds, config, tolerance);
            let inertia = inertia_of(&data, &centres, dim);
            if best.as_ref().is_none_or(|b| inertia < b.0) {
                best = Some((inertia, centres, iterations));
            }
        }
        let (inertia, centres, iterations) = best.ok_or_else(|| CoreError::Empty("k-means ran no restart".into()))?;
        Ok(Codebook {
            centres,
            k: config.k,
            dim,
            metric: config.metric,
            normalise_features: config.normalise_features,
            metadata: metadata.to_string(),
            inertia,
            iterations,
        })
    }

    /// Builds a codebook from given centres (for example converted from the reference's `.pt`).
    pub fn from_centres(centres: Vec<f32>, dim: usize, normalise_features: bool) -> Result<Codebook> {
        if dim == 0 || centres.is_empty() || !centres.len().is_multiple_of(dim) {
            return Err(CoreError::Dimension { what: "codebook centres".into(), expected: dim, got: centres.len() });
        }
        crate::error::check_finite("codebook centres", centres.iter().map(|&x| x as f64))?;
        Ok(Codebook {
            k: centres.len() / dim,
            centres,
            dim,
            metric: KMeansMetric::Euclidean,
            normalise_features,
            metadata: String::new(),
            inertia: f64::NAN,
            iterations: 0,
        })
    }

    pub fn centre(&self, c: usize) -> &[f32] {
        &self.centres[c * self.dim..(c + 1) * self.dim]
    }

    /// Writes the descriptor of one feature into `out` (length k).
    pub fn descriptor_into(&self, feature: &[f32], out: &mut [f32]) -> Result<()> {
        if feature.len() != self.dim {
            return Err(CoreError::Dimension { what: "feature".into(), expected: self.dim, got: feature.len() });
        }
        if out.len() != self.k {
            return Err(CoreError::Dimension { what: "descriptor output".into(), expected: self.k, got: out.len() });
        }
        let mut normalised;
        let f = if self.normalise_features {
            normalised = feature.to_vec();
            let n = l2_norm(&normalised);
            if n > 0.0 {
                normalised.iter_mut().for_each(|x| *x /= n);
            }
            &normalised[..]
        } else {
            feature
        };
        for (o, centre) in out.iter_mut().zip(self.centres.chunks_exact(self.dim)) {
            *o = l1_distance(f, centre);
        }
        Ok(())
    }

    /// Descriptors of many features (`n × dim` in, `n × k` out), in parallel.
    pub fn descriptors(&self, features: &[f32]) -> Result<Vec<f32>> {
        if !features.len().is_multiple_of(self.dim) {
            return Err(CoreError::Dimension {
                what: "features (multiple of dim)".into(),
                expected: self.dim,
                got: features.len(),
            });
        }
        let n = features.len() / self.dim;
        let mut out = vec![0.0f32; n * self.k];
        out.par_chunks_mut(self.k)
            .zip(features.par_chunks(self.dim))
            .try_for_each(|(o, f)| self.descriptor_into(f, o))?;
        Ok(out)
    }

    const MAGIC: &'static [u8; 8] = b"SALONCB\0";
    /// Version 2 adds the CRC-32 trailer; version 1 files (no trailer) still load.
    const VERSION: u32 = 2;

    /// Serialises to the versioned little-endian format documented in `docs/formats.md`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(32 + self.metadata.len() + 4 * self.centres.len());
        out.extend_from_slice(Self::MAGIC);
        out.extend_from_slice(&Self::VERSION.to_le_bytes());
        out.extend_from_slice(&(self.k as u32).to_le_bytes());
        out.extend_from_slice(&(self.dim as u32).to_le_bytes());
        out.push(match self.metric {
            KMeansMetric::Euclidean => 0,
            KMeansMetric::Cosine => 1,
        });
        out.push(self.normalise_features as u8);
        out.extend_from_slice(&self.inertia.to_le_bytes());
        out.extend_from_slice(&(self.metadata.len() as u32).to_le_bytes());
        out.extend_from_slice(self.metadata.as_bytes());
        for c in &self.centres {
            out.extend_from_slice(&c.to_le_bytes());
        }
        crate::bytes::seal(out)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Codebook> {
        if bytes.get(..8) != Some(&Self::MAGIC[..]) {
            return Err(CoreError::decode("codebook", "not a salon codebook (bad magic)"));
        }
        let mut r = crate::bytes::Reader::new(crate::bytes::body_of(bytes, "codebook", 2)?, "codebook");
        r.take(8)?;
        let version = r.u32()?;
        if version == 0 || version > Self::VERSION {
            return Err(CoreError::decode("codebook", format!("unsupported version {version}")));
        }
        let k = r.u32()? as usize;
        let dim = r.u32()? as usize;
        let metric = match r.u8()? {
            0 => KMeansMetric::Euclidean,
            1 => KMeansMetric::Cosine,
            m => return Err(CoreError::decode("codebook", format!("unknown metric code {m}"))),
        };
        let normalise_features = r.u8()? != 0;
        let inertia = r.f64()?;
        let meta_len = r.u32()? as usize;
        let metadata = String::from_utf8(r.take(meta_len)?.to_vec())
            .map_err(|_| CoreError::decode("codebook", "metadata is not UTF-8"))?;
        if k == 0 || dim == 0 {
            return Err(CoreError::decode("codebook", "k and dim must be positive"));
        }
        let centres = r.f32_vec(k.checked_mul(dim).ok_or_else(|| CoreError::decode("codebook", "size overflow"))?)?;
        r.finish()?;
        if !centres.iter().all(|c| c.is_finite()) {
            return Err(CoreError::decode("codebook", "a centre holds a NaN or infinite value"));
        }
        Ok(Codebook { centres, k, dim, metric, normalise_features, metadata, inertia, iterations: 0 })
    }
}

/// Index of the smallest entry (ties: the lowest index), the descriptor's class.
pub fn argmin(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v < values[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blobs(seed: u64, n_per: usize, centres: &[[f32; 2]]) -> Vec<f32> {
        let mut rng = SeededRng::new(seed);
        let mut out = vec![];
        for c in centres {
            for _ in 0..n_per {
                out.push(c[0] + 0.3 * rng.normal() as f32);
                out.push(c[1] + 0.3 * rng.normal() as f32);
            }
        }
        out
    }

    #[test]
    fn recovers_well_separated_blob_centres() {
        let truth = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]];
        let pts = blobs(1, 200, &truth);
        let cfg = KMeansConfig { k: 3, ..Default::default() };
        let cb = Codebook::fit(&pts, 2, &cfg, "test").unwrap();
        for t in truth {
            let best = (0..3).map(|c| squared_l2_distance(cb.centre(c), &t)).fold(f32::INFINITY, f32::min);
            assert!(best < 0.01, "no centre near {t:?}: {:?}", cb.centres);
        }
    }

    #[test]
    fn descriptor_is_l1_distance_to_each_centre() {
        let cb = Codebook::from_centres(vec![0.0, 0.0, 1.0, 2.0], 2, false).unwrap();
        let mut d = [0.0; 2];
        cb.descriptor_into(&[3.0, -1.0], &mut d).unwrap();
        assert_eq!(d, [4.0, 5.0]);
        let cbn = Codebook::from_centres(vec![0.0, 0.0, 1.0, 0.0], 2, true).unwrap();
        cbn.descriptor_into(&[3.0, 4.0], &mut d).unwrap();
        // f normalised to (0.6, 0.8): distances 1.4 and 0.4 + 0.8.
        assert!((d[0] - 1.4).abs() < 1e-6 && (d[1] - 1.2).abs() < 1e-6, "{d:?}");
        assert!(cb.descriptor_into(&[1.0], &mut d).is_err());
    }

    #[test]
    fn serialisation_round_trips_and_rejects_damage() {
        let pts = blobs(2, 50, &[[0.0, 0.0], [5.0, 5.0]]);
        let cb = Codebook::fit(&pts, 2, &KMeansConfig { k: 2, ..Default::default() }, "builtin v1").unwrap();
        let bytes = cb.to_bytes();
        let back = Codebook::from_bytes(&bytes).unwrap();
        assert_eq!(back.centres, cb.centres);
        assert_eq!(back.metadata, "builtin v1");
        assert!(Codebook::from_bytes(&bytes[..bytes.len() - 1]).is_err());
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(Codebook::from_bytes(&bad).is_err());
    }

    #[test]
    fn bad_input_is_refused() {
        let cfg = KMeansConfig { k: 3, ..Default::default() };
        assert!(matches!(Codebook::fit(&[0.0, 1.0], 2, &cfg, ""), Err(CoreError::TooShort { .. })));
        assert!(matches!(Codebook::fit(&[0.0, 1.0, 2.0], 2, &cfg, ""), Err(CoreError::Dimension { .. })));
        let nan = vec![f32::NAN; 8];
        assert!(matches!(Codebook::fit(&nan, 2, &KMeansConfig { k: 2, ..cfg }, ""), Err(CoreError::NonFinite { .. })));
    }

    #[test]
    fn cosine_mode_clusters_by_direction() {
        // Two directions at different radii: cosine must ignore the radius.
        let mut pts = vec![];
        for r in [1.0f32, 5.0, 20.0] {
            pts.extend_from_slice(&[r, 0.01 * r, 0.0, r]);
        }
        let cfg = KMeansConfig { k: 2, metric: KMeansMetric::Cosine, ..Default::default() };
        let cb = Codebook::fit(&pts, 2, &cfg, "").unwrap();
        let classes: Vec<usize> =
            pts.chunks(2).map(|p| nearest(&normalised_copy(p, 2), &cb.centres, 2, KMeansMetric::Cosine).0).collect();
        assert_eq!(classes[0], classes[2]);
        assert_eq!(classes[0], classes[4]);
        assert_ne!(classes[0], classes[1]);
    }
}
