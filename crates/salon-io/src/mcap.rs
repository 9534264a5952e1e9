//! MCAP (https://mcap.dev/spec) on Foxglove's `mcap` crate, read in log-time order and written
//! chunked with a summary.
//!
//! A file with a summary (chunk indexes) is read in log-time order by the crate's indexed
//! reader: chunks are opened by their start time and their messages merged, so messages written
//! out of order (which MCAP allows) come out sorted, equal times in file order. A chunk that
//! cannot be read (its compressed data or its records damaged) is left out, every other message
//! is read, and one error after the last names the damaged chunks. A file without a summary
//! (cut off, or written without one) is read linearly by the crate's streaming reader, in file
//! order, up to the first damage, then one error that says where. Like the crate's readers,
//! neither checks chunk CRCs: one flipped byte in a payload does not end a replay.
//! The writer is the crate's: schemas and channels in the chunk where they are first used, a
//! message index after each chunk, and a summary (schemas, channels, statistics, chunk indexes,
//! offsets) that Foxglove uses to seek.

use crate::bytes::Compression;
use crate::channel::{Channel, Queue, RawMessage, Source};
use crate::error::{IoError, Result};
use crate::wire::Wire;
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder};
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

pub const MAGIC: [u8; 8] = *b"\x89MCAP0\r\n";

/// Larger records (and chunks) are taken for corruption rather than allocated (8 GiB).
pub const MAX_RECORD_BYTES: u64 = 1 << 33;

/// Where the file's size is known, a record (or a chunk's records, decompressed) longer than
/// this many times the whole file is taken for corruption too: the crate's readers zero-fill a
/// record's or chunk's buffer at the length it claims, so without this a flipped length byte in
/// a 30 KB file costs gigabytes and seconds. 256 is LZ4's greatest expansion; zstd can expand
/// further, so a file that is one chunk of zeros 256 times its own size is refused (named in the
/// error: `length exceeds limit`).
pub const MAX_EXPANSION: u64 = 256;

/// The crate's record length limit for a file of `size` bytes (None: a stream of unknown size).
fn record_limit(size: Option<u64>) -> usize {
    let limit =
        size.map_or(MAX_RECORD_BYTES, |size| size.saturating_mul(MAX_EXPANSION).clamp(1 << 16, MAX_RECORD_BYTES));
    usize::try_from(limit).unwrap_or(usize::MAX)
}

/// A file, or bytes in memory, read by seeking.
pub(crate) trait ReadSeek: Read + Seek {}
impl<T: Read + Seek> ReadSeek for T {}

pub(crate) struct McapSource {
    mode: Mode,
    what: String,
    /// Our channels (topic, type, the schema parsed for decoding), by the file's channel id.
    channels: HashMap<u16, Arc<Channel>>,
    queue: Queue,
}

enum Mode {
    /// By the summary's chunk indexes, in log-time order.
    Indexed(Box<Indexed>),
    /// Record by record, in file order, counting the bytes read for the error's offset.
    Linear(Box<mcap::io::MessageReader<CountingReader>>, Arc<AtomicU64>),
}

/// Where the indexed reader's chunks come from.
enum Chunks {
    /// The whole file in memory: chunks are sliced out of it.
    Memory(Vec<u8>),
    /// A file: each chunk is read into one buffer, reused.
    File(Box<dyn ReadSeek>, Vec<u8>),
}

struct Indexed {
    reader: IndexedReader,
    summary: mcap::Summary,
    chunks: Chunks,
    /// Messages handed out so far.
    yielded: u64,
    /// The data offset of the chunk read last: where an error is.
    at: u64,
    /// The file's size (bytes), which bounds what a record may claim.
    size: u64,
    /// Messages the reader gives again before new ones (after a restart without a damaged chunk).
    skip: u64,
    /// The chunks that could not be read (their data offset), and why; reported after the
    /// last message.
    damaged: Vec<(u64, mcap::McapError)>,
    /// What the streaming decoder got back from the damaged chunks, in log-time order, waiting
    /// to be merged into the indexed reader's messages; and how many that was in all.
    recovered: std::collections::VecDeque<(mcap::records::MessageHeader, Vec<u8>)>,
    recovered_count: usize,
}

