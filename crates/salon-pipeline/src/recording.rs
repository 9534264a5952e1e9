//! A recording (ROS 1 bag, ROS 2 MCAP) as a [`Source`]: messages on the profile's topics,
//! merged in log-time order within a reorder window, decoded from the file's own schemas, and
//! turned into readings: IMU rotated into the base frame, shock, odometry, the commanded twist
//! of legged robots, camera frames, and point clouds with their transforms (the profile's
//! calibration, else the recording's TF at the cloud's time).
//!
//! Each poll releases one message. What became of it is [`RecordingSource::last`]: its
//! topic and whether it gave readings, was only looked at, or was dropped (and why).

use crate::engine_feed::{RangeScan, Reading, Source};
use crate::profile::Profile;
use salon_core::image::RgbImage;
use salon_core::transform::Rigid;
use salon_io::messages as msg;
use salon_io::tf::TransformBuffer;
use salon_io::{RawMessage, Recording, Value};
use std::collections::{BTreeMap, BinaryHeap};

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Role {
    Image,
    Points,
    Imu,
    Odometry,
    Shock,
    Command,
    Tf,
    TfStatic,
}

fn role_of(profile: &Profile, topic: &str) -> Option<Role> {
    let t = &profile.topics;
    [
        (&t.image, Role::Image),
        (&t.points, Role::Points),
        (&t.imu, Role::Imu),
        (&t.odometry, Role::Odometry),
        (&t.shock, Role::Shock),
        (&t.commanded_twist, Role::Command),
        (&t.tf, Role::Tf),
        (&t.tf_static, Role::TfStatic),
    ]
    .into_iter()
    .find(|(name, _)| !name.is_empty() && name.as_str() == topic)
    .map(|(_, r)| r)
}

/// sensor_msgs/Image or CompressedImage.
pub fn decode_image(m: &RawMessage, v: &Value) -> salon_io::Result<RgbImage> {
    if m.channel.type_name.ends_with("CompressedImage") {
        msg::compressed_image(v)
    } else {
        msg::image(v)
    }
}

/// The camera frames of `topic` in a recording, one at least `every_s` of log time after the
/// one before, at most `max_frames` of them; frames that do not decode are passed over, and
/// reading ends quietly where the file is damaged (what came before is kept).
pub fn camera_frames(
    bag: &std::path::Path,
    topic: &str,
    every_s: f64,
    max_frames: usize,
) -> anyhow::Result<Vec<RgbImage>> {
    let mut images = vec![];
    let mut next_ns = i64::MIN;
    for m in Recording::open(bag)? {
        let Ok(m) = m else { break };
        if images.len() >= max_frames {
            break;
        }
        if m.channel.topic != topic || m.log_time_ns < next_ns {
            continue;
        }
        let Ok(value) = m.channel.decode(&m.data) else { continue };
        if let Ok(image) = decode_image(&m, &value) {
            images.push(image);
            next_ns = m.log_time_ns + (every_s * 1e9) as i64;
        }
    }
    Ok(images)
}

/// A header stamp, or the log time where the header carries none.
fn stamp_or_log_time(v: &Value, m: &RawMessage) -> i64 {
    match msg::header_stamp_ns(v) {
        Ok(s) if s > 0 => s,
        _ => m.log_time_ns,
    }
}

impl Role {
    /// The order of messages of one log time: that of a simulator step (shock, odometry with
    /// its TF and command, camera, scan, then IMU), the static transforms first. A recording
    /// keeps them so; a live node gets same-time messages of different topics in any order, and
    /// this makes it see them as a replay of the same messages does.
    fn rank(self) -> u8 {
        match self {
            Role::TfStatic => 0,
            Role::Shock => 1,
            Role::Odometry => 2,
            Role::Tf => 3,
            Role::Command => 4,
            Role::Image => 5,
            Role::Points => 6,
            Role::Imu => 7,
        }
    }
}

/// A message waiting in the reorder window, ordered by log time, then role ([`Role::rank`]),
/// then arrival.
struct Pending {
    log_time_ns: i64,
    arrival: u64,
    role: Role,
    message: RawMessage,
}
impl Pending {
    fn key(&self) -> (i64, u8, u64) {
        (self.log_time_ns, self.role.rank(), self.arrival)
    }
}
impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.key() == o.key()
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.key().cmp(&self.key()) // min-heap
    }
}

/// What became of the last released message.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Turned into readings (none for TF, which the source keeps itself).
    Used,
    /// Looked at only (a cloud between the described ones, a twist nobody learns from).
    LookedAt,
    /// Refused, and why (the reason starts with the topic).
    Dropped(String),
}

/// Raw messages as a recording or a live robot delivers them.
pub type Messages = Box<dyn Iterator<Item = salon_io::Result<salon_io::channel::RawMessage>>>;

