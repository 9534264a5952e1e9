//! MCAP (https://mcap.dev/spec), read in log-time order and written chunked with a summary.
//!
//! A file with a summary (chunk indexes) is read in log-time order, as the official readers
//! do: chunks are opened by their start time and their messages merged, so messages written
//! out of order (which MCAP allows) come out sorted. A file without one (cut off, or written
//! without a summary) is read linearly, record by record, in file order; chunks may be
//! uncompressed, zstd or LZ4.
//! The writer puts schemas and channels into the chunk where they are first used,
//! writes a message index after each chunk, and a summary (schemas, channels,
//! statistics, chunk indexes, offsets) that Foxglove uses to seek.

use crate::bytes::{decompress, read_up_to, Compression, Cursor};
use crate::channel::{Channel, Queue, RawMessage, Source};
use crate::error::{IoError, Result};
use crate::wire::Wire;
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Write};
use std::sync::Arc;

pub const MAGIC: [u8; 8] = *b"\x89MCAP0\r\n";

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_MESSAGE_INDEX: u8 = 0x07;
const OP_CHUNK_INDEX: u8 = 0x08;
const OP_STATISTICS: u8 = 0x0B;
const OP_SUMMARY_OFFSET: u8 = 0x0E;
const OP_DATA_END: u8 = 0x0F;

/// Larger records are taken for corruption rather than allocated.
const MAX_RECORD_BYTES: u64 = 1 << 33;

pub(crate) struct McapSource {
    reader: Box<dyn Read>,
    /// Reading by the summary's chunk indexes, in log-time order (else linearly).
    indexed: Option<Indexed>,
    what: String,
    /// File offset of the next record.
    offset: u64,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, Arc<Channel>>,
    queue: Queue,
}

impl McapSource {
    pub fn new(reader: Box<dyn Read>, what: &str) -> McapSource {
        McapSource {
            reader,
            indexed: None,
            what: what.to_string(),
            offset: 8,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            queue: Queue::default(),
        }
    }

    /// A file read in log-time order by its summary's chunk indexes, when it has them; None
    /// (read it linearly) when it has no usable summary.
    pub fn indexed(mut file: Box<dyn ReadSeek>, what: &str) -> Option<McapSource> {
        use std::io::{Seek, SeekFrom};
        let len = file.seek(SeekFrom::End(0)).ok()?;
        let read_at = |f: &mut Box<dyn ReadSeek>, at: u64, n: u64| -> Option<Vec<u8>> {
            f.seek(SeekFrom::Start(at)).ok()?;
            let mut b = vec![];
            f.take(n).read_to_end(&mut b).ok()?;
            (b.len() as u64 == n).then_some(b)
        };
        let tail = read_at(&mut file, len.checked_sub(8 + 29)?, 29 + 8)?;
        if tail[29..] != MAGIC || tail[0] != OP_FOOTER {
            return None;
        }
        let summary_start = u64::from_le_bytes(tail[9..17].try_into().ok()?);
        let footer_start = len - 8 - 29;
        if summary_start < 8 || summary_start >= footer_start {
            return None;
        }
        let summary = read_at(&mut file, summary_start, footer_start - summary_start)?;
        let mut source = McapSource::new(Box::new(std::io::empty()), what);
        let mut chunks = vec![];
        let mut c = Cursor::new(&summary, "MCAP summary", summary_start);
        while c.buf.len() - c.pos >= 9 {
            let (op, n) = (c.u8().ok()?, c.u64().ok()?);
            let at = summary_start + c.pos as u64;
            let body = c.take(usize::try_from(n).ok()?).ok()?;
            match op {
                OP_SCHEMA | OP_CHANNEL => source.record(op, body, at).ok()?,
                OP_CHUNK_INDEX => {
                    let mut r = Cursor::new(body, "MCAP chunk index", at);
                    let start_ns = r.u64().ok()?;
                    let _end_ns = r.u64().ok()?;
                    let offset = r.u64().ok()?;
                    let length = r.u64().ok()?;
                    if offset.checked_add(length)? > summary_start || length < 9 {
                        return None;
                    }
                    chunks.push(IndexedChunk { start_ns, offset, length });
                }
                _ => {}
            }
        }
        if chunks.is_empty() {
            return None;
        }
        // By start time; equal starts in file order, so that ties keep the writer's order.
        chunks.sort_by_key(|k| (k.start_ns, k.offset));
        chunks.reverse();
        source.indexed = Some(Indexed { file, chunks, heap: std::collections::BinaryHeap::new() });
        Some(source)
    }

