//! `salon fuzz`: a mutation fuzzer on stable Rust for everything salon parses from outside:
//! ROS 1 bags, MCAP (linear and by its index), CDR messages, message definitions, TOML
//! profiles, configurations and label files, PNG and JPEG.
//!
//! Seeds come from the real files in `../shared/data/real` (cut to a few kilobytes, so that an
//! execution takes microseconds) and from the built-in profiles. Each execution mutates a
//! corpus entry (bit flips, interesting integers, insertions, deletions, duplicated ranges,
//! cuts, splices with another entry) and runs the target under `catch_unwind`. An input whose
//! outcome is new (a different error with its numbers stripped, or a different count of what
//! decoded) joins the corpus: feedback from behaviour instead of coverage, which stable Rust
//! cannot instrument. A panic is a crash: its input is written to `OUT/crashes/`, and kept
//! as a regression test once fixed (`crates/salon-eval/tests/fuzz_regressions.rs`).
//!
//! Runs are deterministic: the same seed, target and data give the same executions.

use anyhow::{bail, Context, Result};
use salon_core::rng::SeededRng as Rng;
use salon_io::channel::Channel;
use salon_io::wire::Wire;
use salon_io::Recording;
use std::collections::{BTreeMap, HashSet};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// What `salon fuzz` can fuzz.
pub const TARGETS: [&str; 7] = ["bag", "mcap", "cdr", "msgdef", "toml", "png", "jpeg"];

/// The image size limit while fuzzing (the decoders' own is 8192²): a mutated header that
/// claims a huge image is refused by the same check, without a second spent decoding it.
const FUZZ_MAX_PIXELS: usize = 1 << 20;

/// Inputs grow no larger than this.
const MAX_INPUT: usize = 1 << 18;
/// The corpus stops growing here (new outcomes are still counted).
const MAX_CORPUS: usize = 4096;

/// Parses one input and names its outcome.
type Parse = Box<dyn Fn(&[u8]) -> String>;

/// A target: its seeds and the function that parses one input, returning an outcome whose
/// hash says whether the input did something new.
pub struct Target {
    pub name: &'static str,
    pub seeds: Vec<Vec<u8>>,
    run: Parse,
}

impl Target {
    /// A target of one's own: `run` parses an input and names its outcome.
    pub fn new(name: &'static str, seeds: Vec<Vec<u8>>, run: impl Fn(&[u8]) -> String + 'static) -> Target {
        Target { name, seeds, run: Box::new(run) }
    }

    /// Runs one input; a panic comes back as `Err` with its message.
    pub fn execute(&self, input: &[u8]) -> std::result::Result<String, String> {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (self.run)(input))).map_err(|payload| {
            payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic without a message".into())
        })
    }
}

/// An error's first line without its values: words holding a digit (numbers, offsets, hex),
/// a path separator (type names) or a quote become a placeholder, so that the same failure at
/// another offset, or on another value, is not new.
fn shape(text: &str) -> String {
    // salon's errors quote values in backticks: drop what they quote first.
    let line: String = text
        .lines()
        .next()
        .unwrap_or_default()
        .split('`')
        .enumerate()
        .map(|(i, part)| if i % 2 == 1 { "#" } else { part })
        .collect();
    let words: Vec<&str> = line
        .split_whitespace()
        .take(16)
        .map(|w| {
            let value = w.chars().any(|c| c.is_ascii_digit() || matches!(c, '/' | '`' | '"' | '\'' | ':'));
            if value {
                "#"
            } else {
                w
            }
        })
        .collect();
    words.join(" ")
}

fn outcome<T>(r: &std::result::Result<T, impl std::fmt::Display>, ok: impl FnOnce(&T) -> String) -> String {
    match r {
        Ok(v) => format!("ok {}", ok(v)),
        Err(e) => format!("err {}", shape(&e.to_string())),
    }
}

/// Every message of a recording, decoded, and the sensor readings taken from it; the outcome
/// names how many decoded, and the error that stopped reading.
fn read_recording(recording: salon_io::Result<Recording>) -> String {
    let recording = match recording {
        Ok(r) => r,
        Err(e) => return format!("open {}", shape(&e.to_string())),
    };
    let (mut decoded, mut failed, mut stop) = (0usize, BTreeMap::new(), String::new());
    for m in recording {
        match m {
            Ok(m) => match m.channel.decode(&m.data) {
                Ok(v) => {
                    decoded += 1;
                    interpret(&m.channel.type_name, &v);
                }
                Err(e) => *failed.entry(shape(&e.to_string())).or_insert(0usize) += 1,
            },
            Err(e) => stop = shape(&e.to_string()),
        }
    }
    format!("decoded {} failed {:?} stop {stop}", decoded.min(8), failed.keys().collect::<Vec<_>>())
}