/// A recording as readings.
pub struct RecordingSource<'p> {
    profile: &'p Profile,
    messages: Messages,
    ended: bool,
    heap: BinaryHeap<Pending>,
    window_ns: i64,
    released_ns: i64,
    arrival: u64,
    tf: TransformBuffer,
    /// The latest image's stamp and frame id.
    image: Option<(i64, String)>,
    measured_twist: Option<[f64; 6]>,
    clouds: usize,
    /// Whether clouds are described (there is a codebook), and whether commanded twists are wanted.
    describes: bool,
    velocity_tracking: bool,
    /// The released message: its topic and outcome.
    pub last: Option<(String, Outcome)>,
    /// Every message read, by topic: its type and count.
    pub seen: BTreeMap<String, (String, usize)>,
    pub messages_read: usize,
    pub first_log_ns: Option<i64>,
    pub newest_ns: i64,
    /// Messages refused before release (later than the reorder window), by reason.
    pub dropped: BTreeMap<String, usize>,
    /// Faults ridden through (a cloud's NaN points left out, an empty cloud), by kind.
    pub faults: BTreeMap<String, usize>,
    /// Per topic of the profile: silences longer than `replay.silence_s` (count, longest in s).
    pub silences: BTreeMap<String, (usize, f64)>,
    last_log_ns: BTreeMap<String, i64>,
    /// Where reading stopped early (a cut or corrupt file).
    pub stopped: Option<String>,
    /// The odometry's frame (the map frame unless the profile names one).
    pub odometry_frame: String,
    /// Per topic, the log time and content hash of its latest messages: a message seen
    /// again (a recorder that wrote it twice, a relay that replayed it) is dropped once counted.
    recent: BTreeMap<String, std::collections::VecDeque<(i64, u64)>>,
}

/// Messages remembered per topic to recognise a duplicate.
const DUPLICATE_MEMORY: usize = 64;