    /// The next message in log-time order: from the merged chunks, opening the next chunk first
    /// whenever it may hold an earlier message than any already open.
    fn read_indexed(&mut self) -> Result<bool> {
        use std::io::{Seek, SeekFrom};
        let Some(state) = self.indexed.as_mut() else { return Ok(false) };
        let earliest_open = state.heap.peek().map(|m| m.0.log_time_ns);
        let next_start = state.chunks.last().map(|k| k.start_ns as i64);
        let open_next = match (earliest_open, next_start) {
            (_, None) => false,
            (None, Some(_)) => true,
            (Some(t), Some(start)) => start <= t,
        };
        if !open_next {
            let Some(std::cmp::Reverse(m)) = state.heap.pop() else { return Ok(false) };
            self.queue.pending.push_back(Ok(m.message));
            return Ok(true);
        }
        let chunk = state.chunks.pop().expect("checked above");
        // The index's length was checked against the file's size: it can be reserved at once,
        // which spares the doublings (copies) of a growing buffer.
        let mut body = Vec::with_capacity(usize::try_from(chunk.length).unwrap_or(0));
        let read = state
            .file
            .seek(SeekFrom::Start(chunk.offset))
            .and_then(|_| (&mut state.file).take(chunk.length).read_to_end(&mut body));
        if let Err(e) = read {
            return Err(self.corrupt(chunk.offset, e.to_string()));
        }
        if body.len() as u64 != chunk.length || body[0] != OP_CHUNK {
            return Err(self.corrupt(chunk.offset, "the chunk index points at no chunk"));
        }
        self.chunk(&body[9..], chunk.offset + 9, false)?;
        let state = self.indexed.as_mut().expect("indexed");
        for (i, m) in self.queue.pending.drain(..).enumerate() {
            let message = m?;
            let file_order = (chunk.offset, i as u64);
            state.heap.push(std::cmp::Reverse(Ordered { log_time_ns: message.log_time_ns, file_order, message }));
        }
        Ok(true)
    }

    fn corrupt(&self, offset: u64, reason: impl Into<String>) -> IoError {
        IoError::Corrupt { what: format!("{} (MCAP)", self.what), offset, reason: reason.into() }
    }

    /// Reads the next top-level record. False at the end of the data section.
    fn read_top_record(&mut self) -> Result<bool> {
        let start = self.offset;
        let mut head = [0u8; 9];
        let got = read_up_to(&mut self.reader, &mut head).map_err(|e| self.corrupt(start, e.to_string()))?;
        if got == 0 {
            return Err(self.corrupt(start, "the file ends here without a footer (cut off?)"));
        }
        if got < 9 {
            return Err(self.corrupt(start, "the file ends inside a record header (cut off?)"));
        }
        let mut c = Cursor::new(&head, "MCAP record header", start);
        let (op, len) = (c.u8()?, c.u64()?);
        if len > MAX_RECORD_BYTES {
            return Err(self.corrupt(start, format!("record 0x{op:02x} claims {len} bytes")));
        }
        // Grown as the bytes arrive beyond the first 64 MiB, so that a corrupt length cannot
        // allocate what is not there.
        let mut body = Vec::with_capacity(usize::try_from(len.min(1 << 26)).unwrap_or(0));
        let got =
            (&mut self.reader).take(len).read_to_end(&mut body).map_err(|e| self.corrupt(start, e.to_string()))?;
        if (got as u64) < len {
            let reason = format!("record 0x{op:02x} of {len} bytes is cut off after {got} (the file ends here)");
            if op == OP_CHUNK {
                body.truncate(got);
                // Give back the complete messages of the cut chunk; its own error is the cut.
                let _ = self.chunk(&body, start + 9, true);
            }
            return Err(self.corrupt(start, reason));
        }
        self.offset += 9 + len;
        match op {
            OP_FOOTER | OP_DATA_END => return Ok(false),
            OP_CHUNK => self.chunk(&body, start + 9, false)?,
            _ => self.record(op, &body, start + 9)?,
        }
        Ok(true)
    }

