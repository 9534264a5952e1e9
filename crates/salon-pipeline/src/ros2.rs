//! salon on a live ROS 2 graph, over DDS in pure Rust (RustDDS; cargo feature `ros2`): no ROS
//! installation is needed.
//!
//! * [`run_node`] (`salon node --profile FILE`): subscribes to the profile's topics, runs the
//!   replay's pipeline on the messages as they come ([`crate::replay::live`]) and publishes the
//!   maps: `/salon/maps` (grid_map_msgs/GridMap), `/salon/costmap` (nav_msgs/OccupancyGrid),
//!   `/salon/camera_costmap` (sensor_msgs/Image), the same messages `salon replay` writes.
//! * [`play`] (`salon replay --publish`): plays a recording onto DDS at its recorded pace, or
//!   faster: a ROS 2 recording's (MCAP, rosbag2) CDR as it is, a ROS 1 bag's messages re-encoded
//!   as ROS 2 CDR (`salon_io::schemas::Ros1ToCdr`).
//!
//! ROS 2 conventions (rmw over DDS): topic `/a/b` is DDS topic `rt/a/b`; type `pkg/msg/T` is DDS
//! type `pkg::msg::dds_::T_`; messages are CDR. Samples cross as their CDR bytes unchanged (the
//! 4-byte encapsulation header, then the payload), so the node decodes exactly what a recording
//! of the same topics holds. The writer's source timestamp carries the message's log time.
//!
//! QoS: sensors are read best-effort, volatile (ROS's sensor-data profile; a reliable writer
//! matches too), with a deep reader history so that nothing is lost while a map is computed;
//! `/tf_static` reliable and transient-local (a late node still gets the mounts). The maps are
//! published reliable, keep-last 1, volatile (ROS's default, depth 1).

use crate::profile::{NodeLimits, Profile};
use crate::replay::{MapPublisher, ReplayReport, MAP_TOPICS};
use anyhow::{bail, Context, Result};
use rustdds::no_key::{DataReader, DataWriter, Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::policy::{Durability, History, Reliability, ResourceLimits};
use rustdds::{
    DomainParticipant, QosPolicies, QosPolicyBuilder, RepresentationIdentifier, StatusEvented, Timestamp, TopicKind,
};
use salon_io::channel::{Channel, RawMessage};
use salon_io::schemas::MessageType;
use salon_io::wire::Wire;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One message as CDR bytes: the 4-byte encapsulation header, then the payload (as MCAP holds it).
pub struct Cdr(pub Vec<u8>);

impl std::fmt::Debug for Cdr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Cdr({} bytes)", self.0.len())
    }
}

/// Hands RustDDS's payload bytes over unchanged, with their header put back in front.
pub struct CdrAdapter;

#[derive(Clone)]
pub struct CdrDecoder;

impl Decode<Cdr> for CdrDecoder {
    type Error = std::io::Error;
    fn decode_bytes(self, input: &[u8], encoding: RepresentationIdentifier) -> std::io::Result<Cdr> {
        let id = encoding.to_bytes();
        let mut bytes = Vec::with_capacity(input.len() + 4);
        bytes.extend_from_slice(&[id[0], id[1], 0, 0]);
        bytes.extend_from_slice(input);
        Ok(Cdr(bytes))
    }
}

impl DeserializerAdapter<Cdr> for CdrAdapter {
    type Error = std::io::Error;
    type Decoded = Cdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[RepresentationIdentifier::CDR_LE, RepresentationIdentifier::CDR_BE]
    }
    fn transform_decoded(decoded: Cdr) -> Cdr {
        decoded
    }
}

impl DefaultDecoder<Cdr> for CdrAdapter {
    type Decoder = CdrDecoder;
    const DECODER: CdrDecoder = CdrDecoder;
}

impl SerializerAdapter<Cdr> for CdrAdapter {
    type Error = std::io::Error;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &Cdr) -> std::io::Result<bytes::Bytes> {
        match value.0.get(..2) {
            Some([0, 1]) => Ok(bytes::Bytes::copy_from_slice(&value.0[4..])),
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "only little-endian CDR (encapsulation 00 01) is published",
            )),
        }
    }
}

/// The DDS topic of a ROS 2 topic: `/imu/data` → `rt/imu/data`.
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt/{}", ros_topic.trim_start_matches('/'))
}

/// The DDS type of a ROS 2 message type: `sensor_msgs/Imu` or `sensor_msgs/msg/Imu` →
/// `sensor_msgs::msg::dds_::Imu_`.
pub fn dds_type(ros_type: &str) -> String {
    let parts: Vec<&str> = ros_type.split('/').filter(|p| !p.is_empty() && *p != "msg").collect();
    match parts.as_slice() {
        [package, name] => format!("{package}::msg::dds_::{name}_"),
        _ => ros_type.replace('/', "::"),
    }
}

/// ROS 2's type name (`sensor_msgs/msg/Imu`) of a DDS type (`sensor_msgs::msg::dds_::Imu_`).
pub fn ros_type(dds_type: &str) -> Option<String> {
    let (package, rest) = dds_type.split_once("::msg::dds_::")?;
    Some(format!("{package}/msg/{}", rest.strip_suffix('_')?))
}

fn sensor_qos(depth: i32, reliable: bool) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(if reliable {
            Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(100) }
        } else {
            Reliability::BestEffort
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
        // RustDDS trims a topic's cache to its resource limit (64 samples unless told), not to
        // the history depth: the limit is what bounds what it keeps of a topic.
        .resource_limits(ResourceLimits { max_samples: depth, max_instances: 1, max_samples_per_instance: depth })
        .build()
}