impl Indexed {
    fn new(reader: IndexedReader, summary: mcap::Summary, chunks: Chunks, size: u64) -> Indexed {
        Indexed {
            reader,
            summary,
            chunks,
            yielded: 0,
            at: 0,
            size,
            skip: 0,
            damaged: vec![],
            recovered: Default::default(),
            recovered_count: 0,
        }
    }

    /// Reads on without the chunk at `offset` (damaged): its messages are recovered as far as
    /// the streaming decoder gets (as the crate's streaming reader would read them: it checks no
    /// checksum, so one flipped byte in a payload loses nothing), and a new reader goes over the
    /// other chunks; it gives the messages already handed out again first (the same order, as the
    /// damaged chunk gave none), so those are skipped.
    fn skip_chunk(&mut self, offset: u64, error: mcap::McapError) -> std::result::Result<(), mcap::McapError> {
        self.damaged.push((offset, error));
        let index = self.summary.chunk_indexes.iter().find(|k| k.compressed_data_offset().ok() == Some(offset));
        if let Some((start, length)) = index.map(|k| (k.chunk_start_offset, usize::try_from(k.chunk_length))) {
            if let Ok(record) = self.chunks.read(start, length.unwrap_or(usize::MAX)) {
                let mut messages = stream_chunk(record, self.size);
                // A damaged chunk may give a message a channel the file never had: left out.
                messages.retain(|(header, _)| self.summary.channels.contains_key(&header.channel_id));
                self.recovered_count += messages.len();
                messages.extend(self.recovered.drain(..));
                messages.sort_by_key(|(header, _)| header.log_time);
                self.recovered = messages.into();
            }
        }
        self.summary.chunk_indexes.retain(|k| k.compressed_data_offset().ok() != Some(offset));
        self.reader = IndexedReader::new_with_options(&self.summary, reader_options(self.size))?;
        self.skip = self.yielded;
        Ok(())
    }
}

impl McapSource {
    /// Reads a file (magic included) by its summary when it has chunk indexes, else linearly.
    pub fn from_file(mut file: Box<dyn ReadSeek>, what: &str) -> Result<McapSource> {
        let file_error = |source| IoError::File { path: what.to_string(), source };
        let size = file.seek(SeekFrom::End(0)).map_err(file_error)?;
        if let Some((reader, summary)) = read_summary(&mut file, size).and_then(|s| indexed_reader(s, size)) {
            let indexed = Indexed::new(reader, summary, Chunks::File(file, vec![]), size);
            return Ok(McapSource::with_mode(Mode::Indexed(Box::new(indexed)), what));
        }
        file.seek(SeekFrom::Start(0)).map_err(file_error)?;
        Ok(McapSource::linear(file, what, 0, Some(size)))
    }

    /// Reads a file held in memory (magic included), as [`McapSource::from_file`] does.
    pub fn from_bytes(bytes: Vec<u8>, what: &str) -> McapSource {
        let size = bytes.len() as u64;
        match mcap::Summary::read(&bytes).ok().flatten().and_then(|s| indexed_reader(s, size)) {
            Some((reader, summary)) => {
                let indexed = Indexed::new(reader, summary, Chunks::Memory(bytes), size);
                McapSource::with_mode(Mode::Indexed(Box::new(indexed)), what)
            }
            None => McapSource::linear(Box::new(std::io::Cursor::new(bytes)), what, 0, Some(size)),
        }
    }

    /// Reads a stream linearly; `already_read` bytes (the magic) were taken from its start.
    /// `size` is the whole file's, magic included, where it is known.
    pub fn linear(reader: Box<dyn Read>, what: &str, already_read: u64, size: Option<u64>) -> McapSource {
        let counted = Arc::new(AtomicU64::new(already_read));
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_start_magic(already_read >= MAGIC.len() as u64)
            .with_record_length_limit(record_limit(size));
        let source = CountingReader { inner: reader, count: Arc::clone(&counted) };
        let reader = mcap::io::MessageReader::new_with_options(source, options);
        McapSource::with_mode(Mode::Linear(Box::new(reader), counted), what)
    }