    /// Schema, channel and message records (at the top level or inside a chunk).
    fn record(&mut self, op: u8, body: &[u8], offset: u64) -> Result<()> {
        let mut c = Cursor::new(body, "MCAP record", offset);
        match op {
            OP_SCHEMA => {
                let id = c.u16()?;
                let name = c.string()?;
                let encoding = c.string()?;
                let data = c.bytes32()?.to_vec();
                self.schemas.insert(id, (name, encoding, data));
            }
            OP_CHANNEL => {
                let id = c.u16()?;
                let schema_id = c.u16()?;
                let topic = c.string()?;
                let message_encoding = c.string()?;
                let channel = match self.schemas.get(&schema_id) {
                    Some((name, schema_encoding, data)) => {
                        let wire = match (schema_encoding.as_str(), message_encoding.as_str()) {
                            ("ros2msg", "cdr") => Ok(Wire::Cdr),
                            ("ros1msg", "ros1") => Ok(Wire::Ros1),
                            (s, m) => {
                                Err(format!("schema encoding `{s}` with message encoding `{m}` is not supported"))
                            }
                        };
                        Channel::new(&topic, name, &String::from_utf8_lossy(data), wire)
                    }
                    None => Channel::new(&topic, "unknown", "", Err(format!("schema {schema_id} is not in the file"))),
                };
                self.channels.insert(id, Arc::new(channel));
            }
            OP_MESSAGE => {
                let channel_id = c.u16()?;
                let _sequence = c.u32()?;
                let log_time = c.u64()?;
                let _publish_time = c.u64()?;
                let data = c.rest().to_vec();
                let channel = self
                    .channels
                    .get(&channel_id)
                    .cloned()
                    .ok_or_else(|| c.error(format!("message on channel {channel_id}, which was never defined")))?;
                self.queue.pending.push_back(Ok(RawMessage { channel, log_time_ns: log_time as i64, data }));
            }
            _ => {}
        }
        Ok(())
    }

    /// Decompresses a chunk and reads its records. `cut`: the chunk is incomplete,
    /// keep whatever whole records its prefix decompresses to.
    fn chunk(&mut self, body: &[u8], offset: u64, cut: bool) -> Result<()> {
        let mut c = Cursor::new(body, "MCAP chunk", offset);
        let _start_time = c.u64()?;
        let _end_time = c.u64()?;
        let uncompressed_size = c.u64()?;
        let uncompressed_crc = c.u32()?;
        let compression_name = c.string()?;
        let compression = Compression::parse(&compression_name)
            .filter(|&k| k != Compression::Bz2)
            .ok_or_else(|| c.error(format!("unsupported chunk compression `{compression_name}`")))?;
        let declared = c.u64()?;
        let records_offset = offset + c.pos as u64;
        let compressed = if cut { c.rest() } else { c.take(declared as usize)? };
        let (records, failure) = match decompress(compressed, compression, (!cut).then_some(uncompressed_size as usize))
        {
            Ok(r) => (r, None),
            Err((partial, reason)) => (partial, Some(reason)),
        };
        if failure.is_none() && !cut && uncompressed_crc != 0 && crc32fast::hash(&records) != uncompressed_crc {
            return Err(self.corrupt(records_offset, "chunk CRC mismatch"));
        }
        let mut r = Cursor::new(&records, "MCAP chunk records", records_offset);
        while r.buf.len() - r.pos >= 9 {
            let op = r.u8()?;
            let len = r.u64()? as usize;
            if r.buf.len() - r.pos < len {
                break;
            }
            let at = records_offset + r.pos as u64;
            let body = r.take(len)?;
            self.record(op, body, at)?;
        }
        match failure {
            Some(reason) if !cut => Err(self.corrupt(records_offset, format!("chunk does not decompress: {reason}"))),
            _ => Ok(()),
        }
    }
}

/// A file, or bytes in memory, read by seeking.
pub(crate) trait ReadSeek: Read + std::io::Seek {}
impl<T: Read + std::io::Seek> ReadSeek for T {}

/// Where an indexed file's chunks are.
struct IndexedChunk {
    start_ns: u64,
    offset: u64,
    /// The whole chunk record, opcode and length included.
    length: u64,
}

