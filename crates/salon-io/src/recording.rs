//! Reading a recording, ROS 1 bag or MCAP, as one stream of raw messages: an MCAP file
//! with a summary in log-time order (by its chunk indexes), anything else in file order. Each message carries its channel: topic, type, and the schema text the
//! file gave for it, from which [`crate::channel::Channel::decode`] decodes it.
//!
//! A cut-off or corrupt file gives back every complete message before the damage,
//! then one error that says where reading stopped; the stream ends there.

use crate::channel::{RawMessage, Source};
use crate::error::{IoError, Result};
use std::io::{BufReader, Read};
use std::path::Path;

/// A recording opened for reading.
pub struct Recording {
    source: Box<dyn Source>,
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Mcap,
    RosBag,
}

impl Recording {
    /// Opens a `.mcap` file, a ROS 1 `.bag`, or a rosbag2 directory (its one `.mcap`).
    pub fn open(path: &Path) -> Result<Recording> {
        let path = if path.is_dir() { single_mcap_in(path)? } else { path.to_path_buf() };
        let shown = path.display().to_string();
        let file = std::fs::File::open(&path).map_err(|source| IoError::File { path: shown.clone(), source })?;
        Recording::seekable(Box::new(BufReader::with_capacity(1 << 20, file)), &shown)
    }

    /// Reads a recording held in memory: an MCAP file with a summary in log-time order, any
    /// other as [`Recording::from_reader`] does.
    pub fn from_bytes(bytes: Vec<u8>, what: &str) -> Result<Recording> {
        if bytes.starts_with(&crate::mcap::MAGIC) {
            let source = crate::mcap::McapSource::from_bytes(bytes, what);
            return Ok(Recording { source: Box::new(source), format: Format::Mcap });
        }
        Recording::seekable(Box::new(std::io::Cursor::new(bytes)), what)
    }

    /// A recording that can be sought in: an MCAP file is read by its summary when it has one.
    fn seekable(mut reader: Box<dyn crate::mcap::ReadSeek>, what: &str) -> Result<Recording> {
        let mut magic = [0u8; 8];
        let n = crate::bytes::read_up_to(&mut reader, &mut magic)
            .map_err(|source| IoError::File { path: what.to_string(), source })?;
        if n == 8 && magic == crate::mcap::MAGIC {
            let source = crate::mcap::McapSource::from_file(reader, what)?;
            return Ok(Recording { source: Box::new(source), format: Format::Mcap });
        }
        Recording::from_magic(reader, magic, n, what)
    }

    /// Reads a recording from any byte stream (`what` names it in errors).
    pub fn from_reader(mut reader: Box<dyn Read>, what: &str) -> Result<Recording> {
        let mut magic = [0u8; 8];
        let n = crate::bytes::read_up_to(&mut reader, &mut magic)
            .map_err(|source| IoError::File { path: what.to_string(), source })?;
        if n == 8 && magic == crate::mcap::MAGIC {
            let source = crate::mcap::McapSource::linear(reader, what, magic.len() as u64, None);
            return Ok(Recording { source: Box::new(source), format: Format::Mcap });
        }
        Recording::from_magic(reader, magic, n, what)
    }

    /// Anything but MCAP, after its first `n` bytes `magic`.
    fn from_magic(reader: Box<dyn Read>, magic: [u8; 8], n: usize, what: &str) -> Result<Recording> {
        if n == 8 && magic == crate::bag::MAGIC[..8] {
            let source = crate::bag::BagSource::new(reader, what)?;
            return Ok(Recording { source: Box::new(source), format: Format::RosBag });
        }
        Err(IoError::Format { path: what.to_string(), reason: "neither an MCAP file nor a ROS 1 bag (v2.0)".into() })
    }
}

impl Iterator for Recording {
    type Item = Result<RawMessage>;
    fn next(&mut self) -> Option<Result<RawMessage>> {
        self.source.next_message()
    }
}

fn single_mcap_in(dir: &Path) -> Result<std::path::PathBuf> {
    let entries = std::fs::read_dir(dir).map_err(|source| IoError::File { path: dir.display().to_string(), source })?;
    let mut found: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap" || x == "bag"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(IoError::Format {
            path: dir.display().to_string(),
            reason: "the directory holds no .mcap or .bag".into(),
        }),
        n => Err(IoError::Format {
            path: dir.display().to_string(),
            reason: format!("the directory holds {n} recordings; name one"),
        }),
    }
}

/// The first and last message times of a recording, from its index alone (an MCAP
/// summary's statistics, a bag's chunk infos), without reading the messages. None
/// when the file has no index (cut off, or written without a summary).
pub fn time_span(path: &Path) -> Option<(i64, i64)> {
    let path = if path.is_dir() { single_mcap_in(path).ok()? } else { path.to_path_buf() };
    let mut f = std::fs::File::open(&path).ok()?;
    let mut magic = [0u8; 13];
    f.read_exact(&mut magic).ok()?;
    if magic[..8] == crate::mcap::MAGIC {
        let stats = crate::mcap::summary_of(Box::new(f))?.stats?;
        return Some((stats.message_start_time as i64, stats.message_end_time as i64));
    }
    if &magic == crate::bag::MAGIC {
        // The bag header's `index_pos`, then chunk-info records with start_time and end_time.
        let mut c = crate::bag::record_reader(f);
        let (fields, _) = c.next_record()?;
        let index_pos = u64::from_le_bytes(crate::bag::get(&fields, "index_pos")?.try_into().ok()?);
        if index_pos == 0 {
            return None;
        }
        c.seek(index_pos)?;
        let mut span: Option<(i64, i64)> = None;
        while let Some((fields, _)) = c.next_record() {
            if crate::bag::get(&fields, "op") != Some(&[0x06][..]) {
                continue;
            }
            let time = |name: &str| -> Option<i64> {
                let v = crate::bag::get(&fields, name)?;
                let sec = u32::from_le_bytes(v.get(..4)?.try_into().ok()?) as i64;
                let nsec = u32::from_le_bytes(v.get(4..8)?.try_into().ok()?) as i64;
                Some(sec * 1_000_000_000 + nsec)
            };
            let (s, e) = (time("start_time")?, time("end_time")?);
            span = Some(span.map_or((s, e), |(a, b)| (a.min(s), b.max(e))));
        }
        return span;
    }
    None
}