    fn with_mode(mode: Mode, what: &str) -> McapSource {
        McapSource { mode, what: what.to_string(), channels: HashMap::new(), queue: Queue::default() }
    }

    fn corrupt(&self, offset: u64, error: &mcap::McapError) -> IoError {
        let reason = match error {
            mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => {
                format!("the file ends here, inside a record (cut off?): {error}")
            }
            mcap::McapError::BadMagic => format!("{error} (cut off?)"),
            _ => error.to_string(),
        };
        IoError::Corrupt { what: format!("{} (MCAP)", self.what), offset, reason }
    }

    /// The next message in file order from the linear reader.
    fn read_linear(&mut self) -> Result<bool> {
        let Mode::Linear(reader, counted) = &mut self.mode else { return Ok(false) };
        match reader.next() {
            None => Ok(false),
            Some(Ok(message)) => {
                let channel = our_channel(&mut self.channels, &message.channel);
                let data = message.data.into_owned();
                self.queue.pending.push_back(Ok(RawMessage { channel, log_time_ns: message.log_time as i64, data }));
                Ok(true)
            }
            Some(Err(e)) => {
                let at = counted.load(Ordering::Relaxed);
                Err(self.corrupt(at, &e))
            }
        }
    }

    /// The next message in log-time order, reading the chunks the indexed reader asks for. A
    /// damaged chunk is left out and reading goes on; after the last message, one error names
    /// the damaged chunks.
    fn read_indexed(&mut self) -> Result<bool> {
        let Mode::Indexed(state) = &mut self.mode else { return Ok(false) };
        loop {
            let error = match state.reader.next_event() {
                None => {
                    // The damaged chunks' last messages, then (after them: the queue keeps the
                    // order) the one error that names the damage.
                    let recovered = state.recovered.drain(..).collect::<Vec<_>>();
                    let pushed = self.push_messages(recovered)?;
                    let Mode::Indexed(state) = &self.mode else { return Ok(pushed) };
                    let Some((offset, first)) = state.damaged.first() else { return Ok(pushed) };
                    let (count, recovered) = (state.damaged.len(), state.recovered_count);
                    let reason = format!(
                        "{count} damaged chunk(s): {recovered} of their messages recovered as far as the streaming \
                         decoder got, every other message read; the first: {first}"
                    );
                    return Err(IoError::Corrupt { what: format!("{} (MCAP)", self.what), offset: *offset, reason });
                }
                Some(Ok(IndexedReadEvent::Message { header, data })) => {
                    if state.skip > 0 {
                        state.skip -= 1;
                        continue;
                    }
                    state.yielded += 1;
                    let data = data.to_vec();
                    // The damaged chunks' messages that come before this one go first.
                    let before = state.recovered.iter().take_while(|(h, _)| h.log_time < header.log_time).count();
                    let mut messages: Vec<_> = state.recovered.drain(..before).collect();
                    messages.push((header, data));
                    return self.push_messages(messages);
                }
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => {
                    state.at = offset;
                    let inserted = match state.chunks.read(offset, length) {
                        Ok(data) => state.reader.insert_chunk_record_data(offset, data),
                        Err(e) => Err(e),
                    };
                    match inserted.or_else(|e| state.skip_chunk(offset, e)) {
                        Ok(()) => continue,
                        Err(e) => e,
                    }
                }
                Some(Err(e)) => e,
            };
            let at = state.at;
            return Err(self.corrupt(at, &error));
        }
    }
}