/// The sensor layer over a decoded message, as the replay would use it.
fn interpret(type_name: &str, v: &salon_io::Value) -> usize {
    use salon_io::messages as msg;
    let ok = match type_name {
        "sensor_msgs/Imu" => msg::imu(v).is_ok(),
        "nav_msgs/Odometry" => msg::odometry(v).is_ok(),
        "sensor_msgs/PointCloud2" => msg::point_cloud(v).is_ok(),
        "sensor_msgs/Image" => msg::image(v).is_ok(),
        "sensor_msgs/CompressedImage" => msg::compressed_image(v).is_ok(),
        "tf2_msgs/TFMessage" => msg::transforms(v).is_ok(),
        "geometry_msgs/TwistStamped" => msg::twist_stamped(v).is_ok(),
        _ => false,
    };
    ok as usize
}

/// The real data's files under `data` with one of `extensions`, sorted.
fn files(data: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>> {
    let mut out = vec![];
    let mut stack = vec![data.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).with_context(|| format!("cannot read {}", dir.display()))? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| extensions.iter().any(|x| e == *x)) {
                out.push(path);
            }
        }
    }
    out.sort();
    if out.is_empty() {
        bail!("no {} file under {} to seed from", extensions.join("/"), data.display());
    }
    Ok(out)
}

/// Prefixes of a file: real bytes, short enough to parse in microseconds.
fn prefixes(bytes: &[u8]) -> Vec<Vec<u8>> {
    [2048, 8192, 32768].iter().map(|&n| bytes[..n.min(bytes.len())].to_vec()).collect()
}

/// The first messages of the real MCAP files, as (channel, log time, data).
fn real_messages(data: &Path, per_channel: usize) -> Result<Vec<salon_io::RawMessage>> {
    let mut out = vec![];
    for path in files(data, &["mcap"])? {
        let mut counts: BTreeMap<String, usize> = BTreeMap::new();
        for m in Recording::open(&path)?.flatten() {
            let n = counts.entry(m.channel.topic.clone()).or_default();
            if *n < per_channel {
                *n += 1;
                out.push(m);
            }
        }
    }
    Ok(out)
}

/// A small ROS 1 bag (v2.0) holding `messages` in one uncompressed chunk: the real bags'
/// chunks are bz2, whose decoder costs a millisecond to start, so the record layer is fuzzed
/// mostly through this one.
fn small_bag(messages: &[salon_io::RawMessage]) -> Vec<u8> {
    fn record(out: &mut Vec<u8>, fields: &[(&str, &[u8])], data: &[u8]) {
        let mut header = vec![];
        for (name, value) in fields {
            header.extend_from_slice(&((name.len() + 1 + value.len()) as u32).to_le_bytes());
            header.extend_from_slice(name.as_bytes());
            header.push(b'=');
            header.extend_from_slice(value);
        }
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(data);
    }
    let mut chunk = vec![];
    let mut ids: BTreeMap<String, u32> = BTreeMap::new();
    for m in messages {
        let c = &m.channel;
        let next = ids.len() as u32;
        let id = *ids.entry(c.topic.clone()).or_insert_with(|| {
            // A connection's data is its own header: topic, type and definition.
            let info = [
                field("topic", c.topic.as_bytes()),
                field("type", c.type_name.as_bytes()),
                field("message_definition", c.schema.as_bytes()),
            ]
            .concat();
            record(&mut chunk, &[("op", &[0x07]), ("conn", &next.to_le_bytes()), ("topic", c.topic.as_bytes())], &info);
            next
        });
        let (sec, nsec) =
            (m.log_time_ns.div_euclid(1_000_000_000) as u32, m.log_time_ns.rem_euclid(1_000_000_000) as u32);
        let time = [sec.to_le_bytes(), nsec.to_le_bytes()].concat();
        record(&mut chunk, &[("op", &[0x02]), ("conn", &id.to_le_bytes()), ("time", &time)], &m.data);
    }
    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        [&((name.len() + 1 + value.len()) as u32).to_le_bytes()[..], name.as_bytes(), b"=", value].concat()
    }
    let mut out = b"#ROSBAG V2.0\n".to_vec();
    let zero = 0u64.to_le_bytes();
    let counts = [(ids.len() as u32).to_le_bytes(), 1u32.to_le_bytes()];
    record(
        &mut out,
        &[("op", &[0x03]), ("index_pos", &zero), ("conn_count", &counts[0]), ("chunk_count", &counts[1])],
        &[b' '; 64],
    );
    let size = (chunk.len() as u32).to_le_bytes();
    record(&mut out, &[("op", &[0x05]), ("compression", b"none"), ("size", &size)], &chunk);
    out
}

