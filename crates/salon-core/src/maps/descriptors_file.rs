//! A descriptor map on disk (the labeler's and the tests' fixtures).

use crate::error::{CoreError, Result};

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