impl McapSource {
    /// Queues `messages` (the indexed reader's and recovered ones, in order), each with its
    /// channel from the summary. Whether any was queued.
    fn push_messages(&mut self, messages: Vec<(mcap::records::MessageHeader, Vec<u8>)>) -> Result<bool> {
        let Mode::Indexed(state) = &mut self.mode else { return Ok(false) };
        let pushed = !messages.is_empty();
        for (header, data) in messages {
            let Some(channel) = state.summary.channels.get(&header.channel_id) else {
                let (at, error) = (state.at, mcap::McapError::UnknownChannel(header.sequence, header.channel_id));
                return Err(self.corrupt(at, &error));
            };
            let channel = our_channel(&mut self.channels, channel);
            self.queue.pending.push_back(Ok(RawMessage { channel, log_time_ns: header.log_time as i64, data }));
        }
        Ok(pushed)
    }
}

/// The messages of one chunk `record` (its opcode and length included), as far as the crate's
/// streaming decoder gets through it: for a chunk the indexed reader refused.
fn stream_chunk(record: &[u8], size: u64) -> Vec<(mcap::records::MessageHeader, Vec<u8>)> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_record_length_limit(record_limit(Some(size)));
    let mut reader = LinearReader::new_with_options(options);
    let (mut rest, mut messages) = (record, vec![]);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(wanted)) => {
                let n = wanted.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                if let Ok(mcap::records::Record::Message { header, data }) = mcap::parse_record(opcode, data) {
                    messages.push((header, data.into_owned()));
                }
            }
            Err(_) => break,
        }
    }
    messages
}

fn reader_options(size: u64) -> IndexedReaderOptions {
    IndexedReaderOptions::new().with_order(ReadOrder::LogTime).with_record_length_limit(record_limit(Some(size)))
}

/// The crate's reader in log-time order over `summary`'s chunk indexes; None when it has none
/// (or the reader refuses them), and the file is read linearly.
fn indexed_reader(summary: mcap::Summary, size: u64) -> Option<(IndexedReader, mcap::Summary)> {
    if summary.chunk_indexes.is_empty() {
        return None;
    }
    let reader = IndexedReader::new_with_options(&summary, reader_options(size)).ok()?;
    Some((reader, summary))
}

impl Chunks {
    /// `length` bytes at `offset`: a chunk's compressed records.
    fn read(&mut self, offset: u64, length: usize) -> std::result::Result<&[u8], mcap::McapError> {
        match self {
            Chunks::Memory(bytes) => usize::try_from(offset)
                .ok()
                .and_then(|start| bytes.get(start..start.checked_add(length)?))
                .ok_or(mcap::McapError::BadIndex),
            Chunks::File(file, buffer) => {
                file.seek(SeekFrom::Start(offset))?;
                buffer.clear();
                // The length was checked against the record limit; the read stops at the file's
                // end, so a wrong index cannot fill memory that the file does not.
                file.take(length as u64).read_to_end(buffer)?;
                if buffer.len() < length {
                    return Err(mcap::McapError::UnexpectedEof);
                }
                Ok(buffer)
            }
        }
    }
}

/// Our channel for one of the crate's, made once per channel id: its schema text parsed for
/// decoding, where its encodings are ones we decode.
fn our_channel(known: &mut HashMap<u16, Arc<Channel>>, channel: &mcap::Channel<'_>) -> Arc<Channel> {
    let made = known.entry(channel.id).or_insert_with(|| {
        let Some(schema) = channel.schema.as_ref() else {
            return Arc::new(Channel::new(&channel.topic, "unknown", "", Err("the channel has no schema".into())));
        };
        let wire = match (schema.encoding.as_str(), channel.message_encoding.as_str()) {
            ("ros2msg", "cdr") => Ok(Wire::Cdr),
            ("ros1msg", "ros1") => Ok(Wire::Ros1),
            (s, m) => Err(format!("schema encoding `{s}` with message encoding `{m}` is not supported")),
        };
        Arc::new(Channel::new(&channel.topic, &schema.name, &String::from_utf8_lossy(&schema.data), wire))
    });
    Arc::clone(made)
}

/// The summary of an MCAP file, when it has one (a cut file has none).
pub(crate) fn summary_of(mut file: Box<dyn ReadSeek>) -> Option<mcap::Summary> {
    let size = file.seek(SeekFrom::End(0)).ok()?;
    read_summary(&mut file, size)
}