/// A small MCAP with a summary holding `messages`, so that the indexed reader is fuzzed too.
fn small_mcap(messages: &[salon_io::RawMessage], compression: salon_io::Compression) -> Result<Vec<u8>> {
    use salon_io::mcap::{McapWriter, WriteOptions};
    let mut w = McapWriter::new(vec![], WriteOptions { compression, chunk_bytes: 2048, summary: true })?;
    let mut ids = BTreeMap::new();
    for m in messages {
        let c = &m.channel;
        let id = match ids.get(&c.topic) {
            Some(&id) => id,
            None => *ids.entry(c.topic.clone()).or_insert(w.add_channel(&c.topic, &c.type_name, &c.schema)?),
        };
        w.write(id, m.log_time_ns as u64, &m.data)?;
    }
    Ok(w.finish()?)
}

/// Patches of the real PNG images, re-encoded small as PNG (`jpeg` false) or JPEG.
fn image_patches(data: &Path, jpeg: bool) -> Result<Vec<Vec<u8>>> {
    let mut out = vec![];
    for path in files(data, &["png"])? {
        let bytes = std::fs::read(&path)?;
        if bytes.len() < 20_000 && !jpeg {
            out.push(bytes.clone()); // a small real file, whole
        }
        let image = salon_io::image::decode_png(&bytes, &path.display().to_string())?;
        for (w, h) in [(16usize, 12usize), (40, 30)] {
            let (x0, y0) = ((image.width.saturating_sub(w)) / 2, (image.height.saturating_sub(h)) / 2);
            let (w, h) = (w.min(image.width), h.min(image.height));
            let mut rgb = Vec::with_capacity(w * h * 3);
            for y in y0..y0 + h {
                let row = (y * image.width + x0) * 3;
                rgb.extend_from_slice(&image.rgb[row..row + w * 3]);
            }
            let mut encoded = vec![];
            if jpeg {
                jpeg_encoder::Encoder::new(&mut encoded, 80).encode(
                    &rgb,
                    w as u16,
                    h as u16,
                    jpeg_encoder::ColorType::Rgb,
                )?;
            } else {
                let mut e = png::Encoder::new(&mut encoded, w as u32, h as u32);
                e.set_color(png::ColorType::Rgb);
                e.set_depth(png::BitDepth::Eight);
                e.write_header()?.write_image_data(&rgb)?;
            }
            out.push(encoded);
        }
    }
    Ok(out)
}

