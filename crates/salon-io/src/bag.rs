//! ROS 1 bags, format 2.0 (http://wiki.ros.org/Bags/Format/2.0), read linearly.
//!
//! A record is a header (`name=value` fields with u32 lengths) and data. Chunks
//! hold connection and message-data records, compressed with bz2 or LZ4 (frames)
//! or not at all; the index records after them are not needed for a linear read,
//! so bags whose recording was interrupted (no index) read too.

use crate::bytes::{decompress, le_u32, read_up_to, Compression, Cursor};
use crate::channel::{Channel, Queue, RawMessage, Source};
use crate::error::{IoError, Result};
use crate::wire::Wire;
use std::collections::HashMap;
use std::io::Read;
use std::sync::Arc;

pub const MAGIC: &[u8; 13] = b"#ROSBAG V2.0\n";

const OP_MESSAGE_DATA: u8 = 0x02;
const OP_CHUNK: u8 = 0x05;
const OP_CONNECTION: u8 = 0x07;

const MAX_RECORD_BYTES: usize = 1 << 31;

pub(crate) struct BagSource {
    reader: Box<dyn Read>,
    what: String,
    offset: u64,
    connections: HashMap<u32, Arc<Channel>>,
    queue: Queue,
}

/// The `name=value` fields of a record header.
fn header_fields<'a>(c: &mut Cursor<'a>) -> Result<Vec<(&'a str, &'a [u8])>> {
    let mut fields = vec![];
    while c.pos < c.buf.len() {
        let field = c.bytes32()?;
        let eq = field.iter().position(|&b| b == b'=').ok_or_else(|| c.error("a header field has no `=`"))?;
        let name = std::str::from_utf8(&field[..eq]).map_err(|_| c.error("a header field name is not UTF-8"))?;
        fields.push((name, &field[eq + 1..]));
    }
    Ok(fields)
}

/// The value of a header field, borrowed (while reading records) or owned (the index reader's).
pub(crate) fn get<'a, N: AsRef<str>, V: AsRef<[u8]>>(fields: &'a [(N, V)], name: &str) -> Option<&'a [u8]> {
    fields.iter().find(|(n, _)| n.as_ref() == name).map(|(_, v)| v.as_ref())
}

impl BagSource {
    pub fn new(mut reader: Box<dyn Read>, what: &str) -> Result<BagSource> {
        // The first 8 bytes were read to recognise the format.
        let mut rest = [0u8; 5];
        let n = read_up_to(&mut reader, &mut rest).map_err(|source| IoError::File { path: what.into(), source })?;
        if n < 5 || rest != MAGIC[8..] {
            return Err(IoError::Format { path: what.into(), reason: "not a ROS bag of version 2.0".into() });
        }
        Ok(BagSource {
            reader,
            what: what.to_string(),
            offset: 13,
            connections: HashMap::new(),
            queue: Queue::default(),
        })
    }

    fn corrupt(&self, offset: u64, reason: impl Into<String>) -> IoError {
        IoError::Corrupt { what: format!("{} (ROS bag)", self.what), offset, reason: reason.into() }
    }

    /// Reads `n` bytes; on a short read returns what there was and the error.
    fn read_part(&mut self, n: usize, at: u64, what: &str) -> Result<std::result::Result<Vec<u8>, Vec<u8>>> {
        if n > MAX_RECORD_BYTES {
            return Err(self.corrupt(at, format!("{what} claims {n} bytes")));
        }
        // Grown as the bytes arrive, so that a corrupt length cannot allocate what is not there.
        let mut buf = vec![];
        let got =
            (&mut self.reader).take(n as u64).read_to_end(&mut buf).map_err(|e| self.corrupt(at, e.to_string()))?;
        if got < n {
            return Ok(Err(buf));
        }
        Ok(Ok(buf))
    }

    fn read_u32(&mut self, at: u64) -> Result<Option<u32>> {
        let mut b = [0u8; 4];
        match read_up_to(&mut self.reader, &mut b).map_err(|e| self.corrupt(at, e.to_string()))? {
            0 => Ok(None),
            4 => Ok(Some(u32::from_le_bytes(b))),
            _ => Err(self.corrupt(at, "the file ends inside a record length (cut off?)")),
        }
    }

    /// Reads the next top-level record; false at the end of the file.
    fn read_top_record(&mut self) -> Result<bool> {
        let start = self.offset;
        let Some(header_len) = self.read_u32(start)? else { return Ok(false) };
        let header = self
            .read_part(header_len as usize, start, "a record header")?
            .map_err(|_| self.corrupt(start, "the file ends inside a record header (cut off?)"))?;
        let data_len = self
            .read_u32(start)?
            .ok_or_else(|| self.corrupt(start, "the file ends after a record header (cut off?)"))?;
        let data = self.read_part(data_len as usize, start, "record data")?;
        self.offset += 8 + header_len as u64 + data_len as u64;
        let mut c = Cursor::new(&header, "ROS bag record header", start + 4);
        let fields = header_fields(&mut c)?;
        let op = get(&fields, "op").and_then(|v| v.first().copied()).ok_or_else(|| c.error("a record without `op`"))?;
        let data_at = start + 8 + header_len as u64;
        match data {
            Ok(data) => {
                if op == OP_CHUNK {
                    self.chunk(&fields, &data, data_at, false)?;
                } else {
                    self.record(op, &fields, &data, data_at)?;
                }
                Ok(true)
            }
            Err(partial) => {
                if op == OP_CHUNK {
                    let _ = self.chunk(&fields, &partial, data_at, true);
                }
                Err(self.corrupt(
                    start,
                    format!("record of {data_len} data bytes is cut off after {} (the file ends here)", partial.len()),
                ))
            }
        }
    }