/// The state of reading by the index: the file, the chunks not yet opened (latest start first,
/// so the next is popped from the end), and the messages of the open ones.
struct Indexed {
    file: Box<dyn ReadSeek>,
    chunks: Vec<IndexedChunk>,
    heap: std::collections::BinaryHeap<std::cmp::Reverse<Ordered>>,
}

/// A message ordered by log time, then by its place in the file (its chunk's offset and its
/// rank in the chunk): messages of equal time come out in the order they were written.
struct Ordered {
    log_time_ns: i64,
    file_order: (u64, u64),
    message: RawMessage,
}
impl PartialEq for Ordered {
    fn eq(&self, o: &Self) -> bool {
        (self.log_time_ns, self.file_order) == (o.log_time_ns, o.file_order)
    }
}
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Ordered {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.log_time_ns, self.file_order).cmp(&(o.log_time_ns, o.file_order))
    }
}

impl Source for McapSource {
    fn read_record(&mut self) -> Result<bool> {
        if self.indexed.is_some() {
            return self.read_indexed();
        }
        self.read_top_record()
    }
    fn queue(&mut self) -> &mut Queue {
        &mut self.queue
    }
}

/// How the writer compresses its chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteOptions {
    pub compression: Compression,
    /// A chunk is closed once its uncompressed records reach this size.
    pub chunk_bytes: usize,
    /// Write the summary section (needed for seeking; readers cope without it).
    pub summary: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions { compression: Compression::Zstd, chunk_bytes: 1 << 20, summary: true }
    }
}

struct OpenChunk {
    records: Vec<u8>,
    start_ns: u64,
    end_ns: u64,
    /// Per channel: (log time, offset of the message record in `records`).
    index: BTreeMap<u16, Vec<(u64, u64)>>,
}

/// Writes an MCAP file of ROS 2 (CDR) messages.
pub struct McapWriter<W: Write> {
    out: W,
    offset: u64,
    options: WriteOptions,
    schemas: Vec<Vec<u8>>,
    schema_ids: HashMap<String, u16>,
    channels: Vec<Vec<u8>>,
    /// Per channel: its schema's id, and whether the channel's definition is in the file yet.
    channel_schema: Vec<(u16, bool)>,
    chunk: OpenChunk,
    chunk_indexes: Vec<Vec<u8>>,
    sequence: Vec<u32>,
    counts: BTreeMap<u16, u64>,
    span_ns: Option<(u64, u64)>,
}

fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = Vec::with_capacity(body.len() + 9);
    r.push(op);
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

impl<W: Write> McapWriter<W> {
    pub fn new(mut out: W, options: WriteOptions) -> Result<McapWriter<W>> {
        let mut header = vec![];
        put_str(&mut header, "ros2");
        put_str(&mut header, "salon");
        let head = [&MAGIC[..], &record(OP_HEADER, &header)].concat();
        out.write_all(&head).map_err(write_error)?;
        Ok(McapWriter {
            out,
            offset: head.len() as u64,
            options,
            schemas: vec![],
            schema_ids: HashMap::new(),
            channels: vec![],
            channel_schema: vec![],
            chunk: OpenChunk { records: vec![], start_ns: u64::MAX, end_ns: 0, index: BTreeMap::new() },
            chunk_indexes: vec![],
            sequence: vec![],
            counts: BTreeMap::new(),
            span_ns: None,
        })
    }