/// The target `name`, seeded from `data` (the real data folder).
pub fn target(name: &str, data: &Path) -> Result<Target> {
    let t = match name {
        "bag" => {
            let mut seeds = vec![];
            for path in files(data, &["bag"])? {
                let bytes = std::fs::read(&path)?;
                seeds.push(bytes[..8192.min(bytes.len())].to_vec());
                let mut messages: Vec<salon_io::RawMessage> = vec![];
                let mut counts: BTreeMap<String, usize> = BTreeMap::new();
                for m in Recording::open(&path)?.flatten() {
                    let n = counts.entry(m.channel.topic.clone()).or_default();
                    *n += 1;
                    if *n <= 3 {
                        messages.push(m);
                    }
                }
                seeds.push(small_bag(&messages));
            }
            Target {
                name: "bag",
                seeds,
                run: Box::new(|b| {
                    read_recording(Recording::from_reader(Box::new(std::io::Cursor::new(b.to_vec())), "fuzz"))
                }),
            }
        }
        "mcap" => {
            let mut seeds: Vec<Vec<u8>> = vec![];
            for path in files(data, &["mcap"])? {
                seeds.extend(prefixes(&std::fs::read(&path)?));
            }
            let messages = real_messages(data, 3)?;
            for compression in [salon_io::Compression::Zstd, salon_io::Compression::Lz4, salon_io::Compression::None] {
                seeds.push(small_mcap(&messages, compression)?);
            }
            Target { name: "mcap", seeds, run: Box::new(|b| read_recording(Recording::from_bytes(b.to_vec(), "fuzz"))) }
        }
        "cdr" => {
            // The first byte picks a channel (schema) of the real files, the rest is the payload.
            let messages = real_messages(data, 4)?;
            let mut channels: Vec<Arc<Channel>> = vec![];
            let mut seeds = vec![];
            for m in &messages {
                let index = match channels.iter().position(|c| c.topic == m.channel.topic) {
                    Some(i) => i,
                    None => {
                        let c = &m.channel;
                        channels.push(Arc::new(Channel::new(&c.topic, &c.type_name, &c.schema, Ok(Wire::Cdr))));
                        channels.len() - 1
                    }
                };
                seeds.push([&[index as u8][..], &m.data].concat());
            }
            Target {
                name: "cdr",
                seeds,
                run: Box::new(move |b| {
                    let Some((&pick, payload)) = b.split_first() else { return "empty".into() };
                    let channel = &channels[pick as usize % channels.len()];
                    let decoded = channel.decode(payload);
                    let read = decoded.as_ref().map(|v| interpret(&channel.type_name, v)).unwrap_or(0);
                    format!("{} {read}", outcome(&decoded, |_| String::new()))
                }),
            }
        }
        "msgdef" => {
            // The root type on the first line, the definition after it.
            let mut seen = HashSet::new();
            let seeds = real_messages(data, 1)?
                .iter()
                .filter(|m| seen.insert(m.channel.type_name.clone()))
                .map(|m| format!("{}\n{}", m.channel.type_name, m.channel.schema).into_bytes())
                .collect();
            Target {
                name: "msgdef",
                seeds,
                run: Box::new(|b| {
                    let text = String::from_utf8_lossy(b);
                    let (root, definition) = text.split_once('\n').unwrap_or((&text, ""));
                    let parsed = salon_io::msgdef::Registry::parse(root, definition);
                    outcome(&parsed, |_| String::new())
                }),
            }
        }
        "toml" => {
            // The first byte picks the reader: a robot profile, an engine configuration, a label file.
            let mut seeds: Vec<Vec<u8>> =
                salon_pipeline::robots::built_in_texts().map(|(_, t)| [b"\x00", t.as_bytes()].concat()).collect();
            seeds.push([b"\x01", salon_pipeline::config_file::default_toml()?.as_bytes()].concat());
            let label = salon_vision::labels::LabelEntry {
                name: "tree".into(),
                cost: 1.0,
                descriptor: vec![0.5, 0.25, 0.125],
                backbone: "builtin".into(),
                source: "seed".into(),
            };
            let labels = salon_vision::labels::LabelFile { checksum: None, labels: vec![label] };
            seeds.push([b"\x02", labels.to_toml()?.as_bytes()].concat());
            Target {
                name: "toml",
                seeds,
                run: Box::new(|b| {
                    let Some((&pick, rest)) = b.split_first() else { return "empty".into() };
                    let text = String::from_utf8_lossy(rest);
                    match pick % 3 {
                        0 => outcome(&salon_pipeline::profile::Profile::parse(&text, "fuzz"), |_| String::new()),
                        1 => outcome(&salon_pipeline::config_file::parse(&text, "fuzz"), |_| String::new()),
                        _ => outcome(&salon_vision::labels::LabelFile::from_toml(&text, "fuzz"), |f| {
                            f.labels.len().min(4).to_string()
                        }),
                    }
                }),
            }
        }
        "png" => Target {
            name: "png",
            seeds: image_patches(data, false)?,
            run: Box::new(|b| {
                let decoded = salon_io::image::decode_png_within(b, "fuzz", FUZZ_MAX_PIXELS);
                outcome(&decoded, |i| format!("{}", i.width.min(64)))
            }),
        },
        "jpeg" => Target {
            name: "jpeg",
            seeds: image_patches(data, true)?,
            run: Box::new(|b| {
                let decoded = salon_io::image::decode_jpeg_within(b, "fuzz", FUZZ_MAX_PIXELS);
                outcome(&decoded, |i| format!("{}", i.width.min(64)))
            }),
        },
        other => bail!("unknown fuzz target `{other}` (one of {})", TARGETS.join(", ")),
    };
    Ok(t)
}

/// Integers that break parsers: sizes around zero, signs and word boundaries.
const INTERESTING: [u64; 12] =
    [0, 1, 2, 0x7F, 0x80, 0xFF, 0x7FFF, 0xFFFF, 0x7FFF_FFFF, 0xFFFF_FFFF, 0x8000_0000_0000_0000, u64::MAX];

