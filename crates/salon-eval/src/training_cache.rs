//! Trained rivals on disk: `offline`'s buffer and the training of `semantic` and `geometry`
//! cost most of a cold `salon bench nav` (about 50 minutes of 10,000 s of driving on 2 cores),
//! and they depend on nothing a benchmark run varies (seeds, R_max, the judge, the planner).
//! [`TrainingCache`] keeps each under a key that names everything that shapes it, reuses it
//! when the key matches exactly, and retrains (and overwrites it) when it does not.
//!
//! A key is text (see [`training_key`]): the training code's version ([`TRAINING_CODE_VERSION`]),
//! the world generator's version and a fingerprint of the first training world as generated
//! today, the training worlds and seconds, the backbone and the prior codebook, the loop settings
//! the training reads and the robot's whole profile. A file holds the key itself, so two keys
//! whose hashes collide never share an entry, and a CRC-32 over key and payload, so a damaged
//! file is retrained rather than trusted. Floats are stored as their bits: a model read back is
//! the model trained, and so are the laps driven with it.

use crate::config::LoopConfig;
use anyhow::{bail, ensure, Context, Result};
use salon_pipeline::describe::Describer;
use salon_pipeline::profile::Profile;
use std::path::{Path, PathBuf};

/// Bump when the training code (`train_offline`, `train_rivals`, the open-loop drive or the
/// simulator's vehicle and sensors) changes what it produces for the same inputs: every cached
/// entry is then retrained. A change of the world generator is caught by the world's
/// fingerprint in the key as well.
pub const TRAINING_CODE_VERSION: u32 = 2;

const MAGIC: &[u8; 8] = b"SALONTRN";
const FORMAT_VERSION: u32 = 1;

/// 64-bit FNV-1a: the file name of a key (the key itself is checked in full).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The key of a training: every input that shapes it, as text.
pub fn training_key(
    kind: &str,
    config: &LoopConfig,
    robot: &Profile,
    describer: &Describer,
    worlds: usize,
    seconds_each: f64,
) -> Result<String> {
    use std::fmt::Write as _;
    let t = &config.training;
    let mut key = String::new();
    let _ = writeln!(key, "salon training cache: {kind}, training code version {TRAINING_CODE_VERSION}");
    let _ = writeln!(
        key,
        "world {} (generator version {}), first training world's fingerprint {:016x}",
        config.world,
        salon_sim::world::GENERATOR_VERSION,
        world_fingerprint(&config.world, robot, t.first_seed)?
    );
    let _ = writeln!(key, "training worlds {worlds} x {seconds_each:?} s");
    let _ = writeln!(
        key,
        "backbone {}, codebook {:016x}, residual_max {:?}",
        describer.backbone.id(),
        fnv1a(&describer.codebook.to_bytes()),
        describer.residual_max.map(f64::to_bits)
    );
    // The loop settings the drives read, as the TOML a user would write.
    let read = TrainingInputs {
        training: t.clone(),
        geometry: config.geometry.clone(),
        vision_every_scans: config.vision_every_scans,
        cost_speed_fractions: config.cost_speed_fractions,
        prior_seed: config.prior_seed,
    };
    let _ = writeln!(key, "[loop]\n{}", toml::to_string(&read).context("the loop settings as TOML")?);
    if let Some((path, pixel, name)) = &config.click {
        let image = std::fs::read(path).with_context(|| format!("cannot read the click image {}", path.display()))?;
        let _ = writeln!(key, "click {name} at {pixel:?} on an image of fingerprint {:016x}", fnv1a(&image));
    }
    let _ = writeln!(key, "[robot]\n{}", toml::to_string(robot).context("the robot profile as TOML")?);
    Ok(key)
}

/// The part of the loop's settings the training drives read.
#[derive(serde::Serialize)]
struct TrainingInputs {
    vision_every_scans: usize,
    cost_speed_fractions: [f64; 2],
    prior_seed: u64,
    training: crate::config::TrainingConfig,
    geometry: salon_nav::geometry::GeometryConfig,
}

/// A fingerprint of a world as the generator makes it today: classes, ground heights and the
/// roughness field on a 64 × 64 grid over the whole world.
fn world_fingerprint(world: &str, robot: &Profile, seed: u64) -> Result<u64> {
    let (world, _, _) = salon_pipeline::scenario::scenario(world, robot, seed)?;
    let mut bytes = Vec::with_capacity(64 * 64 * 24);
    let size = world.config.size_m;
    for j in 0..64 {
        for i in 0..64 {
            let (x, y) = ((i as f64 + 0.5) * size / 64.0, (j as f64 + 0.5) * size / 64.0);
            bytes.extend_from_slice(&(world.class_at(x, y) as u64).to_le_bytes());
            bytes.extend_from_slice(&world.ground_height(x, y).to_bits().to_le_bytes());
            bytes.extend_from_slice(&world.roughness_factor(x, y).to_bits().to_le_bytes());
        }
    }
    Ok(fnv1a(&bytes))
}