fn static_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(100) })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 100 })
        .build()
}

fn maps_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(100) })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
        .build()
}

/// Player's writers: reliable, so that a reliable reader gets everything; deep enough for a burst.
fn player_qos(transient: bool) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable { max_blocking_time: rustdds::Duration::from_millis(500) })
        .durability(if transient { Durability::TransientLocal } else { Durability::Volatile })
        .history(History::KeepLast { depth: 200 })
        .build()
}

/// Nanoseconds since the epoch as RTPS time (seconds and 2^-32 fractions), rounded so that
/// [`timestamp_to_nanos`] gives the same nanoseconds back: a fraction tick is 0.23 ns.
fn nanos_to_timestamp(ns: i64) -> Timestamp {
    let ns = ns.max(0) as u128;
    let fraction = (((ns % 1_000_000_000) << 32) + 500_000_000) / 1_000_000_000;
    Timestamp::from_ticks((((ns / 1_000_000_000) << 32) + fraction) as u64)
}

fn timestamp_to_nanos(t: Timestamp) -> i64 {
    let ticks = t.to_ticks() as u128;
    ((ticks >> 32) * 1_000_000_000 + (((ticks & 0xffff_ffff) * 1_000_000_000 + (1 << 31)) >> 32)) as i64
}

/// How `salon node` runs.
#[derive(Debug, Clone)]
pub struct NodeSettings {
    pub domain_id: u16,
    /// Stop after this long without a message, once one came (None: never).
    pub until_idle_s: Option<f64>,
    /// Stop after this long in all (None: never).
    pub max_seconds: Option<f64>,
    /// A message type per profile topic, where discovery has not told it (`--type TOPIC=TYPE`).
    pub types: BTreeMap<String, String>,
    /// Seconds between the lines that report rates and latency on stderr (0: none).
    pub report_every_s: f64,
    /// Read reliably (retransmissions asked for): nothing is lost, but only reliable publishers
    /// match (`salon replay --publish` is one; camera drivers are often best-effort).
    pub reliable: bool,
    /// How long to wait, before starting, for what the pipeline needs first: `topics.tf_static`
    /// (when the profile lacks a mount) and `topics.camera_info` (when it lacks the intrinsics).
    pub startup_wait_s: f64,
}

/// Asks the kernel for `mb` MiB of receive buffer on each of the node's DDS sockets, and warns,
/// naming the sysctl, where it grants less: a frame larger than the buffer is lost whole.
fn size_receive_buffers(mb: usize) {
    if mb == 0 {
        return;
    }
    let wanted = mb << 20;
    match udp_sockets_receive_buffers(wanted) {
        Ok(granted) if granted.is_empty() => tracing::warn!("salon node: no UDP socket found to size"),
        Ok(granted) => {
            let least = granted.iter().copied().min().unwrap_or(0);
            if least < wanted {
                tracing::warn!(
                    "salon node: the kernel granted {:.1} MiB of the {mb} MiB receive buffer asked for \
                     (node.receive_buffer_mb): frames and clouds larger than that will be lost. Raise its limit: \
                     sudo sysctl -w net.core.rmem_max={wanted}",
                    least as f64 / (1 << 20) as f64
                );
            } else {
                tracing::info!("salon node: {} DDS sockets with {mb} MiB receive buffers", granted.len());
            }
        }
        Err(e) => tracing::warn!(
            "salon node: cannot size the DDS sockets' receive buffers ({e}); set net.core.rmem_default \
             instead (docs/ros2.md)"
        ),
    }
}

/// Sets every UDP socket this process has open to receive into `bytes` (RustDDS 0.11 opens its
/// sockets in `DomainParticipant::new` and offers no setting for their size); the size each got.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
fn udp_sockets_receive_buffers(bytes: usize) -> std::io::Result<Vec<usize>> {
    use std::os::fd::BorrowedFd;
    let mut granted = vec![];
    for entry in std::fs::read_dir("/proc/self/fd")? {
        let entry = entry?;
        let is_socket = std::fs::read_link(entry.path()).is_ok_and(|t| t.to_string_lossy().starts_with("socket:"));
        let Some(fd) = entry.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else { continue };
        if !is_socket {
            continue;
        }
        // SAFETY: the descriptor was open a moment ago and nothing in this process closes
        // RustDDS's sockets while its participant lives; it is only borrowed for these calls.
        let fd = unsafe { BorrowedFd::borrow_raw(fd) };
        let socket = socket2::SockRef::from(&fd);
        if socket.r#type().ok() != Some(socket2::Type::DGRAM) {
            continue;
        }
        socket.set_recv_buffer_size(bytes)?;
        // Linux reports twice what it grants (the other half is its bookkeeping).
        granted.push(socket.recv_buffer_size()? / 2);
    }
    Ok(granted)
}

#[cfg(not(target_os = "linux"))]
fn udp_sockets_receive_buffers(_: usize) -> std::io::Result<Vec<usize>> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "only on Linux"))
}