/// One to four mutations of `input`; `other` is a second corpus entry to splice from.
fn mutate(rng: &mut Rng, input: &mut Vec<u8>, other: &[u8]) {
    for _ in 0..1 + rng.below(4) {
        let len = input.len();
        match rng.below(9) {
            0 if len > 0 => {
                let at = rng.below(len);
                input[at] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let at = rng.below(len);
                input[at] = rng.next_u64() as u8;
            }
            2 if len >= 8 => {
                // An interesting integer, 1, 2, 4 or 8 bytes wide, little- or big-endian.
                let width = 1 << rng.below(4);
                let at = rng.below(len - width + 1);
                let v = INTERESTING[rng.below(INTERESTING.len())];
                let bytes = if rng.below(2) == 0 { v.to_le_bytes() } else { v.to_be_bytes() };
                input[at..at + width].copy_from_slice(&bytes[..width]);
            }
            3 if len > 0 => {
                let at = rng.below(len);
                let n = (1 + rng.below(64)).min(len - at);
                input.drain(at..at + n);
            }
            4 if len < MAX_INPUT => {
                let at = rng.below(len + 1);
                let n = 1 + rng.below(32);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                input.splice(at..at, bytes);
            }
            5 if len > 0 && len < MAX_INPUT => {
                // Repeat a range (records and fields appear twice).
                let from = rng.below(len);
                let n = (1 + rng.below(256)).min(len - from);
                let at = rng.below(len + 1);
                let copy = input[from..from + n].to_vec();
                input.splice(at..at, copy);
            }
            6 if len > 0 => input.truncate(rng.below(len)),
            7 if !other.is_empty() => {
                // Splice: a prefix of this input and a suffix of the other.
                let cut = rng.below(len + 1);
                let from = rng.below(other.len());
                input.truncate(cut);
                input.extend_from_slice(&other[from..]);
            }
            _ if len > 0 => {
                let at = rng.below(len);
                let n = (1 + rng.below(8)).min(len - at);
                input[at..at + n].fill(if rng.below(2) == 0 { 0 } else { 0xFF });
            }
            _ => input.push(rng.next_u64() as u8),
        }
        input.truncate(MAX_INPUT);
    }
}

/// What a run found.
#[derive(Debug, Default)]
pub struct FuzzReport {
    pub target: String,
    pub executions: u64,
    pub seconds: f64,
    pub corpus: usize,
    pub outcomes: usize,
    /// Panics: (message, file the input was written to).
    pub crashes: Vec<(String, PathBuf)>,
    /// The slowest execution (seconds).
    pub slowest_s: f64,
}

/// Fuzzes `target` for `runs` executions from `seed`; crashing inputs go to `out/crashes/`.
pub fn fuzz(target: &Target, runs: u64, seed: u64, out: &Path) -> Result<FuzzReport> {
    let mut rng = Rng::new(seed);
    let mut corpus: Vec<Vec<u8>> = target.seeds.clone();
    if corpus.is_empty() {
        bail!("fuzz target `{}` has no seeds", target.name);
    }
    let mut outcomes = HashSet::new();
    let mut crash_kinds = HashSet::new();
    let mut report = FuzzReport { target: target.name.into(), ..Default::default() };
    // Panics are caught and reported; the default hook would print each one.
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for seed_input in &target.seeds {
        if let Ok(o) = target.execute(seed_input) {
            outcomes.insert(o);
        }
    }
    let start = Instant::now();
    let mut input = Vec::with_capacity(MAX_INPUT);
    for execution in 0..runs {
        let pick = rng.below(corpus.len());
        let other = rng.below(corpus.len());
        input.clear();
        input.extend_from_slice(&corpus[pick]);
        mutate(&mut rng, &mut input, &corpus[other]);
        let t0 = Instant::now();
        let result = target.execute(&input);
        report.slowest_s = report.slowest_s.max(t0.elapsed().as_secs_f64());
        match result {
            Ok(o) => {
                if outcomes.insert(o) && corpus.len() < MAX_CORPUS {
                    corpus.push(input.clone());
                }
            }
            Err(message) => {
                if crash_kinds.insert(shape(&message)) {
                    let dir = out.join("crashes");
                    std::fs::create_dir_all(&dir)?;
                    let mut h = std::collections::hash_map::DefaultHasher::new();
                    input.hash(&mut h);
                    let path = dir.join(format!("{}-{:016x}.bin", target.name, h.finish()));
                    salon_io::atomic::write(&path, &input)?;
                    report.crashes.push((format!("execution {execution}: {message}"), path));
                }
            }
        }
    }
    std::panic::set_hook(previous_hook);
    report.executions = runs;
    report.seconds = start.elapsed().as_secs_f64();
    report.corpus = corpus.len();
    report.outcomes = outcomes.len();
    Ok(report)
}