/// Where trained models are kept; `None` keeps nothing (every run trains).
pub struct TrainingCache {
    dir: Option<PathBuf>,
}

/// What [`TrainingCache::get_or_train`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CacheOutcome {
    /// Read back from the file of a matching key.
    Reused,
    /// Trained (no entry, another key, or a damaged file) and, with a folder, saved.
    Trained,
}

impl TrainingCache {
    pub fn new(dir: Option<PathBuf>) -> TrainingCache {
        TrainingCache { dir }
    }

    /// The default folder: `$SALON_CACHE_DIR`, else `$XDG_CACHE_HOME/salon/training`, else
    /// `~/.cache/salon/training`; `None` when none of them is set.
    pub fn default_dir() -> Option<PathBuf> {
        if let Some(d) = std::env::var_os("SALON_CACHE_DIR") {
            return Some(PathBuf::from(d));
        }
        if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
            return Some(Path::new(&d).join("salon").join("training"));
        }
        std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache").join("salon").join("training"))
    }

    /// The file of `key` of a `kind` of training.
    pub fn path_of(&self, kind: &str, key: &str) -> Option<PathBuf> {
        self.dir.as_ref().map(|d| d.join(format!("{kind}-{:016x}.bin", fnv1a(key.as_bytes()))))
    }

    /// The model of `key`: read back when a file holds that exact key intact, else `train`ed,
    /// `encode`d and saved (atomically, so an interrupted save leaves no half file).
    pub fn get_or_train<T>(
        &self,
        kind: &str,
        key: &str,
        train: impl FnOnce() -> Result<T>,
        encode: impl Fn(&T, &mut Encoder),
        decode: impl Fn(&mut Decoder) -> Result<T>,
    ) -> Result<(T, CacheOutcome)> {
        let Some(path) = self.path_of(kind, key) else {
            return Ok((train()?, CacheOutcome::Trained));
        };
        if let Ok(bytes) = std::fs::read(&path) {
            match read_entry(&bytes, key, &decode) {
                Ok(Some(model)) => return Ok((model, CacheOutcome::Reused)),
                Ok(None) => {}
                Err(e) => tracing::warn!("training cache: {} is damaged ({e:#}); training again", path.display()),
            }
        }
        let model = train()?;
        let mut payload = Encoder::default();
        encode(&model, &mut payload);
        let bytes = entry_bytes(key, &payload.bytes);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        salon_io::atomic::write(&path, &bytes).with_context(|| format!("cannot write {}", path.display()))?;
        Ok((model, CacheOutcome::Trained))
    }
}

fn entry_bytes(key: &str, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + key.len() + 32);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(key.len() as u64).to_le_bytes());
    out.extend_from_slice(key.as_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let crc = salon_core::crc32(&out[MAGIC.len()..]);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// `Ok(None)` for an intact entry of another key (or format), `Err` for a damaged one.
fn read_entry<T>(bytes: &[u8], key: &str, decode: &impl Fn(&mut Decoder) -> Result<T>) -> Result<Option<T>> {
    ensure!(bytes.len() >= MAGIC.len() + 4 + 4 && &bytes[..MAGIC.len()] == MAGIC, "not a training cache file");
    let (body, crc) = bytes.split_at(bytes.len() - 4);
    ensure!(
        salon_core::crc32(&body[MAGIC.len()..]) == u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]),
        "its checksum does not match"
    );
    let mut d = Decoder::new(&body[MAGIC.len()..]);
    if d.u32()? != FORMAT_VERSION {
        return Ok(None);
    }
    let stored_key = d.string()?;
    if stored_key != key {
        return Ok(None);
    }
    let payload = d.bytes()?;
    d.finish()?;
    let mut p = Decoder::new(payload);
    let model = decode(&mut p)?;
    p.finish()?;
    Ok(Some(model))
}

/// Little-endian, floats as their bits.
#[derive(Default)]
pub struct Encoder {
    pub bytes: Vec<u8>,
}