/// glibc's allocator as `node` says (see [`NodeLimits::malloc_mmap_threshold_kb`]).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn bound_allocator(node: &NodeLimits) {
    // SAFETY: mallopt only changes the allocator's parameters; glibc takes its own lock.
    let set = |parameter: i32, value: usize| unsafe { libc::mallopt(parameter, value as i32) } == 1;
    if node.malloc_mmap_threshold_kb > 0 && !set(libc::M_MMAP_THRESHOLD, node.malloc_mmap_threshold_kb << 10) {
        tracing::warn!("salon node: glibc refused node.malloc_mmap_threshold_kb = {}", node.malloc_mmap_threshold_kb);
    }
    if node.malloc_arenas > 0 && !set(libc::M_ARENA_MAX, node.malloc_arenas) {
        tracing::warn!("salon node: glibc refused node.malloc_arenas = {}", node.malloc_arenas);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn bound_allocator(_: &NodeLimits) {}

/// Whether a type's samples are large (frames, clouds): they get the shallower DDS history.
fn is_large(ros_type: &str) -> bool {
    let name = ros_type.trim_start_matches("sensor_msgs/").trim_start_matches("msg/");
    ros_type.starts_with("sensor_msgs/") && ["Image", "CompressedImage", "PointCloud2"].contains(&name)
}

/// The type a profile topic carries unless told otherwise.
fn default_type(profile: &Profile, topic: &str) -> Option<&'static str> {
    let t = &profile.topics;
    if topic == t.image {
        Some(if topic.contains("compressed") { "sensor_msgs/CompressedImage" } else { "sensor_msgs/Image" })
    } else if topic == t.points {
        Some("sensor_msgs/PointCloud2")
    } else if topic == t.imu {
        Some("sensor_msgs/Imu")
    } else if topic == t.odometry {
        Some("nav_msgs/Odometry")
    } else if topic == t.commanded_twist {
        Some("geometry_msgs/TwistStamped")
    } else if topic == t.camera_info {
        Some("sensor_msgs/CameraInfo")
    } else if topic == t.tf || topic == t.tf_static {
        Some("tf2_msgs/TFMessage")
    } else if topic == t.shock {
        Some(if t.shock_field == "data" { "std_msgs/Float32" } else { "racepak/RpShockSensors" })
    } else {
        None
    }
}

struct Reader {
    topic: String,
    channel: Arc<Channel>,
    reader: DataReader<Cdr, CdrAdapter>,
}

/// Per-topic counts and the node's latencies, for the rate report.
#[derive(Default, Clone)]
struct Rates {
    /// When the first and the latest message came: rates are per second between the two.
    first: Option<Instant>,
    last: Option<Instant>,
    received: BTreeMap<String, usize>,
    maps: usize,
    /// Wall seconds from the arrival of the newest message to its map's publication (the
    /// latest [`LATENCIES_KEPT`]: a day's maps do not grow it).
    latencies_s: std::collections::VecDeque<f64>,
    /// Maps published before the oldest latency kept.
    latencies_dropped: usize,
}

/// The map latencies kept for the rate lines: more than a report period's maps.
const LATENCIES_KEPT: usize = 100_000;

/// What happened on the graph, per topic, beside the messages: for the summary and warnings.
#[derive(Default, Clone, Debug)]
struct TopicEvents {
    /// Messages lost from the node's queue because it was over a bound.
    queue_full: usize,
    /// Samples RustDDS could not hand over (an encoding other than CDR, a broken sample).
    unreadable: usize,
    /// Publishers matched, and publishers gone (unmatched).
    publishers_matched: usize,
    publishers_lost: usize,
    /// Publishers seen whose QoS does not match the node's reader.
    incompatible_qos: usize,
}

/// The messages taken off DDS and not yet handed to the pipeline, per topic.
#[derive(Default)]
struct Inbox {
    queues: BTreeMap<String, TopicQueue>,
    events: BTreeMap<String, TopicEvents>,
    /// The most bytes waiting in all queues at once since the last rate line.
    high_water_bytes: usize,
    /// The taking thread ends when this is set.
    stop: bool,
}

#[derive(Default)]
struct TopicQueue {
    /// Each message with when the node took it off DDS (its map's latency counts from there).
    messages: std::collections::VecDeque<(RawMessage, Instant)>,
    bytes: usize,
}