/// The summary of a file of `size` bytes, when it has one that the crate can read.
fn read_summary(file: &mut Box<dyn ReadSeek>, size: u64) -> Option<mcap::Summary> {
    use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    // The summary's records are the file's own, never longer than it.
    let limit = usize::try_from(size.min(MAX_RECORD_BYTES)).unwrap_or(usize::MAX);
    let options = SummaryReaderOptions::default().with_file_size(size).with_record_length_limit(limit);
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).ok()?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(file.seek(to).ok()?),
        }
    }
    reader.finish()
}

/// Counts the bytes read through it, for the offset an error names.
struct CountingReader {
    inner: Box<dyn Read>,
    count: Arc<AtomicU64>,
}

impl Read for CountingReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

impl Source for McapSource {
    fn read_record(&mut self) -> Result<bool> {
        match self.mode {
            Mode::Indexed(_) => self.read_indexed(),
            Mode::Linear(..) => self.read_linear(),
        }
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

/// Writes an MCAP file of ROS 2 (CDR) messages, on the crate's writer: it streams to any sink
/// (no seeking), so a file, a pipe or a `Vec` will do.
pub struct McapWriter<W: Write> {
    writer: mcap::Writer<mcap::write::NoSeek<W>>,
    /// The crate's id of each schema, by type name.
    schema_ids: HashMap<String, u16>,
    /// Per channel (ours count from 1): its sequence number so far.
    sequence: Vec<u32>,
}

impl<W: Write> McapWriter<W> {
    pub fn new(out: W, options: WriteOptions) -> Result<McapWriter<W>> {
        let compression = match options.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            _ => None,
        };
        let crate_options = mcap::WriteOptions::new()
            .profile("ros2")
            .library("salon")
            .compression(compression)
            .chunk_size(Some(options.chunk_bytes as u64))
            .disable_seeking(true)
            // One thread, so that the bytes are the same on every machine.
            .compression_threads(0)
            .emit_summary_records(options.summary)
            .emit_summary_offsets(options.summary)
            .repeat_channels(options.summary)
            .repeat_schemas(options.summary);
        let writer = crate_options.create(mcap::write::NoSeek::new(out)).map_err(mcap_write_error)?;
        Ok(McapWriter { writer, schema_ids: HashMap::new(), sequence: vec![] })
    }

    /// A channel of `type_name` (e.g. `nav_msgs/msg/OccupancyGrid`) with its ros2msg schema text.
    /// Returns the channel id for [`McapWriter::write`].
    pub fn add_channel(&mut self, topic: &str, type_name: &str, schema: &str) -> Result<u16> {
        let schema_id = match self.schema_ids.get(type_name) {
            Some(&id) => id,
            None => {
                let id = self.writer.add_schema(type_name, "ros2msg", schema.as_bytes()).map_err(mcap_write_error)?;
                self.schema_ids.insert(type_name.to_string(), id);
                id
            }
        };
        let id = self.writer.add_channel(schema_id, topic, "cdr", &Default::default()).map_err(mcap_write_error)?;
        self.sequence.resize(usize::from(id) + 1, 0);
        Ok(id)
    }

    /// Appends one message (CDR bytes) at `log_time_ns`.
    pub fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<()> {
        let sequence = self
            .sequence
            .get_mut(usize::from(channel))
            .ok_or_else(|| IoError::Invalid { field: "channel".into(), reason: format!("{channel} was not added") })?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        *sequence = sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, data).map_err(mcap_write_error)
    }

    /// Closes the last chunk, writes the summary and the footer, and returns the sink.
    pub fn finish(mut self) -> Result<W> {
        self.writer.finish().map_err(mcap_write_error)?;
        Ok(self.writer.into_inner().into_inner())
    }
}

fn mcap_write_error(e: mcap::McapError) -> IoError {
    let source = match e {
        mcap::McapError::Io(source) => source,
        other => std::io::Error::other(other.to_string()),
    };
    IoError::Write { path: "MCAP output".into(), source }
}