impl Encoder {
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn usize(&mut self, v: usize) {
        self.u64(v as u64);
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub fn bool(&mut self, v: bool) {
        self.bytes.push(v as u8);
    }
    pub fn f64s(&mut self, v: &[f64]) {
        self.usize(v.len());
        v.iter().for_each(|&x| self.f64(x));
    }
    pub fn string(&mut self, s: &str) {
        self.blob(s.as_bytes());
    }
    pub fn blob(&mut self, b: &[u8]) {
        self.usize(b.len());
        self.bytes.extend_from_slice(b);
    }
}

/// Reads what [`Encoder`] wrote; every read is bounds-checked.
pub struct Decoder<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Decoder<'a> {
    pub fn new(bytes: &'a [u8]) -> Decoder<'a> {
        Decoder { bytes, pos: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        let Some(end) = end else { bail!("truncated at byte {} (wanted {n} more)", self.pos) };
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    pub fn u32(&mut self) -> Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn u64(&mut self) -> Result<u64> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }
    pub fn usize(&mut self) -> Result<usize> {
        usize::try_from(self.u64()?).context("a length beyond this machine's address space")
    }
    /// A length of items of `size` bytes each, checked against what is left.
    fn len(&mut self, size: usize) -> Result<usize> {
        let n = self.usize()?;
        ensure!(n.saturating_mul(size) <= self.bytes.len() - self.pos, "a length of {n} beyond the data");
        Ok(n)
    }
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    pub fn bool(&mut self) -> Result<bool> {
        match self.take(1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => bail!("{b} is not a boolean"),
        }
    }
    pub fn f64s(&mut self) -> Result<Vec<f64>> {
        let n = self.len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }
    pub fn bytes(&mut self) -> Result<&'a [u8]> {
        let n = self.len(1)?;
        self.take(n)
    }
    pub fn string(&mut self) -> Result<String> {
        String::from_utf8(self.bytes()?.to_vec()).context("not UTF-8")
    }
    /// A count of items of at least `min_size` bytes each, checked against what is left.
    pub fn count(&mut self, min_size: usize) -> Result<usize> {
        self.len(min_size.max(1))
    }
    pub fn finish(&self) -> Result<()> {
        ensure!(self.pos == self.bytes.len(), "{} trailing bytes", self.bytes.len() - self.pos);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(v: &(Vec<f64>, String), e: &mut Encoder) {
        e.f64s(&v.0);
        e.string(&v.1);
    }
    fn decode(d: &mut Decoder) -> Result<(Vec<f64>, String)> {
        Ok((d.f64s()?, d.string()?))
    }

    #[test]
    fn an_entry_is_reused_for_its_key_only_and_a_damaged_one_is_retrained() {
        let dir = std::env::temp_dir().join(format!("salon-cache-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = TrainingCache::new(Some(dir.clone()));
        let model = (vec![1.5, f64::NEG_INFINITY, -0.0, 1e-300], "lda".to_string());
        let trained = std::cell::Cell::new(0);
        let get = |key: &str| {
            cache
                .get_or_train(
                    "toy",
                    key,
                    || {
                        trained.set(trained.get() + 1);
                        Ok(model.clone())
                    },
                    encode,
                    decode,
                )
                .unwrap()
        };
        assert_eq!(get("key a").1, CacheOutcome::Trained);
        let (back, outcome) = get("key a");
        assert_eq!(outcome, CacheOutcome::Reused);
        // Bit for bit, −inf and −0 included.
        assert!(back.0.iter().zip(&model.0).all(|(a, b)| a.to_bits() == b.to_bits()) && back.1 == model.1);
        assert_eq!(get("key b").1, CacheOutcome::Trained);
        assert_eq!(trained.get(), 2);
        // Flip one payload byte of key a's file: retrained, not trusted.
        let path = cache.path_of("toy", "key a").unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let at = bytes.len() - 10;
        bytes[at] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(get("key a").1, CacheOutcome::Trained);
        assert_eq!(get("key a").1, CacheOutcome::Reused);
        // Truncated: retrained too.
        std::fs::write(&path, &bytes[..20]).unwrap();
        assert_eq!(get("key a").1, CacheOutcome::Trained);
        assert_eq!(trained.get(), 4);
        // Without a folder nothing is kept.
        let none = TrainingCache::new(None);
        let (_, outcome) = none.get_or_train("toy", "key a", || Ok(model.clone()), encode, decode).unwrap();
        assert_eq!(outcome, CacheOutcome::Trained);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fnv1a_matches_its_published_vectors() {
        // From the FNV reference test suite (Fowler, Noll, Vo).
        assert_eq!(fnv1a(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x85944171f73967e8);
    }
}