struct Shared {
    inbox: std::sync::Mutex<Inbox>,
    arrived: std::sync::Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inbox> {
        // A poisoned lock means the other thread panicked holding it; the queues themselves are
        // whole (every change to them is a push or a pop), so go on with them.
        self.inbox.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The taking thread: every sample off its reader as soon as it comes, into the topic's queue
/// (bounded by `limits`); the readers' status events counted and warned about.
fn take_from_dds(
    mut readers: Vec<Reader>,
    shared: Arc<Shared>,
    limits: NodeLimits,
    rates: Arc<std::sync::Mutex<Rates>>,
) {
    let mut warned: std::collections::BTreeSet<(String, &'static str)> = Default::default();
    let mut warn_once = |topic: &str, what: &'static str, message: String| {
        if warned.insert((topic.to_string(), what)) {
            tracing::warn!("salon node: {message}");
        }
    };
    loop {
        let mut taken = vec![];
        let mut events: Vec<(String, Event)> = vec![];
        for r in &mut readers {
            while let Some(status) = r.reader.try_recv_status() {
                match status {
                    rustdds::DataReaderStatus::SubscriptionMatched { current, .. } => {
                        let kind = if current.count_change() > 0 { Event::Matched } else { Event::Lost };
                        events.push((r.topic.clone(), kind(current.count())));
                    }
                    rustdds::DataReaderStatus::RequestedIncompatibleQos { last_policy_id, .. } => {
                        events.push((r.topic.clone(), Event::IncompatibleQos(format!("{last_policy_id:?}"))));
                    }
                    _ => {}
                }
            }
            // A few samples at a time per reader, so that one busy topic does not starve the rest.
            for _ in 0..64 {
                match r.reader.take_next_sample() {
                    Ok(Some(sample)) => {
                        let log_time_ns = sample
                            .sample_info()
                            .source_timestamp()
                            .map_or_else(|| timestamp_to_nanos(Timestamp::now()), timestamp_to_nanos);
                        let data = sample.into_value().0;
                        let m = RawMessage { channel: Arc::clone(&r.channel), log_time_ns, data };
                        taken.push((m, Instant::now()));
                    }
                    Ok(None) => break,
                    Err(e) => {
                        events.push((r.topic.clone(), Event::Unreadable(e.to_string())));
                        break;
                    }
                }
            }
        }
        if !taken.is_empty() {
            if let Ok(mut rates) = rates.lock() {
                let now = Instant::now();
                rates.first.get_or_insert(now);
                rates.last = Some(now);
                for (m, _) in &taken {
                    *rates.received.entry(m.channel.topic.clone()).or_default() += 1;
                }
            }
        }
        let nothing = taken.is_empty() && events.is_empty();
        let mut full = vec![];
        {
            let mut inbox = shared.lock();
            if inbox.stop {
                return;
            }
            for (m, at) in taken {
                let topic = m.channel.topic.clone();
                let queue = inbox.queues.entry(topic.clone()).or_default();
                queue.bytes += m.data.len();
                queue.messages.push_back((m, at));
                let mut lost = 0;
                while queue.messages.len() > 1
                    && (queue.bytes > limits.queue_mb << 20 || queue.messages.len() > limits.queue_messages)
                {
                    if let Some((old, _)) = queue.messages.pop_front() {
                        queue.bytes -= old.data.len();
                        lost += 1;
                    }
                }
                if lost > 0 {
                    inbox.events.entry(topic.clone()).or_default().queue_full += lost;
                    full.push(topic);
                }
            }
            let waiting: usize = inbox.queues.values().map(|q| q.bytes).sum();
            inbox.high_water_bytes = inbox.high_water_bytes.max(waiting);
            for (topic, event) in &events {
                let counts = inbox.events.entry(topic.clone()).or_default();
                match event {
                    Event::Matched(_) => counts.publishers_matched += 1,
                    Event::Lost(_) => counts.publishers_lost += 1,
                    Event::IncompatibleQos(_) => counts.incompatible_qos += 1,
                    Event::Unreadable(_) => counts.unreadable += 1,
                }
            }
        }
        shared.arrived.notify_all();
        for topic in full {
            warn_once(
                &topic,
                "full",
                format!(
                    "{topic}: the pipeline is behind and the queue is over its bound ({} MiB, {} messages: \
                     the profile's node.queue_mb, node.queue_messages); its oldest messages are dropped",
                    limits.queue_mb, limits.queue_messages
                ),
            );
        }
        for (topic, event) in events {
            match event {
                Event::Matched(n) => tracing::info!("salon node: {topic}: a publisher matched ({n} now)"),
                Event::Lost(n) => tracing::warn!("salon node: {topic}: a publisher is gone ({n} left)"),
                Event::IncompatibleQos(policy) => warn_once(
                    &topic,
                    "qos",
                    format!(
                        "{topic}: a publisher's QoS does not match the node's reader ({policy}); its messages are \
                         not received{}",
                        if policy.contains("Reliability") { " (the node reads reliably: drop --reliable)" } else { "" }
                    ),
                ),
                Event::Unreadable(e) => {
                    warn_once(&topic, "unreadable", format!("{topic}: a sample could not be read ({e}); skipped"))
                }
            }
        }
        if nothing {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// A reader's status event, as the taking thread reports it.
enum Event {
    /// A publisher matched; publishers now.
    Matched(i32),
    /// A publisher gone; publishers left.
    Lost(i32),
    IncompatibleQos(String),
    Unreadable(String),
}

/// The profile's topics as raw messages, in arrival order, until the node stops.
struct LiveMessages {
    /// Taken out of the queues, in log-time order, with when each came off DDS.
    early: std::collections::VecDeque<(RawMessage, Instant)>,
    shared: Arc<Shared>,
    settings: NodeSettings,
    started: Instant,
    last_message: Option<Instant>,
    /// When the message handed to the pipeline last came off DDS: its map's latency counts from
    /// there, the time it waited in a queue included.
    newest_arrival: Arc<std::sync::Mutex<Option<Instant>>>,
}

impl LiveMessages {
    /// Everything the queues hold now, merged in log-time order into `early`: after a busy
    /// spell (a map update, the start) a backlog of 100 Hz IMU is not read behind 10 Hz frames
    /// of later times. Waits a little for something when they are empty.
    fn drain(&mut self) {
        let mut batch = vec![];
        {
            let mut inbox = self.shared.lock();
            if inbox.queues.values().all(|q| q.messages.is_empty()) {
                inbox = match self.shared.arrived.wait_timeout(inbox, Duration::from_millis(5)) {
                    Ok((guard, _)) => guard,
                    Err(poisoned) => poisoned.into_inner().0,
                };
            }
            for queue in inbox.queues.values_mut() {
                batch.extend(queue.messages.drain(..));
                queue.bytes = 0;
            }
        }
        if !batch.is_empty() {
            self.last_message = Some(Instant::now());
        }
        batch.sort_by_key(|(m, _)| m.log_time_ns); // stable: one topic's samples keep their order
        self.early.extend(batch);
    }
}

impl Iterator for LiveMessages {
    type Item = salon_io::Result<RawMessage>;
    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some((m, arrived)) = self.early.pop_front() {
                if let Ok(mut newest) = self.newest_arrival.lock() {
                    *newest = Some(arrived);
                }
                return Some(Ok(m));
            }
            self.drain();
            if !self.early.is_empty() {
                continue;
            }
            let now = Instant::now();
            if self.settings.max_seconds.is_some_and(|s| now.duration_since(self.started).as_secs_f64() > s) {
                return None;
            }
            if let (Some(idle), Some(last)) = (self.settings.until_idle_s, self.last_message) {
                if now.duration_since(last).as_secs_f64() > idle {
                    return None;
                }
            }
        }
    }
}

impl Drop for LiveMessages {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
    }
}

/// Publishes the maps onto DDS as the pipeline makes them.
struct DdsPublisher {
    writers: BTreeMap<String, DataWriter<Cdr, CdrAdapter>>,
    rates: Arc<std::sync::Mutex<Rates>>,
    last_message: Arc<std::sync::Mutex<Option<Instant>>>,
}

impl MapPublisher for DdsPublisher {
    fn publish(&mut self, topic: &str, _type_name: &str, stamp_ns: i64, cdr: &[u8]) -> Result<()> {
        let writer = self.writers.get(topic).with_context(|| format!("no writer for {topic}"))?;
        writer
            .write(Cdr(cdr.to_vec()), Some(nanos_to_timestamp(stamp_ns)))
            .map_err(|e| anyhow::anyhow!("publishing {topic}: {e:?}"))?;
        if topic == MAP_TOPICS[0].0 {
            if let Ok(mut rates) = self.rates.lock() {
                rates.maps += 1;
                if let Some(at) = self.last_message.lock().ok().and_then(|l| *l) {
                    rates.latencies_s.push_back(at.elapsed().as_secs_f64());
                    if rates.latencies_s.len() > LATENCIES_KEPT {
                        rates.latencies_s.pop_front();
                        rates.latencies_dropped += 1;
                    }
                }
            }
        }
        Ok(())
    }
}

/// `salon node`: the profile's topics in, the maps out, until the stream stops (`settings`);
/// `out` receives `maps.mcap` and `summary.md` as `salon replay` writes them.
pub fn run_node(profile: &Profile, settings: &NodeSettings, out: &Path) -> Result<ReplayReport> {
    let mut profile = profile.clone();
    let needs_camera_info = profile.calibration.camera.is_none()
        && !profile.topics.image.is_empty()
        && !profile.topics.camera_info.is_empty();
    let participant = DomainParticipant::new(settings.domain_id)
        .map_err(|e| anyhow::anyhow!("cannot join DDS domain {}: {e:?}", settings.domain_id))?;
    size_receive_buffers(profile.node.receive_buffer_mb);
    bound_allocator(&profile.node);
    let subscriber = participant
        .create_subscriber(&sensor_qos(profile.node.dds_depth, settings.reliable))
        .map_err(|e| anyhow::anyhow!("DDS subscriber: {e:?}"))?;
    let publisher = participant.create_publisher(&maps_qos()).map_err(|e| anyhow::anyhow!("DDS publisher: {e:?}"))?;
    let t = &profile.topics;
    let camera_info = if needs_camera_info { &t.camera_info } else { &String::new() };
    let mut topics: Vec<&String> =
        [&t.image, &t.points, &t.imu, &t.odometry, &t.shock, &t.commanded_twist, &t.tf, &t.tf_static, camera_info]
            .into_iter()
            .filter(|name| !name.is_empty())
            .collect();
    topics.dedup();
    let mut readers = vec![];
    for topic in topics {
        let type_name = match settings.types.get(topic.as_str()) {
            Some(given) => given.clone(),
            None => default_type(&profile, topic)
                .with_context(|| format!("no message type known for {topic}: pass --type {topic}=pkg/Type"))?
                .to_string(),
        };
        let ros = salon_io::msgdef::normalise(&type_name);
        let schema = MessageType::new(&ros).with_context(|| format!("{topic}: {type_name}"))?.schema;
        let channel = Arc::new(Channel::new(topic, &ros, &schema, Ok(Wire::Cdr)));
        let depth = if is_large(&ros) { profile.node.dds_depth_large } else { profile.node.dds_depth };
        let qos = if *topic == t.tf_static { static_qos() } else { sensor_qos(depth, settings.reliable) };
        let dds = participant
            .create_topic(dds_topic(topic), dds_type(&ros), &qos, TopicKind::NoKey)
            .map_err(|e| anyhow::anyhow!("DDS topic {topic}: {e:?}"))?;
        let reader = subscriber
            .create_datareader_no_key::<Cdr, CdrAdapter>(&dds, Some(qos))
            .map_err(|e| anyhow::anyhow!("DDS reader {topic}: {e:?}"))?;
        readers.push(Reader { topic: topic.clone(), channel, reader });
    }
    // The maps' writers before the wait below, so that subscribers find them early.
    let mut writers = BTreeMap::new();
    for (topic, type_name) in MAP_TOPICS {
        let dds = participant
            .create_topic(dds_topic(topic), dds_type(type_name), &maps_qos(), TopicKind::NoKey)
            .map_err(|e| anyhow::anyhow!("DDS topic {topic}: {e:?}"))?;
        let writer = publisher
            .create_datawriter_no_key::<Cdr, CdrAdapter>(&dds, None)
            .map_err(|e| anyhow::anyhow!("DDS writer {topic}: {e:?}"))?;
        writers.insert(topic.to_string(), writer);
    }
    // From here on a thread takes every sample as it comes, into the bounded queues.
    let shared = Arc::new(Shared { inbox: Default::default(), arrived: Default::default() });
    let rates = Arc::new(std::sync::Mutex::new(Rates::default()));
    let taking = {
        let (shared, limits, rates) = (Arc::clone(&shared), profile.node.clone(), Arc::clone(&rates));
        std::thread::Builder::new()
            .name("salon-dds-take".into())
            .spawn(move || take_from_dds(readers, shared, limits, rates))
            .context("cannot start the thread that takes samples off DDS")?
    };
    // Every reader is up and holds what comes. What the pipeline cannot start without comes
    // first: the static transforms (mounts the profile does not give), the intrinsics.
    let mut early = std::collections::VecDeque::new();
    // Only the camera's and the lidar's mounts are waited for, and only where the profile sees (a
    // profile without camera and points, the Husky's, would otherwise wait for nothing while its
    // readers' queues filled).
    let sees = !t.image.is_empty() && !t.points.is_empty();
    let needs_static = sees
        && !t.tf_static.is_empty()
        && (profile.calibration.camera_extrinsic.is_none() || profile.calibration.points_extrinsic.is_none());
    if needs_static {
        match first_message(&shared, &t.tf_static, settings.startup_wait_s) {
            Some(m) => early.push_back((m, Instant::now())),
            None => tracing::warn!(
                "salon node: nothing on {} within {} s; going on, the mounts looked up in TF as it comes",
                t.tf_static,
                settings.startup_wait_s
            ),
        }
    }
    if needs_camera_info {
        let m = first_message(&shared, &t.camera_info, settings.startup_wait_s).with_context(|| {
            format!(
                "no sensor_msgs/CameraInfo on {} within {} s, and the profile has no calibration.camera: give one or \
                 the other",
                t.camera_info, settings.startup_wait_s
            )
        })?;
        let intrinsics =
            salon_io::messages::camera_info(&m.channel.decode(&m.data)?).with_context(|| t.camera_info.clone())?;
        tracing::info!("salon node: the camera's intrinsics from {}: {intrinsics:?}", t.camera_info);
        profile.calibration.camera = Some(intrinsics);
        early.push_back((m, Instant::now()));
    }
    let profile = &profile;
    let last_message = Arc::new(std::sync::Mutex::new(None));
    let messages = LiveMessages {
        early,
        shared: Arc::clone(&shared),
        settings: settings.clone(),
        started: Instant::now(),
        last_message: None,
        newest_arrival: Arc::clone(&last_message),
    };
    let sink = DdsPublisher { writers, rates: Arc::clone(&rates), last_message };
    let started = Instant::now();
    let mut next_report = settings.report_every_s;
    let mut mark: Option<Mark> = None;
    let mut report_rates = |_: i64, _: Option<(i64, i64)>| {
        let elapsed = started.elapsed().as_secs_f64();
        if settings.report_every_s > 0.0 && elapsed >= next_report {
            next_report += settings.report_every_s;
            let queued_mb = std::mem::take(&mut shared.lock().high_water_bytes) as f64 / (1 << 20) as f64;
            if let Ok(r) = rates.lock() {
                let since = mark.get_or_insert_with(|| Mark { at: started, ..Mark::of(&Rates::default()) });
                tracing::info!("salon node: {}; at most {queued_mb:.1} MiB waiting", window_line(&r, since));
                *since = Mark::of(&r);
            }
        }
    };
    let name = format!("DDS domain {}", settings.domain_id);
    let result = crate::replay::live(&name, Box::new(messages), profile, out, Box::new(sink), &mut report_rates);
    // `live` has dropped the messages, whose `Drop` told the taking thread to stop.
    if taking.join().is_err() {
        tracing::warn!("salon node: the thread taking samples off DDS panicked");
    }
    let mut report = result?;
    let events = shared.lock().events.clone();
    if let Ok(r) = rates.lock() {
        let line = rates_line(&r);
        report.text.push_str(&format!("\n## Live\n\n{line}\n\n{}", events_table(&r, &events)));
        salon_io::atomic::write(out.join("summary.md"), &report.text).context("cannot write summary.md")?;
    }
    Ok(report)
}

/// The summary's table of what each topic got and lost on the graph.
fn events_table(r: &Rates, events: &BTreeMap<String, TopicEvents>) -> String {
    let mut t = String::from(
        "| topic | received | lost, queue full | unreadable | publishers matched | publishers gone | incompatible QoS |\n\
         |---|---:|---:|---:|---:|---:|---:|\n",
    );
    let topics: std::collections::BTreeSet<&String> = r.received.keys().chain(events.keys()).collect();
    for topic in topics {
        let e = events.get(topic).cloned().unwrap_or_default();
        t += &format!(
            "| `{topic}` | {} | {} | {} | {} | {} | {} |\n",
            r.received.get(topic).copied().unwrap_or(0),
            e.queue_full,
            e.unreadable,
            e.publishers_matched,
            e.publishers_lost,
            e.incompatible_qos
        );
    }
    t
}

/// The first message on `topic` within `wait_s` (None if none came), taken out of its queue;
/// the other topics' messages wait in theirs.
fn first_message(shared: &Shared, topic: &str, wait_s: f64) -> Option<RawMessage> {
    let started = Instant::now();
    let mut inbox = shared.lock();
    loop {
        if let Some(queue) = inbox.queues.get_mut(topic) {
            if let Some((m, _)) = queue.messages.pop_front() {
                queue.bytes -= m.data.len();
                return Some(m);
            }
        }
        let left = Duration::from_secs_f64(wait_s).checked_sub(started.elapsed())?;
        inbox = match shared.arrived.wait_timeout(inbox, left.min(Duration::from_millis(50))) {
            Ok((guard, _)) => guard,
            Err(poisoned) => poisoned.into_inner().0,
        };
    }
}

/// Where the counts stood at the last periodic report: its line covers what came since.
struct Mark {
    at: Instant,
    received: BTreeMap<String, usize>,
    maps: usize,
    latencies: usize,
}

impl Mark {
    fn of(r: &Rates) -> Mark {
        Mark {
            at: Instant::now(),
            received: r.received.clone(),
            maps: r.maps,
            latencies: r.latencies_dropped + r.latencies_s.len(),
        }
    }
}

/// The whole run so far: rates between the first and the latest message, latency over all maps.
fn rates_line(r: &Rates) -> String {
    let elapsed_s = match (r.first, r.last) {
        (Some(first), Some(last)) => last.duration_since(first).as_secs_f64(),
        _ => 0.0,
    };
    let none = Mark { at: Instant::now(), received: BTreeMap::new(), maps: 0, latencies: 0 };
    format!("{elapsed_s:.0} s of messages: {}", counts_line(r, &none, elapsed_s))
}

/// What came since `since`: rates, maps, latency of those maps, resident memory now.
fn window_line(r: &Rates, since: &Mark) -> String {
    let elapsed_s = since.at.elapsed().as_secs_f64();
    format!("the last {elapsed_s:.0} s: {}", counts_line(r, since, elapsed_s))
}

fn counts_line(r: &Rates, since: &Mark, elapsed_s: f64) -> String {
    let per_s = |n: usize| n as f64 / elapsed_s.max(1e-9);
    let topics: Vec<String> = r
        .received
        .iter()
        .map(|(t, &n)| format!("{t} {:.1}/s", per_s(n - since.received.get(t).copied().unwrap_or(0))))
        .collect();
    let first = since.latencies.saturating_sub(r.latencies_dropped).min(r.latencies_s.len());
    let mut sorted: Vec<f64> = r.latencies_s.iter().skip(first).copied().collect();
    sorted.sort_by(f64::total_cmp);
    let at = |q: f64| 1e3 * sorted[((sorted.len() as f64 - 1.0) * q).round() as usize];
    let latency = if sorted.is_empty() {
        "no map".to_string()
    } else {
        format!(
            "from taking the newest message to its map published: {:.0} ms median, {:.0} ms at the 95th percentile",
            at(0.5),
            at(0.95)
        )
    };
    let memory = resident_mb().map_or(String::new(), |mb| format!("; resident memory {mb:.0} MB"));
    let maps = r.maps - since.maps;
    format!(
        "in {}; maps {:.2}/s ({maps} published); {latency}{memory}",
        if topics.is_empty() { "nothing".to_string() } else { topics.join(", ") },
        per_s(maps),
    )
}

/// This process's resident memory (MB), where /proc tells it (Linux).
fn resident_mb() -> Option<f64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: f64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096.0 / 1e6)
}

