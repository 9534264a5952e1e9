//! Little-endian record parsing shared by the MCAP and ROS 1 readers, and the
//! decompressors they need.

use crate::error::{IoError, Result};
use std::io::Read;

/// A little-endian u32 from exactly four bytes.
pub(crate) fn le_u32(bytes: &[u8]) -> Option<u32> {
    bytes.try_into().ok().map(u32::from_le_bytes)
}

/// A bounds-checked reader over one record's bytes; errors name the record.
#[derive(Clone, Copy)]
pub(crate) struct Cursor<'a> {
    pub buf: &'a [u8],
    pub pos: usize,
    pub what: &'static str,
    /// File offset of `buf[0]`, for error messages.
    pub offset: u64,
}

impl<'a> Cursor<'a> {
    pub fn new(buf: &'a [u8], what: &'static str, offset: u64) -> Cursor<'a> {
        Cursor { buf, pos: 0, what, offset }
    }

    pub fn error(&self, reason: impl Into<String>) -> IoError {
        IoError::Corrupt { what: self.what.to_string(), offset: self.offset + self.pos as u64, reason: reason.into() }
    }

    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.buf.len() - self.pos < n {
            return Err(self.error(format!("needs {n} bytes, {} left", self.buf.len() - self.pos)));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    /// The next `N` bytes as an array.
    pub fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    /// A u32-length-prefixed byte string.
    pub fn bytes32(&mut self) -> Result<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }
}

/// Chunk compression of both formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    None,
    Zstd,
    Lz4,
    Bz2,
}

impl Compression {
    pub fn parse(name: &str) -> Option<Compression> {
        Some(match name {
            "" | "none" => Compression::None,
            "zstd" => Compression::Zstd,
            "lz4" => Compression::Lz4,
            "bz2" => Compression::Bz2,
            _ => return None,
        })
    }
}

/// Decompressed chunks larger than this are taken for corruption (or a decompression bomb).
pub(crate) const MAX_DECOMPRESSED_BYTES: usize = 1 << 31;

/// Decompresses `data`. With `expected` the size must match, and decoding stops once it is
/// passed. On an error the bytes decoded before it are returned with the reason, so that a
/// cut-off chunk still gives back its complete records.
pub(crate) fn decompress(
    data: &[u8],
    compression: Compression,
    expected: Option<usize>,
) -> std::result::Result<Vec<u8>, (Vec<u8>, String)> {
    // The record's size is only a hint for the allocation: a corrupt one must not reserve
    // memory the data cannot fill.
    let limit = expected.unwrap_or(MAX_DECOMPRESSED_BYTES).min(MAX_DECOMPRESSED_BYTES);
    // The expected size is reserved at once, bounded by what the data could plausibly expand
    // to (LZ4 at most about 255 times); without one, a guess that grows.
    let reserve = match expected {
        Some(n) => n.min(limit).min(data.len().saturating_mul(256)).min(1 << 28),
        None => limit.min(data.len().saturating_mul(4)).min(1 << 26),
    };
    let mut out = Vec::with_capacity(reserve);
    let result = match compression {
        Compression::None => {
            out.extend_from_slice(data);
            Ok(())
        }
        // Only MCAP chunks are zstd, and the `mcap` crate reads those.
        Compression::Zstd => Err("zstd is not a ROS 1 bag compression".to_string()),
        Compression::Lz4 => read_all(&mut lz4_flex::frame::FrameDecoder::new(data), &mut out, limit),
        Compression::Bz2 => read_all(&mut bzip2::read::BzDecoder::new(data), &mut out, limit),
    };
    match result {
        Err(e) => Err((out, e)),
        Ok(()) => match expected {
            Some(n) if n != out.len() => {
                let reason = format!("decompressed to {} bytes, the record says {n}", out.len());
                Err((out, reason))
            }
            _ => Ok(out),
        },
    }
}

/// Reads until the end or the first error, keeping what came before it; more than `limit`
/// bytes is an error.
fn read_all(r: &mut dyn Read, out: &mut Vec<u8>, limit: usize) -> std::result::Result<(), String> {
    // Straight into `out` (no bounce buffer), one byte past the limit to tell "exactly the
    // limit" from "more".
    let cap = u64::try_from(limit).unwrap_or(u64::MAX).saturating_add(1);
    match r.take(cap).read_to_end(out) {
        Ok(_) if out.len() > limit => {
            out.truncate(limit);
            Err(format!("decompresses to more than {limit} bytes"))
        }
        Ok(_) => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

/// Reads exactly `buf.len()` bytes or as many as there are; returns how many.
pub(crate) fn read_up_to(r: &mut dyn Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}