    fn record(&mut self, op: u8, fields: &[(&str, &[u8])], data: &[u8], at: u64) -> Result<()> {
        let conn = || get(fields, "conn").and_then(le_u32).ok_or_else(|| self.corrupt(at, "no `conn` field"));
        match op {
            OP_CONNECTION => {
                let id = conn()?;
                if self.connections.contains_key(&id) {
                    return Ok(()); // the index section repeats every connection
                }
                let topic = String::from_utf8_lossy(get(fields, "topic").unwrap_or_default()).into_owned();
                let mut c = Cursor::new(data, "ROS bag connection header", at);
                let info = header_fields(&mut c)?;
                let text = |n: &str| String::from_utf8_lossy(get(&info, n).unwrap_or_default()).into_owned();
                let channel = Channel::new(&topic, &text("type"), &text("message_definition"), Ok(Wire::Ros1));
                self.connections.insert(id, Arc::new(channel));
            }
            OP_MESSAGE_DATA => {
                let id = conn()?;
                let time = get(fields, "time").filter(|v| v.len() == 8).ok_or_else(|| self.corrupt(at, "no `time`"))?;
                let (sec, nsec) = (le_u32(&time[..4]), le_u32(&time[4..]));
                let (Some(sec), Some(nsec)) = (sec, nsec) else { return Err(self.corrupt(at, "a bad `time`")) };
                let (sec, nsec) = (sec as i64, nsec as i64);
                let channel =
                    self.connections.get(&id).cloned().ok_or_else(|| {
                        self.corrupt(at, format!("message on connection {id}, which was never defined"))
                    })?;
                self.queue.pending.push_back(Ok(RawMessage {
                    channel,
                    log_time_ns: sec * 1_000_000_000 + nsec,
                    data: data.to_vec(),
                }));
            }
            _ => {} // bag header, index data, chunk info
        }
        Ok(())
    }

    fn chunk(&mut self, fields: &[(&str, &[u8])], data: &[u8], at: u64, cut: bool) -> Result<()> {
        let name = String::from_utf8_lossy(get(fields, "compression").unwrap_or(b"none")).into_owned();
        let compression = Compression::parse(&name)
            .filter(|&k| k != Compression::Zstd)
            .ok_or_else(|| self.corrupt(at, format!("unsupported chunk compression `{name}`")))?;
        let size = get(fields, "size").and_then(le_u32);
        let (records, failure) = match decompress(data, compression, size.filter(|_| !cut).map(|s| s as usize)) {
            Ok(r) => (r, None),
            Err((partial, reason)) => (partial, Some(reason)),
        };
        let mut c = Cursor::new(&records, "ROS bag chunk records", at);
        loop {
            // A record is a length-prefixed header and length-prefixed data; one cut off at the end
            // of a salvaged chunk is left out.
            let mut next = c;
            let (Ok(header), Ok(body)) = (next.bytes32(), next.bytes32()) else { break };
            let header_at = at + c.pos as u64 + 4;
            let data_at = at + (next.pos - body.len()) as u64;
            c = next;
            let mut h = Cursor::new(header, "ROS bag record header", header_at);
            let inner = header_fields(&mut h)?;
            let op =
                get(&inner, "op").and_then(|v| v.first().copied()).ok_or_else(|| h.error("a record without `op`"))?;
            self.record(op, &inner, body, data_at)?;
        }
        match failure {
            Some(reason) if !cut => Err(self.corrupt(at, format!("chunk does not decompress: {reason}"))),
            _ => Ok(()),
        }
    }
}

impl Source for BagSource {
    fn read_record(&mut self) -> Result<bool> {
        self.read_top_record()
    }
    fn queue(&mut self) -> &mut Queue {
        &mut self.queue
    }
}

/// Owned header fields of one record.
pub(crate) type Fields = Vec<(String, Vec<u8>)>;

/// Record-at-a-time access to a bag file, for reading its index.
pub(crate) struct RecordReader {
    file: std::io::BufReader<std::fs::File>,
}

pub(crate) fn record_reader(file: std::fs::File) -> RecordReader {
    RecordReader { file: std::io::BufReader::new(file) }
}

impl RecordReader {
    pub fn seek(&mut self, at: u64) -> Option<()> {
        use std::io::Seek;
        self.file.seek(std::io::SeekFrom::Start(at)).ok().map(|_| ())
    }

    /// A u32 length and that many bytes.
    fn sized(&mut self) -> Option<Vec<u8>> {
        let mut len = [0u8; 4];
        self.file.read_exact(&mut len).ok()?;
        let n = u32::from_le_bytes(len) as usize;
        if n > MAX_RECORD_BYTES {
            return None;
        }
        let mut bytes = vec![];
        (&mut self.file).take(n as u64).read_to_end(&mut bytes).ok()?;
        (bytes.len() == n).then_some(bytes)
    }

    /// The next record's header fields and data.
    pub fn next_record(&mut self) -> Option<(Fields, Vec<u8>)> {
        let header = self.sized()?;
        let data = self.sized()?;
        let mut c = Cursor::new(&header, "ROS bag record header", 0);
        let fields = header_fields(&mut c).ok()?;
        Some((fields.into_iter().map(|(n, v)| (n.to_string(), v.to_vec())).collect(), data))
    }
}