impl<'p> RecordingSource<'p> {
    /// `describes`: the caller has a codebook for clouds; `velocity_tracking`: the engine learns
    /// from the commanded twist.
    pub fn open(
        path: &std::path::Path,
        profile: &'p Profile,
        describes: bool,
        velocity_tracking: bool,
    ) -> salon_io::Result<RecordingSource<'p>> {
        Ok(RecordingSource::from_messages(Box::new(Recording::open(path)?), profile, describes, velocity_tracking))
    }

    /// The same over any stream of raw messages in arrival order: a live robot's, say
    /// (`salon node`), whose stream ends when the node stops.
    pub fn from_messages(
        messages: Messages,
        profile: &'p Profile,
        describes: bool,
        velocity_tracking: bool,
    ) -> RecordingSource<'p> {
        RecordingSource {
            profile,
            messages,
            ended: false,
            heap: BinaryHeap::new(),
            window_ns: (profile.replay.reorder_window_s * 1e9) as i64,
            released_ns: i64::MIN,
            arrival: 0,
            tf: TransformBuffer::new(profile.replay.tf_history_s, profile.replay.tf_tolerance_s),
            image: None,
            measured_twist: None,
            clouds: 0,
            describes,
            velocity_tracking,
            last: None,
            seen: BTreeMap::new(),
            messages_read: 0,
            first_log_ns: None,
            newest_ns: i64::MIN,
            dropped: BTreeMap::new(),
            faults: BTreeMap::new(),
            silences: BTreeMap::new(),
            last_log_ns: BTreeMap::new(),
            stopped: None,
            odometry_frame: String::new(),
            recent: BTreeMap::new(),
        }
    }

    /// The latest image's frame id.
    pub fn image_frame(&self) -> Option<&str> {
        self.image.as_ref().map(|(_, f)| f.as_str())
    }

    /// The next message due out of the reorder window (all of them once the file has ended).
    fn due(&mut self) -> Option<Pending> {
        let ready = self.heap.peek().is_some_and(|p| self.ended || p.log_time_ns <= self.newest_ns - self.window_ns);
        let p = if ready { self.heap.pop() } else { None }?;
        self.released_ns = p.log_time_ns;
        Some(p)
    }

    /// Reads one message into the window; false at the end of the file.
    fn read(&mut self) -> bool {
        let m = match self.messages.next() {
            None => return false,
            Some(Err(e)) => {
                self.stopped = Some(e.to_string());
                return false;
            }
            Some(Ok(m)) => m,
        };
        self.messages_read += 1;
        let entry = self.seen.entry(m.channel.topic.clone()).or_insert_with(|| (m.channel.type_name.clone(), 0));
        entry.1 += 1;
        self.first_log_ns.get_or_insert(m.log_time_ns);
        let Some(role) = role_of(self.profile, &m.channel.topic) else { return true };
        if role != Role::TfStatic {
            self.note_silence(&m);
        }
        if self.is_duplicate(&m) {
            let reason = format!("{}: duplicate (same log time and bytes as an earlier message)", m.channel.topic);
            *self.dropped.entry(reason).or_default() += 1;
            return true;
        }
        let late = m.log_time_ns < self.released_ns;
        if late && role != Role::TfStatic {
            let reason = format!("{}: arrived later than the reorder window", m.channel.topic);
            *self.dropped.entry(reason).or_default() += 1;
            return true;
        }
        self.newest_ns = self.newest_ns.max(m.log_time_ns);
        // Static transforms hold at any time: a late one (a live node that joins after the
        // mounts were sent, and gets them from the publisher's history) is taken now.
        let log_time_ns = if late { self.released_ns } else { m.log_time_ns };
        self.heap.push(Pending { log_time_ns, arrival: self.arrival, role, message: m });
        self.arrival += 1;
        true
    }

    /// Counts the silence before `m` on its topic, when longer than `replay.silence_s`.
    fn note_silence(&mut self, m: &RawMessage) {
        let silence_ns = (self.profile.replay.silence_s * 1e9) as i64;
        let previous = self.last_log_ns.insert(m.channel.topic.clone(), m.log_time_ns);
        if let Some(gap) = previous.map(|p| m.log_time_ns - p).filter(|&g| g > silence_ns) {
            let entry = self.silences.entry(m.channel.topic.clone()).or_insert((0, 0.0));
            entry.0 += 1;
            entry.1 = entry.1.max(gap as f64 * 1e-9);
        }
    }

    /// Whether `m` repeats one of its topic's latest messages (and remembers it if not).
    fn is_duplicate(&mut self, m: &RawMessage) -> bool {
        use std::hash::{Hash, Hasher};
        // SipHash with fixed keys: the same bytes hash alike in every run.
        let mut h = std::collections::hash_map::DefaultHasher::new();
        m.data.hash(&mut h);
        let key = (m.log_time_ns, h.finish());
        let recent = match self.recent.get_mut(&m.channel.topic) {
            Some(r) => r,
            None => self.recent.entry(m.channel.topic.clone()).or_default(),
        };
        if recent.contains(&key) {
            return true;
        }
        if recent.len() == DUPLICATE_MEMORY {
            recent.pop_front();
        }
        recent.push_back(key);
        false
    }

    fn fixed_or_tf(&self, fixed: Option<Rigid>, target: &str, source: &str, stamp_ns: i64) -> Result<Rigid, String> {
        if let Some(f) = fixed {
            return Ok(f);
        }
        self.tf.lookup(target, source, stamp_ns).map_err(|e| e.to_string())
    }

    /// One decoded message's readings; Ok(false) when it was only looked at.
    fn readings(&mut self, role: Role, m: &RawMessage, v: &Value, out: &mut Vec<Reading>) -> Result<bool, String> {
        // The profile outlives `self`'s borrows: no copies of its strings per message.
        let profile = self.profile;
        let cal = &profile.calibration;
        match role {
            Role::Imu => {
                let mut s = msg::imu(v).map_err(|e| e.to_string())?;
                s.stamp_ns = stamp_or_log_time(v, m);
                let base = &profile.frames.base;
                let rotation = match cal.imu_extrinsic {
                    Some(e) => Some(e.rigid()),
                    None => {
                        let frame = msg::header_frame(v).map(msg::trim_slash).unwrap_or_default();
                        let known = !frame.is_empty() && frame != *base && self.tf.has_frame(&frame);
                        known.then(|| self.tf.lookup(base, &frame, s.stamp_ns).ok()).flatten()
                    }
                };
                if let Some(r) = rotation {
                    s.accel_mps2 = r.rotate(s.accel_mps2);
                    s.gyro_rps = r.rotate(s.gyro_rps);
                }
                out.push(Reading::Imu(s));
            }
            Role::Odometry => {
                let (mut odom, frame, _) = msg::odometry(v).map_err(|e| e.to_string())?;
                odom.stamp_ns = stamp_or_log_time(v, m);
                if self.odometry_frame.is_empty() {
                    self.odometry_frame = msg::trim_slash(&frame);
                }
                let (l, a) = (odom.linear_velocity_mps, odom.angular_velocity_rps);
                self.measured_twist = Some([l[0], l[1], l[2], a[0], a[1], a[2]]);
                out.push(Reading::Odometry(odom));
            }
            Role::Tf | Role::TfStatic => {
                for t in msg::transforms(v).map_err(|e| e.to_string())? {
                    self.tf.insert(&t, role == Role::TfStatic);
                }
            }
            Role::Shock => {
                // std_msgs/Float32 `data`, or the named field of another message (Racepak `rear_left`).
                let raw = v.f64_at(&profile.topics.shock_field).map_err(|e| e.to_string())?;
                let travel_m = cal.shock_scale * (raw - cal.shock_offset);
                out.push(Reading::Shock { stamp_ns: stamp_or_log_time(v, m), travel_m });
            }
            Role::Command => {
                let (stamp, commanded) = msg::twist_stamped(v).map_err(|e| e.to_string())?;
                let stamp_ns = if stamp > 0 { stamp } else { m.log_time_ns };
                if !self.velocity_tracking {
                    return Ok(false);
                }
                let Some(measured) = self.measured_twist else { return Err("no odometry twist yet".into()) };
                out.push(Reading::Twists { stamp_ns, commanded, measured });
            }
            Role::Image => {
                let image = decode_image(m, v).map_err(|e| e.to_string())?;
                let frame = msg::header_frame(v).map(msg::trim_slash).unwrap_or_default();
                let stamp_ns = stamp_or_log_time(v, m);
                // The profile names the intrinsics whenever it names an image topic (validated).
                let Some(camera) = cal.camera else { return Err("calibration.camera is not set".into()) };
                if (camera.width, camera.height) != (image.width, image.height) {
                    return Err(format!(
                        "image is {} × {}, the profile's camera {} × {}",
                        image.width, image.height, camera.width, camera.height
                    ));
                }
                self.image = Some((stamp_ns, frame));
                out.push(Reading::Camera { stamp_ns, image, camera });
            }
            Role::Points => return self.points(m, v, out),
        }
        Ok(true)
    }

    fn points(&mut self, m: &RawMessage, v: &Value, out: &mut Vec<Reading>) -> Result<bool, String> {
        self.clouds += 1;
        if !self.clouds.is_multiple_of(self.profile.replay.describe_every_clouds) {
            return Ok(false);
        }
        if !self.describes {
            return Err("no codebook (no camera images to fit one on)".into());
        }
        let stamp_ns = stamp_or_log_time(v, m);
        let Some((_, image_frame)) = &self.image else { return Err("no camera image yet".into()) };
        let frames = &self.profile.frames;
        let points_frame = if frames.points.is_empty() {
            msg::header_frame(v).map(msg::trim_slash).unwrap_or_default()
        } else {
            frames.points.clone()
        };
        let camera_frame = if frames.camera.is_empty() { image_frame } else { &frames.camera };
        let cal = &self.profile.calibration;
        let base_from_points =
            self.fixed_or_tf(cal.points_extrinsic.map(|e| e.rigid()), &frames.base, &points_frame, stamp_ns)?;
        let base_from_camera =
            self.fixed_or_tf(cal.camera_extrinsic.map(|e| e.rigid()), &frames.base, camera_frame, stamp_ns)?;
        let (points, non_finite) = msg::point_cloud_counted(v).map_err(|e| e.to_string())?;
        if non_finite > 0 {
            let what = format!("{}: points with a NaN or infinite coordinate left out", m.channel.topic);
            *self.faults.entry(what).or_default() += 1;
        }
        if points.is_empty() {
            *self.faults.entry(format!("{}: empty clouds (nothing to fuse)", m.channel.topic)).or_default() += 1;
        }
        let camera_from_points = base_from_camera.inverse().compose(&base_from_points);
        let scan = RangeScan { stamp_ns, points, camera_from_points, base_from_points, world_from_points: None };
        out.push(Reading::Scan(Box::new(scan)));
        Ok(true)
    }

    /// Decodes a released message into `out`; what became of it goes to `last`.
    fn release(&mut self, p: Pending, out: &mut Vec<Reading>) {
        let m = &p.message;
        let topic = m.channel.topic.clone();
        let outcome = match m.channel.decode(&m.data) {
            Err(e) => Outcome::Dropped(format!("{topic}: {e}")),
            Ok(v) => {
                let start = out.len();
                match self.readings(p.role, m, &v, out) {
                    Ok(true) => Outcome::Used,
                    Ok(false) => Outcome::LookedAt,
                    Err(reason) => {
                        out.truncate(start);
                        Outcome::Dropped(format!("{topic}: {reason}"))
                    }
                }
            }
        };
        self.last = Some((topic, outcome));
    }
}

impl Source for RecordingSource<'_> {
    fn poll(&mut self, out: &mut Vec<Reading>) -> anyhow::Result<bool> {
        loop {
            if let Some(p) = self.due() {
                self.release(p, out);
                return Ok(true);
            }
            if self.ended {
                return Ok(false);
            }
            self.ended = !self.read();
        }
    }
}