    /// A channel of `type_name` (e.g. `nav_msgs/msg/OccupancyGrid`) with its ros2msg schema text.
    /// Returns the channel id for [`McapWriter::write`].
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema: &str) -> u16 {
        let schema_id = *self.schema_ids.entry(type_name.to_string()).or_insert_with(|| {
            let id = self.schemas.len() as u16 + 1;
            let mut body = id.to_le_bytes().to_vec();
            put_str(&mut body, type_name);
            put_str(&mut body, "ros2msg");
            put_str(&mut body, schema);
            self.schemas.push(record(OP_SCHEMA, &body));
            id
        });
        let id = self.channels.len() as u16 + 1;
        let mut body = id.to_le_bytes().to_vec();
        body.extend_from_slice(&schema_id.to_le_bytes());
        put_str(&mut body, topic);
        put_str(&mut body, "cdr");
        body.extend_from_slice(&0u32.to_le_bytes()); // no metadata
        self.channels.push(record(OP_CHANNEL, &body));
        self.channel_schema.push((schema_id, false));
        self.sequence.push(0);
        id
    }

    /// Appends one message (CDR bytes) at `log_time_ns`.
    pub fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<()> {
        let c = (channel as usize)
            .checked_sub(1)
            .filter(|&c| c < self.channels.len())
            .ok_or_else(|| IoError::Invalid { field: "channel".into(), reason: format!("{channel} was not added") })?;
        let (schema_id, written) = &mut self.channel_schema[c];
        if !*written {
            // The schema goes with its first channel; repeating it is allowed and keeps this simple.
            self.chunk.records.extend_from_slice(&self.schemas[*schema_id as usize - 1]);
            self.chunk.records.extend_from_slice(&self.channels[c]);
            *written = true;
        }
        let mut body = Vec::with_capacity(data.len() + 22);
        body.extend_from_slice(&channel.to_le_bytes());
        body.extend_from_slice(&self.sequence[c].to_le_bytes());
        body.extend_from_slice(&log_time_ns.to_le_bytes());
        body.extend_from_slice(&log_time_ns.to_le_bytes());
        body.extend_from_slice(data);
        self.sequence[c] = self.sequence[c].wrapping_add(1);
        let at = self.chunk.records.len() as u64;
        self.chunk.records.extend_from_slice(&record(OP_MESSAGE, &body));
        self.chunk.index.entry(channel).or_default().push((log_time_ns, at));
        self.chunk.start_ns = self.chunk.start_ns.min(log_time_ns);
        self.chunk.end_ns = self.chunk.end_ns.max(log_time_ns);
        *self.counts.entry(channel).or_default() += 1;
        let (lo, hi) = self.span_ns.unwrap_or((log_time_ns, log_time_ns));
        self.span_ns = Some((lo.min(log_time_ns), hi.max(log_time_ns)));
        if self.chunk.records.len() >= self.options.chunk_bytes {
            self.flush_chunk()?;
        }
        Ok(())
    }

    fn emit(&mut self, bytes: &[u8]) -> Result<()> {
        self.out.write_all(bytes).map_err(write_error)?;
        self.offset += bytes.len() as u64;
        Ok(())
    }

    fn flush_chunk(&mut self) -> Result<()> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(
            &mut self.chunk,
            OpenChunk { records: vec![], start_ns: u64::MAX, end_ns: 0, index: BTreeMap::new() },
        );
        let (name, compressed): (&str, std::borrow::Cow<[u8]>) = match self.options.compression {
            Compression::Zstd => (
                "zstd",
                ruzstd::encoding::compress_to_vec(&chunk.records[..], ruzstd::encoding::CompressionLevel::Fastest)
                    .into(),
            ),
            Compression::Lz4 => {
                let mut enc = lz4_flex::frame::FrameEncoder::new(vec![]);
                enc.write_all(&chunk.records).map_err(write_error)?;
                ("lz4", enc.finish().map_err(|e| write_error(std::io::Error::other(e.to_string())))?.into())
            }
            _ => ("", chunk.records.as_slice().into()),
        };
        let mut body = vec![];
        body.extend_from_slice(&chunk.start_ns.to_le_bytes());
        body.extend_from_slice(&chunk.end_ns.to_le_bytes());
        body.extend_from_slice(&(chunk.records.len() as u64).to_le_bytes());
        body.extend_from_slice(&crc32fast::hash(&chunk.records).to_le_bytes());
        put_str(&mut body, name);
        body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        body.extend_from_slice(&compressed);
        let chunk_start = self.offset;
        let chunk_record = record(OP_CHUNK, &body);
        self.emit(&chunk_record)?;
        let index_start = self.offset;
        let mut offsets = vec![];
        for (channel, entries) in &chunk.index {
            let mut b = channel.to_le_bytes().to_vec();
            b.extend_from_slice(&((entries.len() * 16) as u32).to_le_bytes());
            for (t, o) in entries {
                b.extend_from_slice(&t.to_le_bytes());
                b.extend_from_slice(&o.to_le_bytes());
            }
            offsets.push((*channel, self.offset));
            let r = record(OP_MESSAGE_INDEX, &b);
            self.emit(&r)?;
        }
        let mut ci = vec![];
        ci.extend_from_slice(&chunk.start_ns.to_le_bytes());
        ci.extend_from_slice(&chunk.end_ns.to_le_bytes());
        ci.extend_from_slice(&chunk_start.to_le_bytes());
        ci.extend_from_slice(&(chunk_record.len() as u64).to_le_bytes());
        ci.extend_from_slice(&((offsets.len() * 10) as u32).to_le_bytes());
        for (channel, at) in offsets {
            ci.extend_from_slice(&channel.to_le_bytes());
            ci.extend_from_slice(&at.to_le_bytes());
        }
        ci.extend_from_slice(&(self.offset - index_start).to_le_bytes());
        put_str(&mut ci, name);
        ci.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
        ci.extend_from_slice(&(chunk.records.len() as u64).to_le_bytes());
        self.chunk_indexes.push(record(OP_CHUNK_INDEX, &ci));
        Ok(())
    }

    /// Closes the last chunk, writes the summary and the footer, and returns the sink.
    pub fn finish(mut self) -> Result<W> {
        self.flush_chunk()?;
        // A data-section CRC of 0 means "not computed", which the spec allows.
        self.emit(&record(OP_DATA_END, &0u32.to_le_bytes()))?;
        let mut summary = vec![];
        let mut groups = vec![];
        let summary_start = self.offset;
        if self.options.summary {
            let mut add_group = |op: u8, records: &[Vec<u8>], summary: &mut Vec<u8>| {
                if records.is_empty() {
                    return;
                }
                let start = summary_start + summary.len() as u64;
                for r in records {
                    summary.extend_from_slice(r);
                }
                groups.push((op, start, summary_start + summary.len() as u64 - start));
            };
            add_group(OP_SCHEMA, &self.schemas, &mut summary);
            add_group(OP_CHANNEL, &self.channels, &mut summary);
            let (lo, hi) = self.span_ns.unwrap_or((0, 0));
            let mut st = vec![];
            st.extend_from_slice(&self.counts.values().sum::<u64>().to_le_bytes());
            st.extend_from_slice(&(self.schemas.len() as u16).to_le_bytes());
            st.extend_from_slice(&(self.channels.len() as u32).to_le_bytes());
            st.extend_from_slice(&0u32.to_le_bytes()); // attachments
            st.extend_from_slice(&0u32.to_le_bytes()); // metadata
            st.extend_from_slice(&(self.chunk_indexes.len() as u32).to_le_bytes());
            st.extend_from_slice(&lo.to_le_bytes());
            st.extend_from_slice(&hi.to_le_bytes());
            st.extend_from_slice(&((self.counts.len() * 10) as u32).to_le_bytes());
            for (c, n) in &self.counts {
                st.extend_from_slice(&c.to_le_bytes());
                st.extend_from_slice(&n.to_le_bytes());
            }
            add_group(OP_STATISTICS, &[record(OP_STATISTICS, &st)], &mut summary);
            add_group(OP_CHUNK_INDEX, &self.chunk_indexes, &mut summary);
        }
        let offsets_start = summary_start + summary.len() as u64;
        for (op, start, len) in &groups {
            let mut b = vec![*op];
            b.extend_from_slice(&start.to_le_bytes());
            b.extend_from_slice(&len.to_le_bytes());
            summary.extend_from_slice(&record(OP_SUMMARY_OFFSET, &b));
        }
        let (summary_at, offsets_at) = if self.options.summary { (summary_start, offsets_start) } else { (0, 0) };
        let mut footer = vec![OP_FOOTER];
        footer.extend_from_slice(&20u64.to_le_bytes());
        footer.extend_from_slice(&summary_at.to_le_bytes());
        footer.extend_from_slice(&offsets_at.to_le_bytes());
        let crc = if self.options.summary {
            let mut h = crc32fast::Hasher::new();
            h.update(&summary);
            h.update(&footer);
            h.finalize()
        } else {
            0
        };
        footer.extend_from_slice(&crc.to_le_bytes());
        let tail = [summary, footer, MAGIC.to_vec()].concat();
        self.emit(&tail)?;
        self.out.flush().map_err(write_error)?;
        Ok(self.out)
    }
}

fn write_error(source: std::io::Error) -> IoError {
    IoError::File { path: "MCAP output".into(), source }
}
