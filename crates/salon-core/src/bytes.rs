//! A bounds-checked little-endian reader for the crate's binary formats.

use crate::error::{CoreError, Result};

pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8], what: &'static str) -> Self {
        Reader { bytes, pos: 0, what }
    }
    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end =
            self.pos.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
                CoreError::decode(self.what, format!("truncated at byte {} (wanted {n} more)", self.pos))
            })?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    pub fn f32_vec(&mut self, n: usize) -> Result<Vec<f32>> {
        let bytes = self.take(n.checked_mul(4).ok_or_else(|| CoreError::decode(self.what, "size overflow"))?)?;
        Ok(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
    }
    pub fn finish(&self) -> Result<()> {
        if self.pos == self.bytes.len() {
            Ok(())
        } else {
            Err(CoreError::decode(self.what, format!("{} trailing bytes", self.bytes.len() - self.pos)))
        }
    }
}

/// CRC-32 (IEEE 802.3, the polynomial of zlib, PNG and MCAP), by crc32fast: the one CRC of the
/// workspace (salon-io's MCAP and PNG checks use the same crate).
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// Appends the CRC-32 of everything written so far: the last four bytes of a saved file.
pub(crate) fn seal(mut bytes: Vec<u8>) -> Vec<u8> {
    let crc = crc32(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

/// The body of a sealed file, once its trailing CRC-32 matches; a named error when it does not
/// (a file cut off, or changed on disk).
pub(crate) fn unseal<'a>(bytes: &'a [u8], what: &'static str) -> Result<&'a [u8]> {
    let Some(split) = bytes.len().checked_sub(4) else {
        return Err(CoreError::decode(what, format!("truncated: {} bytes, too short for its checksum", bytes.len())));
    };
    let (body, tail) = bytes.split_at(split);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let computed = crc32(body);
    if stored != computed {
        return Err(CoreError::decode(
            what,
            format!(
                "checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is cut off \
                 or was changed after it was written"
            ),
        ));
    }
    Ok(body)
}

/// The part of a saved file to parse: for `version` ≥ `sealed_from` (read from the bytes after
/// the 8-byte magic) the body without its checked CRC-32 trailer, else the bytes as they are.
pub(crate) fn body_of<'a>(bytes: &'a [u8], what: &'static str, sealed_from: u32) -> Result<&'a [u8]> {
    match bytes.get(8..12) {
        Some(v) if u32::from_le_bytes([v[0], v[1], v[2], v[3]]) >= sealed_from => unseal(bytes, what),
        _ => Ok(bytes),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_matches_the_standard_check_value() {
        // The check value of CRC-32/ISO-HDLC for the ASCII digits 1–9 (the catalogue's `check`).
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn a_sealed_file_refuses_any_flipped_bit_and_any_cut() {
        let sealed = seal(b"some saved state".to_vec());
        assert_eq!(unseal(&sealed, "test").unwrap(), b"some saved state");
        for byte in 0..sealed.len() {
            for bit in 0..8 {
                let mut bad = sealed.clone();
                bad[byte] ^= 1 << bit;
                assert!(unseal(&bad, "test").is_err(), "flip at byte {byte} bit {bit} accepted");
            }
        }
        for cut in 0..sealed.len() {
            assert!(unseal(&sealed[..cut], "test").is_err(), "cut at {cut} accepted");
        }
    }
}
