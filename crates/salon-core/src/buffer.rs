//! The experience buffer: rows of (descriptor under the tyres, speed,
//! roughness), with one-shot label rows that are never evicted (paper §III-C,
//! reference §4).
//!
//! When full, the balanced policy evicts a row of the most common class (the
//! descriptor's argmin) in that class's most common speed bin, instead of the
//! oldest row. Eviction cannot fail: an empty bin falls back to the class,
//! then to the oldest row (the reference raises on an empty bin).

use crate::codebook::argmin;
use crate::error::{check_finite, check_positive, CoreError, Result};
use crate::rng::SeededRng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvictionPolicy {
    /// Overwrite the oldest data row.
    Fifo,
    /// Evict from the most common class × speed bin.
    Balanced,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BufferConfig {
    /// Data rows kept (label rows come on top). Reference: 400.
    pub capacity: usize,
    pub eviction: EvictionPolicy,
    /// Samples slower than this are not admitted (m/s). Reference: 0.3 (wheelchair 0.05).
    pub min_speed_mps: f64,
    /// Admit every n-th offered sample. Reference: every 2nd tick.
    pub admit_every: usize,
    /// Width of a speed bin (m/s). Reference: 1.
    pub speed_bin_mps: f64,
    /// Number of speed bins; faster samples go in the last. Reference: 10.
    pub speed_bins: usize,
    /// Seed of the random choice inside a bin.
    pub seed: u64,
}

impl Default for BufferConfig {
    fn default() -> Self {
        BufferConfig {
            capacity: 400,
            eviction: EvictionPolicy::Balanced,
            min_speed_mps: 0.3,
            admit_every: 2,
            speed_bin_mps: 1.0,
            speed_bins: 10,
            seed: 0,
        }
    }
}

/// The most rows a buffer may be configured to hold.
pub const MAX_CAPACITY: usize = 10_000;

impl BufferConfig {
    pub fn validate(&self) -> Result<()> {
        if self.capacity == 0 || self.capacity > MAX_CAPACITY {
            return Err(CoreError::config(
                "buffer.capacity",
                format!(
                    "{} rows: must lie in 1..={MAX_CAPACITY} (the GPs keep an n × n kernel matrix: {MAX_CAPACITY} \
                     rows take 0.8 GB each)",
                    self.capacity
                ),
            ));
        }
        if self.admit_every == 0 {
            return Err(CoreError::config("buffer.admit_every", "must be at least 1"));
        }
        if self.speed_bins == 0 {
            return Err(CoreError::config("buffer.speed_bins", "must be at least 1"));
        }
        check_positive("buffer.speed_bin_mps", self.speed_bin_mps)?;
        if !(self.min_speed_mps >= 0.0) {
            return Err(CoreError::config("buffer.min_speed_mps", "must be ≥ 0"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BufferRow {
    pub descriptor: Vec<f32>,
    pub speed_mps: f32,
    pub roughness: f32,
    pub is_label: bool,
    pub class: u32,
    /// Insertion order, for FIFO.
    pub sequence: u64,
}

/// What happened to an offered sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    Added,
    /// Added in place of the row that was at this index.
    Replaced(usize),
    TooSlow,
    /// Not this sample's turn (`admit_every`).
    Skipped,
}

#[derive(Debug, Clone)]
pub struct ExperienceBuffer {
    config: BufferConfig,
    k: usize,
    rows: Vec<BufferRow>,
    rng: SeededRng,
    next_sequence: u64,
    offered: u64,
}

impl ExperienceBuffer {
    pub fn new(config: BufferConfig, descriptor_len: usize) -> Result<Self> {
        config.validate()?;
        if descriptor_len == 0 {
            return Err(CoreError::config("codebook.k", "descriptor length must be at least 1"));
        }
        Ok(ExperienceBuffer {
            rng: SeededRng::new(config.seed),
            config,
            k: descriptor_len,
            rows: vec![],
            next_sequence: 0,
            offered: 0,
        })
    }

    pub fn rows(&self) -> &[BufferRow] {
        &self.rows
    }
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    pub fn label_count(&self) -> usize {
        self.rows.iter().filter(|r| r.is_label).count()
    }
    pub fn data_count(&self) -> usize {
        self.rows.len() - self.label_count()
    }
    pub fn descriptor_len(&self) -> usize {
        self.k
    }
    pub fn config(&self) -> &BufferConfig {
        &self.config
    }

    fn check(&self, descriptor: &[f32], speed_mps: f64, roughness: f64) -> Result<()> {
        if descriptor.len() != self.k {
            return Err(CoreError::Dimension {
                what: "buffer descriptor".into(),
                expected: self.k,
                got: descriptor.len(),
            });
        }
        check_finite("buffer descriptor", descriptor.iter().map(|&x| x as f64))?;
        check_finite("buffer speed and roughness", [speed_mps, roughness])?;
        Ok(())
    }

    /// Applies the admission rules (minimum speed, every n-th offer), then inserts.
    pub fn offer(&mut self, descriptor: &[f32], speed_mps: f64, roughness: f64) -> Result<Admission> {
        self.check(descriptor, speed_mps, roughness)?;
        let turn = self.offered.is_multiple_of(self.config.admit_every as u64);
        self.offered += 1;
        if speed_mps < self.config.min_speed_mps {
            return Ok(Admission::TooSlow);
        }
        if !turn {
            return Ok(Admission::Skipped);
        }
        self.insert(descriptor, speed_mps, roughness)
    }

    /// Inserts a data row without admission rules, evicting if full.
    pub fn insert(&mut self, descriptor: &[f32], speed_mps: f64, roughness: f64) -> Result<Admission> {
        let row = self.new_row(descriptor, speed_mps, roughness, false)?;
        if self.data_count() < self.config.capacity {
            self.rows.push(row);
            return Ok(Admission::Added);
        }
        let victim = self.choose_victim();
        self.rows[victim] = row;
        Ok(Admission::Replaced(victim))
    }

    /// Adds a protected label row (a one-shot click): it never counts against
    /// the capacity and is never evicted.
    pub fn add_label(&mut self, descriptor: &[f32], speed_mps: f64, roughness: f64) -> Result<()> {
        let row = self.new_row(descriptor, speed_mps, roughness, true)?;
        self.rows.push(row);
        Ok(())
    }

    /// A checked row with the next sequence number.
    fn new_row(&mut self, descriptor: &[f32], speed_mps: f64, roughness: f64, is_label: bool) -> Result<BufferRow> {
        self.check(descriptor, speed_mps, roughness)?;
        let row = BufferRow {
            descriptor: descriptor.to_vec(),
            speed_mps: speed_mps as f32,
            roughness: roughness as f32,
            is_label,
            class: argmin(descriptor) as u32,
            sequence: self.next_sequence,
        };
        self.next_sequence += 1;
        Ok(row)
    }

    fn speed_bin(&self, speed: f32) -> usize {
        ((speed.max(0.0) as f64 / self.config.speed_bin_mps).floor() as usize).min(self.config.speed_bins - 1)
    }

    /// Index of the row to evict. Only called when at least one data row exists.
    fn choose_victim(&mut self) -> usize {
        let oldest = || {
            self.rows
                .iter()
                .enumerate()
                .filter(|(_, r)| !r.is_label)
                .min_by_key(|(_, r)| r.sequence)
                .map_or(0, |(i, _)| i)
        };
        if self.config.eviction == EvictionPolicy::Fifo {
            return oldest();
        }
        // Most common class among evictable rows; ties go to the smallest class id.
        let classes = self.k;
        let mut class_counts = vec![0usize; classes];
        for r in self.rows.iter().filter(|r| !r.is_label) {
            class_counts[(r.class as usize).min(classes - 1)] += 1;
        }
        let class =
            (0..classes).max_by(|&a, &b| class_counts[a].cmp(&class_counts[b]).then(b.cmp(&a))).unwrap_or(0) as u32;
        let mut bin_counts = vec![0usize; self.config.speed_bins];
        for r in self.rows.iter().filter(|r| !r.is_label && r.class == class) {
            bin_counts[self.speed_bin(r.speed_mps)] += 1;
        }
        let bin = (0..bin_counts.len()).max_by(|&a, &b| bin_counts[a].cmp(&bin_counts[b]).then(b.cmp(&a))).unwrap_or(0);
        let in_bin: Vec<usize> = (0..self.rows.len())
            .filter(|&i| {
                !self.rows[i].is_label && self.rows[i].class == class && self.speed_bin(self.rows[i].speed_mps) == bin
            })
            .collect();
        let candidates = if !in_bin.is_empty() {
            in_bin
        } else {
            (0..self.rows.len()).filter(|&i| !self.rows[i].is_label && self.rows[i].class == class).collect()
        };
        if candidates.is_empty() {
            return oldest();
        }
        candidates[self.rng.below(candidates.len())]
    }

    /// Rows as `[descriptor…, speed, roughness]` in f64, the GP's raw table.
    pub fn table(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.rows.len() * (self.k + 2));
        for r in &self.rows {
            out.extend(r.descriptor.iter().map(|&x| x as f64));
            out.push(r.speed_mps as f64);
            out.push(r.roughness as f64);
        }
        out
    }

    /// The paper's Table II metric: rows as `[descriptor, speed, roughness]`,
    /// z-scored with `stats` (the reference uses the statistics of all data
    /// of the run), then `mean_i Σ_j ‖x_i − x_j‖₂ / N` (self-pairs included).
    pub fn average_pairwise_distance(&self, stats: &crate::gp::ZScore) -> Result<f64> {
        let d = self.k + 2;
        if stats.mean.len() != d || stats.std.len() != d {
            return Err(CoreError::Dimension {
                what: "pairwise-distance statistics".into(),
                expected: d,
                got: stats.mean.len(),
            });
        }
        let n = self.rows.len();
        if n == 0 {
            return Err(CoreError::Empty("the buffer is empty".into()));
        }
        let table = self.table();
        let z: Vec<f64> = table
            .chunks_exact(d)
            .flat_map(|r| r.iter().enumerate().map(|(c, &v)| stats.apply(c, v)).collect::<Vec<_>>())
            .collect();
        let mut total = 0.0;
        for i in 0..n {
            for j in 0..n {
                let mut s = 0.0;
                for c in 0..d {
                    s += (z[i * d + c] - z[j * d + c]).powi(2);
                }
                total += s.sqrt();
            }
        }
        Ok(total / (n * n) as f64)
    }

    const MAGIC: &'static [u8; 8] = b"SALONXB\0";
    /// Version 2 adds the CRC-32 trailer; version 1 files (no trailer) still load.
    const VERSION: u32 = 2;

    /// Serialises rows, counters and the random state, sealed with a CRC-32 (`docs/formats.md`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = vec![];
        out.extend_from_slice(Self::MAGIC);
        out.extend_from_slice(&Self::VERSION.to_le_bytes());
        out.extend_from_slice(&(self.k as u32).to_le_bytes());
        out.extend_from_slice(&(self.rows.len() as u32).to_le_bytes());
        out.extend_from_slice(&self.next_sequence.to_le_bytes());
        out.extend_from_slice(&self.offered.to_le_bytes());
        for word in self.rng.state() {
            out.extend_from_slice(&word.to_le_bytes());
        }
        for r in &self.rows {
            for x in &r.descriptor {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out.extend_from_slice(&r.speed_mps.to_le_bytes());
            out.extend_from_slice(&r.roughness.to_le_bytes());
            out.push(r.is_label as u8);
            out.extend_from_slice(&r.class.to_le_bytes());
            out.extend_from_slice(&r.sequence.to_le_bytes());
        }
        crate::bytes::seal(out)
    }

    /// Restores a buffer saved by [`to_bytes`](Self::to_bytes) under `config`.
    /// Refuses a file whose descriptor length differs or whose data rows exceed the capacity.
    pub fn from_bytes(bytes: &[u8], config: BufferConfig) -> Result<Self> {
        if bytes.get(..8) != Some(&Self::MAGIC[..]) {
            return Err(CoreError::decode("experience buffer", "not a salon buffer (bad magic)"));
        }
        let mut r =
            crate::bytes::Reader::new(crate::bytes::body_of(bytes, "experience buffer", 2)?, "experience buffer");
        r.take(8)?;
        let version = r.u32()?;
        if version == 0 || version > Self::VERSION {
            return Err(CoreError::decode("experience buffer", format!("unsupported version {version}")));
        }
        let k = r.u32()? as usize;
        let n = r.u32()? as usize;
        let next_sequence = r.u64()?;
        let offered = r.u64()?;
        let rng_state = [r.u64()?, r.u64()?, r.u64()?, r.u64()?];
        let mut buffer = ExperienceBuffer::new(config, k)?;
        for _ in 0..n {
            let descriptor = r.f32_vec(k)?;
            let speed_mps = r.f32()?;
            let roughness = r.f32()?;
            let is_label = r.u8()? != 0;
            let class = r.u32()?;
            let sequence = r.u64()?;
            if class as usize >= k {
                return Err(CoreError::decode("experience buffer", format!("class {class} out of range for k = {k}")));
            }
            if !descriptor.iter().chain([&speed_mps, &roughness]).all(|v| v.is_finite()) {
                return Err(CoreError::decode("experience buffer", "a row holds a NaN or infinite value"));
            }
            buffer.rows.push(BufferRow { descriptor, speed_mps, roughness, is_label, class, sequence });
        }
        r.finish()?;
        if buffer.data_count() > buffer.config.capacity {
            return Err(CoreError::decode(
                "experience buffer",
                format!("{} data rows exceed capacity {}", buffer.data_count(), buffer.config.capacity),
            ));
        }
        buffer.next_sequence = next_sequence;
        buffer.offered = offered;
        buffer.rng = SeededRng::from_state(rng_state);
        Ok(buffer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_hot(class: usize, k: usize) -> Vec<f32> {
        (0..k).map(|c| if c == class { 0.1 } else { 1.0 }).collect()
    }

    #[test]
    fn admission_rules_apply() {
        let mut b = ExperienceBuffer::new(BufferConfig { admit_every: 2, ..Default::default() }, 3).unwrap();
        assert_eq!(b.offer(&one_hot(0, 3), 0.1, 0.5).unwrap(), Admission::TooSlow);
        assert_eq!(b.offer(&one_hot(0, 3), 1.0, 0.5).unwrap(), Admission::Skipped);
        assert_eq!(b.offer(&one_hot(0, 3), 1.0, 0.5).unwrap(), Admission::Added);
        assert_eq!(b.len(), 1);
        assert_eq!(b.rows()[0].class, 0);
    }

    #[test]
    fn fifo_replaces_the_oldest_data_row_and_spares_labels() {
        let cfg = BufferConfig { capacity: 3, eviction: EvictionPolicy::Fifo, admit_every: 1, ..Default::default() };
        let mut b = ExperienceBuffer::new(cfg, 2).unwrap();
        b.add_label(&[0.0, 1.0], 0.0, 1.0).unwrap();
        for s in 1..=5 {
            b.insert(&[1.0, 0.0], s as f64, 0.0).unwrap();
        }
        let speeds: Vec<f32> = b.rows().iter().filter(|r| !r.is_label).map(|r| r.speed_mps).collect();
        let mut sorted = speeds.clone();
        sorted.sort_by(f32::total_cmp);
        assert_eq!(sorted, vec![3.0, 4.0, 5.0]);
        assert_eq!(b.label_count(), 1);
    }

    #[test]
    fn balanced_eviction_takes_from_the_most_common_class_and_speed_bin() {
        let cfg = BufferConfig { capacity: 6, admit_every: 1, ..Default::default() };
        let mut b = ExperienceBuffer::new(cfg, 3).unwrap();
        // Class 0: three rows at ~2 m/s and one at 5 m/s; class 1 and 2: one each.
        for s in [2.1, 2.5, 2.9, 5.5] {
            b.insert(&one_hot(0, 3), s, 0.1).unwrap();
        }
        b.insert(&one_hot(1, 3), 2.2, 0.1).unwrap();
        b.insert(&one_hot(2, 3), 2.2, 0.1).unwrap();
        let r = b.insert(&one_hot(2, 3), 7.0, 0.2).unwrap();
        let Admission::Replaced(_) = r else { panic!("expected a replacement, got {r:?}") };
        let class0: Vec<f32> = b.rows().iter().filter(|r| r.class == 0).map(|r| r.speed_mps).collect();
        assert_eq!(class0.len(), 3);
        assert!(class0.contains(&5.5), "the lone fast class-0 row must survive: {class0:?}");
        assert_eq!(b.rows().iter().filter(|r| r.class == 2).count(), 2);
    }

    #[test]
    fn balanced_eviction_never_fails_and_never_touches_labels() {
        let cfg = BufferConfig { capacity: 5, admit_every: 1, ..Default::default() };
        let mut b = ExperienceBuffer::new(cfg, 4).unwrap();
        for s in 0..8 {
            b.add_label(&one_hot(0, 4), s as f64 * 1.2, 1.0).unwrap();
        }
        let mut rng = SeededRng::new(5);
        for _ in 0..2000 {
            let c = rng.below(4);
            b.insert(&one_hot(c, 4), rng.uniform() * 12.0, rng.uniform()).unwrap();
            assert_eq!(b.label_count(), 8);
            assert!(b.data_count() <= 5);
        }
        assert_eq!(b.data_count(), 5);
    }

    #[test]
    fn balanced_keeps_more_diversity_than_fifo_on_a_long_monotone_stretch() {
        // Drive 300 samples on varied terrain, then 1000 on one terrain at one speed.
        let mk = |eviction| {
            ExperienceBuffer::new(BufferConfig { capacity: 50, eviction, admit_every: 1, ..Default::default() }, 4)
                .unwrap()
        };
        let (mut fifo, mut balanced) = (mk(EvictionPolicy::Fifo), mk(EvictionPolicy::Balanced));
        let mut rng = SeededRng::new(9);
        let mut all = vec![];
        for i in 0..1300 {
            let (c, s) = if i < 300 { (rng.below(4), rng.uniform() * 8.0) } else { (1, 3.0 + 0.1 * rng.uniform()) };
            let d = one_hot(c, 4);
            let r = 0.1 * c as f64 + 0.02 * s;
            fifo.insert(&d, s, r).unwrap();
            balanced.insert(&d, s, r).unwrap();
            all.extend(d.iter().map(|&x| x as f64));
            all.extend([s, r]);
        }
        let stats = crate::gp::ZScore::of_columns(&all, 6, 0.0);
        let f = fifo.average_pairwise_distance(&stats).unwrap();
        let b = balanced.average_pairwise_distance(&stats).unwrap();
        assert!(b > f * 2.0, "balanced {b} vs fifo {f}");
    }

    #[test]
    fn pairwise_distance_of_two_points_is_half_their_distance() {
        let mut b = ExperienceBuffer::new(BufferConfig { admit_every: 1, ..Default::default() }, 1).unwrap();
        b.insert(&[0.0], 0.0, 0.0).unwrap();
        b.insert(&[3.0], 4.0, 0.0).unwrap();
        let stats = crate::gp::ZScore { mean: vec![0.0; 3], std: vec![1.0; 3] };
        assert!((b.average_pairwise_distance(&stats).unwrap() - 2.5).abs() < 1e-12);
    }

    #[test]
    fn bad_rows_are_refused_and_the_buffer_is_untouched() {
        let mut b = ExperienceBuffer::new(BufferConfig::default(), 3).unwrap();
        b.insert(&[1.0, 2.0, 3.0], 1.0, 0.1).unwrap();
        let before = b.to_bytes();
        assert!(matches!(b.insert(&[1.0, 2.0], 1.0, 0.1), Err(CoreError::Dimension { .. })));
        assert!(matches!(b.insert(&[1.0, f32::NAN, 3.0], 1.0, 0.1), Err(CoreError::NonFinite { .. })));
        assert!(b.offer(&[1.0, 2.0, 3.0], f64::INFINITY, 0.1).is_err());
        assert_eq!(b.to_bytes(), before);
    }

    #[test]
    fn save_and_load_round_trip_and_reject_damage() {
        let mut b = ExperienceBuffer::new(BufferConfig { capacity: 4, ..Default::default() }, 2).unwrap();
        b.add_label(&[0.1, 0.9], 1.2, 1.0).unwrap();
        for i in 0..7 {
            b.insert(&[i as f32, 1.0], i as f64, 0.1).unwrap();
        }
        let bytes = b.to_bytes();
        let mut back =
            ExperienceBuffer::from_bytes(&bytes, BufferConfig { capacity: 4, ..Default::default() }).unwrap();
        assert_eq!(back.rows(), b.rows());
        // The reloaded buffer continues exactly as the original would.
        let mut original = b.clone();
        for i in 0..5 {
            assert_eq!(
                back.insert(&[9.0, i as f32], 9.0, 0.3).unwrap(),
                original.insert(&[9.0, i as f32], 9.0, 0.3).unwrap()
            );
        }
        assert_eq!(back.rows(), original.rows());
        assert!(ExperienceBuffer::from_bytes(&bytes[..bytes.len() - 3], BufferConfig::default()).is_err());
        assert!(ExperienceBuffer::from_bytes(&bytes, BufferConfig { capacity: 2, ..Default::default() }).is_err());
    }
}