/// What [`play`] did.
#[derive(Debug, Default)]
pub struct PlayReport {
    pub published: BTreeMap<String, usize>,
    /// Messages not played, by reason (a ROS 1 type salon cannot re-encode as ROS 2, a payload
    /// that does not decode).
    pub skipped: BTreeMap<String, usize>,
    pub recording_s: f64,
    pub wall_s: f64,
}

/// How [`play`] plays.
#[derive(Debug, Clone)]
pub struct PlaySettings {
    pub domain_id: u16,
    /// Times the recorded pace (0: as fast as possible).
    pub rate: f64,
    /// Seconds for readers to be discovered before the first message.
    pub discovery_s: f64,
    /// Topics left out (another publisher has them).
    pub exclude: Vec<String>,
    /// Plays the recording this many times, each pass's log times after the last's (the
    /// messages' own header stamps are not changed: a node sees its clock jump back at each pass).
    pub passes: usize,
}

/// `salon replay --publish`: the recording's messages onto DDS as `settings` say.
pub fn play(bag: &Path, settings: &PlaySettings) -> Result<PlayReport> {
    let (domain_id, rate, discovery_s, exclude) =
        (settings.domain_id, settings.rate, settings.discovery_s, &settings.exclude);
    if !(rate.is_finite() && rate >= 0.0) {
        bail!("--rate must be 0 (as fast as possible) or more, not {rate}");
    }
    if settings.passes == 0 {
        bail!("--loop must be at least 1");
    }
    let participant =
        DomainParticipant::new(domain_id).map_err(|e| anyhow::anyhow!("cannot join DDS domain {domain_id}: {e:?}"))?;
    let publisher =
        participant.create_publisher(&player_qos(false)).map_err(|e| anyhow::anyhow!("DDS publisher: {e:?}"))?;
    let mut writers: BTreeMap<String, DataWriter<Cdr, CdrAdapter>> = BTreeMap::new();
    let mut report = PlayReport::default();
    // Writers first, for every topic, so that readers find them before the first message.
    let mut first_pass = salon_io::Recording::open(bag)?;
    // Each topic's ROS 2 type; a ROS 1 bag's messages are re-encoded as CDR (its type's name from
    // the conversion of its first message; a topic that cannot be converted gets no writer).
    let mut topics: BTreeMap<String, String> = BTreeMap::new();
    let mut ros1 = salon_io::schemas::Ros1ToCdr::default();
    let mut unconvertible: BTreeMap<String, String> = BTreeMap::new();
    let (mut span_first, mut span_last) = (i64::MAX, i64::MIN);
    for m in first_pass.by_ref() {
        let Ok(m) = m else { break };
        (span_first, span_last) = (span_first.min(m.log_time_ns), span_last.max(m.log_time_ns));
        let topic = &m.channel.topic;
        if exclude.contains(topic) || topics.contains_key(topic) || unconvertible.contains_key(topic) {
            continue;
        }
        match m.channel.wire() {
            Some(Wire::Cdr) => {
                topics.insert(topic.clone(), m.channel.type_name.clone());
            }
            Some(Wire::Ros1) => match ros1.convert(&m) {
                Ok((type_name, _)) => {
                    topics.insert(topic.clone(), type_name);
                }
                Err(e) => {
                    unconvertible.insert(topic.clone(), format!("{topic}: not played ({e})"));
                }
            },
            None => {
                unconvertible.insert(topic.clone(), format!("{topic}: not played (cannot be decoded)"));
            }
        }
    }
    for (topic, type_name) in &topics {
        let transient = topic.ends_with("tf_static");
        let qos = player_qos(transient);
        let dds = participant
            .create_topic(dds_topic(topic), dds_type(type_name), &qos, TopicKind::NoKey)
            .map_err(|e| anyhow::anyhow!("DDS topic {topic}: {e:?}"))?;
        let writer = publisher
            .create_datawriter_no_key::<Cdr, CdrAdapter>(&dds, Some(qos))
            .map_err(|e| anyhow::anyhow!("DDS writer {topic}: {e:?}"))?;
        writers.insert(topic.clone(), writer);
    }
    // Discovery takes a few of the participants' announcements: wait all of `discovery_s`, then
    // on while writers are still finding subscribers.
    let waited = Instant::now();
    let mut since = Instant::now();
    loop {
        for w in writers.values() {
            while let Some(status) = w.try_recv_status() {
                if matches!(status, rustdds::DataWriterStatus::PublicationMatched { .. }) {
                    since = Instant::now();
                }
            }
        }
        let waited_s = waited.elapsed().as_secs_f64();
        if waited_s >= discovery_s && (since.elapsed() > Duration::from_secs(1) || waited_s > 2.0 * discovery_s) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let started = Instant::now();
    let mut first_log: Option<i64> = None;
    let mut last_log = 0;
    // Each pass starts a second after the last one ended.
    let pass_ns = (span_last - span_first).max(0) + 1_000_000_000;
    for pass in 0..settings.passes {
        let offset_ns = pass as i64 * pass_ns;
        for m in salon_io::Recording::open(bag)? {
            let m = m.with_context(|| format!("reading {}", bag.display()))?;
            if let Some(reason) = unconvertible.get(&m.channel.topic) {
                *report.skipped.entry(reason.clone()).or_default() += 1;
                continue;
            }
            let log_time_ns = m.log_time_ns + offset_ns;
            let first = *first_log.get_or_insert(log_time_ns);
            last_log = last_log.max(log_time_ns);
            if rate > 0.0 {
                let due = Duration::from_secs_f64(((log_time_ns - first) as f64 * 1e-9 / rate).max(0.0));
                if let Some(wait) = due.checked_sub(started.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            let Some(writer) = writers.get(&m.channel.topic) else { continue };
            let cdr = match m.channel.wire() {
                Some(Wire::Ros1) => match ros1.convert(&m) {
                    Ok((_, cdr)) => cdr,
                    Err(e) => {
                        *report.skipped.entry(format!("{}: {e}", m.channel.topic)).or_default() += 1;
                        continue;
                    }
                },
                _ => m.data,
            };
            match writer.write(Cdr(cdr), Some(nanos_to_timestamp(log_time_ns))) {
                Ok(()) => *report.published.entry(m.channel.topic.clone()).or_default() += 1,
                Err(e) => *report.skipped.entry(format!("{}: {e:?}", m.channel.topic)).or_default() += 1,
            }
        }
    }
    // Let reliable writers finish sending before the participant goes.
    std::thread::sleep(Duration::from_millis(500));
    report.recording_s = first_log.map_or(0.0, |f| (last_log - f) as f64 * 1e-9);
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_map_to_dds_names() {
        assert_eq!(dds_topic("/imu/data"), "rt/imu/data");
        assert_eq!(dds_type("sensor_msgs/Imu"), "sensor_msgs::msg::dds_::Imu_");
        assert_eq!(dds_type("sensor_msgs/msg/Imu"), "sensor_msgs::msg::dds_::Imu_");
        assert_eq!(ros_type("nav_msgs::msg::dds_::OccupancyGrid_").as_deref(), Some("nav_msgs/msg/OccupancyGrid"));
    }

    /// RustDDS 0.11.8 answers these with `todo!()` or `unimplemented!()` (a panic): the node
    /// and the player call none of them (matched subscribers come from `try_recv_status`). Check
    /// the list again when RustDDS is upgraded (`grep -rn "todo!()\|unimplemented!()" src`).
    #[test]
    fn no_rustdds_call_that_panics_is_made() {
        let panicking = [
            "get_liveliness_lost_status",
            "get_offered_incompatible_qos_status",
            "get_publication_matched_status",
            "get_matched_subscriptions",
            "wait_for_historical_data",
            "suspend_publications",
            "resume_publications",
            "wait_for_acknowledgments",
            "get_inconsistent_topic_status",
        ];
        let source = include_str!("ros2.rs");
        for name in panicking {
            assert!(!source.contains(&format!(".{name}(")), "ros2.rs calls RustDDS's unimplemented `{name}`");
        }
        assert!(source.contains(".try_recv_status("), "the matched-status events come from try_recv_status");
    }

    #[test]
    fn frames_and_clouds_get_the_shallow_history_whatever_the_spelling() {
        for large in ["sensor_msgs/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/PointCloud2"] {
            assert!(is_large(large), "{large}");
        }
        for small in ["sensor_msgs/Imu", "sensor_msgs/msg/CameraInfo", "my_msgs/msg/Image", "sensor_msgs/ImageX"] {
            assert!(!is_large(small), "{small}");
        }
    }

    #[test]
    fn timestamps_keep_nanoseconds() {
        for ns in [0i64, 1, 2, 3, 499_999_999, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789] {
            assert_eq!(timestamp_to_nanos(nanos_to_timestamp(ns)), ns);
        }
    }
}
