//! `salon replay --bag PATH --profile FILE --out DIR`: the whole pipeline on a recording.
//!
//! Messages are merged in log-time order (within a reorder window), decoded from the
//! file's own schemas, and fed to the engine: IMU (rotated into the base frame), shock,
//! odometry, the commanded twist of legged robots, and point clouds described by the
//! latest camera image (transforms from the profile's calibration, else the recording's
//! TF, interpolated at the cloud's time). Every `map_period_s` of recording time the
//! maps are computed and written to `DIR/maps.mcap` (grid_map_msgs/GridMap with layers
//! cost, speed, ood, known; nav_msgs/OccupancyGrid; the camera image with the costmap
//! drawn on it); PNG snapshots go to `DIR/snapshots/`, and `DIR/summary.md` says what
//! was used, what was dropped and why.

use crate::describe::{ood_normaliser, Describer};
use crate::engine_feed::{EngineFeed, Fed, Reading, Source};
use crate::picture::figure::{cell_colour, layer_figure, Ramp, RobotMark};
use crate::profile::Profile;
use crate::recording::{Outcome, RecordingSource};
use crate::view::{MapViewer, ViewFrame};
use anyhow::{bail, Context, Result};
use salon_core::codebook::Codebook;
use salon_core::config::RoughnessSource;
use salon_core::image::RgbImage;
use salon_core::maps::{layer, Maps};
use salon_core::pose::Odometry;
use salon_core::Salon;
use salon_io::mcap::WriteOptions;
use salon_io::messages::{self as msg, GridLayers};
use salon_io::schemas::TypedWriter;
use salon_io::Value;
use salon_vision::backbone::Backbone;
use salon_vision::camera::ProjectionConfig;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a replay did, for the summary and the tests.
#[derive(Debug, Default)]
pub struct ReplayReport {
    pub text: String,
    pub messages_read: usize,
    pub messages_used: usize,
    /// Dropped messages by reason.
    pub dropped: BTreeMap<String, usize>,
    /// Faults ridden through (clock jumps, NaN points, empty clouds), by kind.
    pub faults: BTreeMap<String, usize>,
    /// Topics silent for longer than `replay.silence_s`: how often, and the longest (s).
    pub silences: BTreeMap<String, (usize, f64)>,
    pub map_updates: usize,
    pub buffer_rows: usize,
    pub points_fused: usize,
    /// Camera frames skipped because vision was still at work on an earlier one
    /// (`replay.vision_latency_s`).
    pub frames_skipped: usize,
    /// Roughness windows over the whole replay (summed `UpdateStats`).
    pub windows: salon_core::engine::UpdateStats,
    /// Every roughness value the engine computed, in time order (for a fleet's statistics).
    pub roughness: Vec<f64>,
    pub recording_s: f64,
    pub wall_s: f64,
    /// Where reading stopped early (a cut or corrupt file).
    pub stopped: Option<String>,
}

/// The codebook (and OOD normaliser) the replay describes points with: the profile's
/// file, or k-means on the recording's first images.
fn codebook(profile: &Profile, bag: &Path, backbone: &dyn Backbone) -> Result<Option<(Codebook, Option<f64>)>> {
    let v = &profile.vision;
    if !v.codebook_file.is_empty() {
        let bytes =
            std::fs::read(&v.codebook_file).with_context(|| format!("cannot read codebook {}", v.codebook_file))?;
        let codebook = Codebook::from_bytes(&bytes).with_context(|| format!("codebook {}", v.codebook_file))?;
        salon_vision::labels::check_codebook(&codebook, backbone)?;
        return Ok(Some((codebook, None)));
    }
    let images = crate::recording::camera_frames(bag, &profile.topics.image, v.codebook_every_s, v.codebook_images)?;
    if images.is_empty() {
        return Ok(None);
    }
    let codebook = salon_vision::labels::fit_codebook(&images, backbone, v.codebook_samples_per_image, &v.kmeans)?;
    let residual = ood_normaliser(&images, backbone, &codebook, v.ood_quantile)?;
    Ok(Some((codebook, Some(residual))))
}

/// The output topics: name and ROS 2 type, indexed by [`GRID`], [`OCCUPANCY`], [`OVERLAY`].
pub const MAP_TOPICS: [(&str, &str); 3] = [
    ("/salon/maps", "grid_map_msgs/GridMap"),
    ("/salon/costmap", "nav_msgs/OccupancyGrid"),
    ("/salon/camera_costmap", "sensor_msgs/Image"),
];

/// Where the maps go besides `out/maps.mcap`: a live node publishes each message as it is made.
pub trait MapPublisher {
    /// One message of `topic` (of [`MAP_TOPICS`]), as ROS 2 CDR with its 4-byte header.
    fn publish(&mut self, topic: &str, type_name: &str, stamp_ns: i64, cdr: &[u8]) -> Result<()>;
}

/// The output file: maps as GridMap and OccupancyGrid, and the camera with the costmap on it;
/// and the live publisher, when there is one.
struct MapOutput {
    writer: TypedWriter<salon_io::atomic::AtomicFile>,
    publisher: Option<Box<dyn MapPublisher>>,
}

const GRID: usize = 0;
const OCCUPANCY: usize = 1;
const OVERLAY: usize = 2;

impl MapOutput {
    fn create(path: &Path, publisher: Option<Box<dyn MapPublisher>>) -> Result<MapOutput> {
        let file = salon_io::atomic::AtomicFile::create(path)?;
        let writer = TypedWriter::new(file, WriteOptions::default(), &MAP_TOPICS)?;
        Ok(MapOutput { writer, publisher })
    }

    /// One map message into the file and, live, onto the graph: the same CDR bytes, encoded once.
    fn write(&mut self, output: usize, stamp_ns: i64, value: &Value) -> Result<()> {
        let cdr = self.writer.write_returning(output, stamp_ns, value)?;
        if let Some(publisher) = &mut self.publisher {
            let (topic, type_name) = MAP_TOPICS[output];
            publisher.publish(topic, type_name, stamp_ns, &cdr)?;
        }
        Ok(())
    }
}

/// The camera frame with each described point coloured by the cost of its cell.
fn overlay(image: &RgbImage, points: &[([f64; 2], [f64; 2])], maps: &Maps) -> RgbImage {
    let mut out = image.clone();
    let ramp = Ramp::cost();
    for (uv, xy) in points {
        let Some(cell) = maps.cell_of(*xy) else { continue };
        let Some(c) = cell_colour(maps, maps.cost(), maps.index(cell), &ramp) else { continue };
        let (x0, y0) = (uv[0].round() as i64, uv[1].round() as i64);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (x, y) = (x0 + dx, y0 + dy);
            if x >= 0 && y >= 0 && (x as usize) < out.width && (y as usize) < out.height {
                let p = (y as usize * out.width + x as usize) * 3;
                out.rgb[p..p + 3].copy_from_slice(&c);
            }
        }
    }
    out
}

struct Replayer<'a, 'v> {
    profile: &'a Profile,
    /// The engine, fed through the one driver (which keeps the latest image and its features).
    driver: EngineFeed<'a>,
    /// Described points of the latest cloud: image pixel and world (x, y).
    overlay_points: Vec<([f64; 2], [f64; 2])>,
    clock_ns: Option<i64>,
    next_update_ns: Option<i64>,
    next_snapshot_ns: Option<i64>,
    output: MapOutput,
    out_dir: PathBuf,
    report: ReplayReport,
    used: BTreeMap<String, usize>,
    snapshots: usize,
    /// Camera frames kept for the caller (`salon label --serve`): how often, and those kept.
    keep_frames: Option<KeepFrames>,
    kept: Vec<(f64, RgbImage)>,
    next_kept_ns: Option<i64>,
    /// A live viewer shown every map update (`salon replay --rerun`), and the latest scan's
    /// points for it (kept only when there is one).
    viewer: Option<&'v mut dyn MapViewer>,
    view_points: Vec<[f64; 3]>,
}

/// Which camera frames [`replay_keeping`] keeps: one every `every_s` of recording time, at most
/// `max_frames`.
#[derive(Debug, Clone, Copy)]
pub struct KeepFrames {
    pub every_s: f64,
    pub max_frames: usize,
}

/// What a replay leaves besides its files: the engine as the recording left it, the describer
/// it described the points with (none when the profile names no camera), and the camera
/// frames kept on the way (seconds into the recording, image).
pub struct ReplayEnd {
    pub engine: Salon,
    pub describer: Option<Describer>,
    pub frames: Vec<(f64, RgbImage)>,
}

impl Replayer<'_, '_> {
    fn drop_message(&mut self, reason: String) {
        *self.report.dropped.entry(reason).or_default() += 1;
    }

    /// The readings of one released message into the engine, and what became of the message.
    fn handle(&mut self, topic: &str, outcome: Outcome, readings: &mut Vec<Reading>) {
        match outcome {
            Outcome::LookedAt => {}
            Outcome::Dropped(reason) => self.drop_message(reason),
            Outcome::Used => {
                // A refused reading drops the message; none of its readings come after it.
                let refused = readings.drain(..).find_map(|reading| self.feed(reading).err());
                match refused {
                    Some(reason) => self.drop_message(format!("{topic}: {reason}")),
                    None => *self.used.entry(topic.to_string()).or_default() += 1,
                }
            }
        }
        readings.clear();
    }

    /// One reading to the driver; the clock moves with proprioception as it comes, and with a
    /// scan once it is described.
    fn feed(&mut self, reading: Reading) -> Result<(), String> {
        let scan_stamp = if let Reading::Scan(scan) = &reading { Some(scan.stamp_ns) } else { None };
        match &reading {
            Reading::Imu(s) => self.advance_clock(s.stamp_ns),
            Reading::Odometry(o) => self.advance_clock(o.stamp_ns),
            Reading::Shock { stamp_ns, .. } | Reading::Twists { stamp_ns, .. } => self.advance_clock(*stamp_ns),
            Reading::Camera { .. } | Reading::Scan(_) => {}
        }
        let is_frame = matches!(reading, Reading::Camera { .. });
        let fed = self.driver.feed(reading)?;
        if is_frame && matches!(fed, Fed::Ignored) {
            self.report.frames_skipped += 1;
        }
        let Fed::Described { scan, fused } = fed else { return Ok(()) };
        // Feature pixels back to image pixels for the overlay (a scan is described only with
        // the profile's camera, so it is there).
        if let Some(k) = &self.profile.calibration.camera {
            let k_feat = &scan.feature_camera;
            let (sx, sy) = (k.width as f64 / k_feat.width as f64, k.height as f64 / k_feat.height as f64);
            self.overlay_points = scan
                .feature_pixels
                .iter()
                .zip(&scan.points_world)
                .map(|(uv, p)| ([(uv[0] + 0.5) * sx - 0.5, (uv[1] + 0.5) * sy - 0.5], [p[0], p[1]]))
                .collect();
        }
        if self.viewer.is_some() {
            self.view_points.clone_from(&scan.points_world);
        }
        if let Some(stamp) = scan_stamp {
            self.advance_clock(stamp);
        }
        self.report.points_fused += fused;
        Ok(())
    }

    fn advance_clock(&mut self, stamp_ns: i64) {
        let jump_ns = (self.profile.replay.clock_jump_s * 1e9) as i64;
        if let Some(clock) = self.clock_ns.filter(|&c| (stamp_ns - c).abs() > jump_ns) {
            // A clock jump: the old stamps mean nothing to the new ones. Start the time series
            // and the map schedule again from here; what was learned stays.
            let direction = if stamp_ns > clock { "forward" } else { "back" };
            *self.report.faults.entry(format!("clock jumps {direction} (time series restarted)")).or_default() += 1;
            if let Err(e) = self.driver.engine.restart_clock() {
                self.drop_message(format!("clock jump: {e}"));
            }
            self.clock_ns = Some(stamp_ns);
            self.next_update_ns = None;
            self.next_snapshot_ns = None;
            return;
        }
        self.clock_ns = Some(self.clock_ns.map_or(stamp_ns, |c| c.max(stamp_ns)));
    }

    /// Map updates (and snapshots) due by the clock.
    fn maybe_update(&mut self, source: &RecordingSource) -> Result<()> {
        let Some(now) = self.clock_ns else { return Ok(()) };
        let period = (self.profile.replay.map_period_s * 1e9) as i64;
        let due = *self.next_update_ns.get_or_insert(now + period);
        if now < due || self.driver.engine.latest_pose().is_none() {
            return Ok(());
        }
        self.next_update_ns = Some(due + period * ((now - due) / period + 1));
        match self.driver.engine.update_at(now, self.profile.replay.cost_speed_mps) {
            Ok(update) => {
                self.report.map_updates += 1;
                self.report.buffer_rows = update.buffer_rows;
                let (w, s) = (&mut self.report.windows, &update.stats);
                w.windows_offered += s.windows_offered;
                w.windows_admitted += s.windows_admitted;
                w.windows_with_gaps += s.windows_with_gaps;
                w.windows_without_pose += s.windows_without_pose;
                w.windows_over_unknown_cells += s.windows_over_unknown_cells;
                self.report.roughness.extend(update.roughness.iter().map(|r| r.roughness));
                self.write_maps(now, &update.maps, source)?;
            }
            Err(e) => self.drop_message(format!("map update: {e}")),
        }
        Ok(())
    }

    fn write_maps(&mut self, now: i64, maps: &Maps, source: &RecordingSource) -> Result<()> {
        let z = self.driver.engine.latest_pose().map_or(0.0, |p: &Odometry| p.position_m[2]);
        // The profile's map frame, else the odometry's, else `odom`.
        let frame = [&self.profile.replay.map_frame, &source.odometry_frame]
            .into_iter()
            .find(|f| !f.is_empty())
            .map_or("odom", |f| f.as_str());
        let values = gridmap_layers(maps);
        let layers = GridLayers {
            stamp_ns: now,
            frame,
            size: maps.size,
            resolution_m: maps.resolution_m,
            origin_m: maps.origin_m,
            z_m: z,
            layers: values.iter().map(|(name, v)| (*name, v.as_ref())).collect(),
        };
        let grid = msg::grid_map_value(&layers)?;
        self.output.write(GRID, now, &grid)?;
        let occupancy =
            msg::occupancy_value(&layers, maps.cost(), maps.known(), self.profile.replay.occupancy_full_cost);
        self.output.write(OCCUPANCY, now, &occupancy)?;
        let drawn = self.driver.latest_image().map(|(_, image)| overlay(image, &self.overlay_points, maps));
        if let (Some(frame), Some(drawn)) = (source.image_frame(), &drawn) {
            let v = msg::image_value(now, frame, drawn);
            self.output.write(OVERLAY, now, &v)?;
        }
        if let Some(viewer) = self.viewer.as_mut() {
            let robot = self.driver.engine.latest_pose().map(|p: &Odometry| RobotMark {
                pose: [p.position_m[0], p.position_m[1], salon_core::pose::yaw_of(&p.orientation)],
                footprint_m: self.profile.robot.footprint_m,
                path: vec![],
            });
            viewer.show(&ViewFrame {
                time_s: (now - source.first_log_ns.unwrap_or(now)) as f64 * 1e-9,
                maps,
                camera_with_costmap: drawn.as_ref(),
                points_m: &self.view_points,
                robot: robot.as_ref(),
                max_speed_mps: self.driver.engine.config().maps.max_velocity_mps,
            })?;
        }
        if let (Some(keep), Some((_, image))) = (self.keep_frames, self.driver.latest_image()) {
            if self.kept.len() < keep.max_frames && now >= *self.next_kept_ns.get_or_insert(now) {
                self.next_kept_ns = Some(now + (keep.every_s * 1e9) as i64);
                self.kept.push(((now - source.first_log_ns.unwrap_or(now)) as f64 * 1e-9, image.clone()));
            }
        }
        let every = self.profile.replay.snapshot_every_s;
        if every > 0.0 && now >= *self.next_snapshot_ns.get_or_insert(now) {
            self.next_snapshot_ns = Some(now + (every * 1e9) as i64);
            let dir = self.out_dir.join("snapshots");
            std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            let v_max = self.driver.engine.config().maps.max_velocity_mps;
            let n = self.snapshots;
            // The robot where the odometry last put it (the maps' frame); a replay has no plan.
            let robot = self.driver.engine.latest_pose().map(|p: &Odometry| RobotMark {
                pose: [p.position_m[0], p.position_m[1], salon_core::pose::yaw_of(&p.orientation)],
                footprint_m: self.profile.robot.footprint_m,
                path: vec![],
            });
            let at = (now - source.first_log_ns.unwrap_or(now)) as f64 * 1e-9;
            let r_max = self.driver.engine.config().maps.r_max;
            for name in &self.profile.replay.snapshot_layers {
                let title = match name.as_str() {
                    layer::COST => format!("costmap at {:.1} m/s, {at:.0} s", maps.cost_speed_mps),
                    layer::SPEED => format!("speed limit for r_max {r_max:.2}, {at:.0} s"),
                    other => format!("{other}, {at:.0} s"),
                };
                let figure = layer_figure(maps, name, v_max, &title, robot.as_ref())
                    .with_context(|| format!("replay.snapshot_layers: the maps have no layer `{name}`"))?;
                figure.save(&dir.join(format!("{name}_{n:04}.png")))?;
            }
            self.snapshots += 1;
        }
        Ok(())
    }
}

/// Every layer of the maps as a GridMap layer, by its name, masks as 0 / 1: what `maps.mcap`
/// holds, so a new layer is written with no change here.
pub fn gridmap_layers(maps: &Maps) -> Vec<(&str, Cow<'_, [f32]>)> {
    maps.layers().iter().map(|l| (l.name.as_str(), l.values.as_f32())).collect()
}

/// Where a replay is: the newest log time read, and the recording's span when its index
/// gives one (for a progress bar).
pub type ProgressHook<'a> = &'a mut dyn FnMut(i64, Option<(i64, i64)>);

/// Runs the replay and writes `out/maps.mcap`, `out/snapshots/`, `out/summary.md`;
/// `progress` hears of every message's log time.
pub fn replay(bag: &Path, profile: &Profile, out: &Path, progress: ProgressHook) -> Result<ReplayReport> {
    Ok(replay_keeping(bag, profile, out, progress, None)?.0)
}

/// [`replay`], every map update also shown to `viewer` (`salon replay --rerun`), which is
/// finished after the last.
pub fn replay_viewed(
    bag: &Path,
    profile: &Profile,
    out: &Path,
    progress: ProgressHook,
    viewer: Option<&mut dyn MapViewer>,
) -> Result<ReplayReport> {
    Ok(run(Input::Recording(bag), profile, out, progress, None, None, viewer)?.0)
}

/// [`replay`], also handing back the engine, the describer and the camera frames `keep` asks
/// for.
pub fn replay_keeping(
    bag: &Path,
    profile: &Profile,
    out: &Path,
    progress: ProgressHook,
    keep: Option<KeepFrames>,
) -> Result<(ReplayReport, ReplayEnd)> {
    run(Input::Recording(bag), profile, out, progress, keep, None, None)
}

/// The pipeline on a live stream of messages (`salon node`): what [`replay`] does to a
/// recording, until the stream ends, with every map message also given to `publisher`. The
/// codebook must come from the profile (`vision.codebook_file`): there is no recording to fit
/// one on.
pub fn live(
    name: &str,
    messages: crate::recording::Messages,
    profile: &Profile,
    out: &Path,
    publisher: Box<dyn MapPublisher>,
    progress: ProgressHook,
) -> Result<ReplayReport> {
    Ok(run(Input::Live { name, messages }, profile, out, progress, None, Some(publisher), None)?.0)
}

/// A live stream warns, on stderr, the first time each reason to drop a message comes (the
/// reasons name their topic); a replay only counts them, in its summary.
#[derive(Default)]
struct DropWarnings {
    live: bool,
    warned: std::collections::BTreeSet<String>,
    reasons_seen: usize,
}

impl DropWarnings {
    /// So many reasons warned about, then only counted: a reason may carry a changing detail.
    const MAX: usize = 50;

    fn note(&mut self, read: &BTreeMap<String, usize>, fed: &BTreeMap<String, usize>) {
        if !self.live || read.len() + fed.len() == self.reasons_seen {
            return;
        }
        self.reasons_seen = read.len() + fed.len();
        for reason in read.keys().chain(fed.keys()) {
            if self.warned.len() < Self::MAX && self.warned.insert(reason.clone()) {
                tracing::warn!("salon node: dropped a message: {reason} (counted in summary.md)");
            }
        }
    }
}

/// What the pipeline reads: a recording file, or a live stream.
enum Input<'a> {
    Recording(&'a Path),
    Live { name: &'a str, messages: crate::recording::Messages },
}

fn run(
    input: Input,
    profile: &Profile,
    out: &Path,
    progress: ProgressHook,
    keep: Option<KeepFrames>,
    publisher: Option<Box<dyn MapPublisher>>,
    viewer: Option<&mut dyn MapViewer>,
) -> Result<(ReplayReport, ReplayEnd)> {
    if let Some(k) = keep {
        if !(k.every_s.is_finite() && k.every_s > 0.0) {
            bail!("frames must be kept every so many seconds (more than 0), not {}", k.every_s);
        }
    }
    let shown = match &input {
        Input::Recording(bag) => bag.to_path_buf(),
        Input::Live { name, .. } => PathBuf::from(name),
    };
    let bag = shown.as_path();
    let t0 = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut notes = vec![];
    let uses_vision = !profile.topics.image.is_empty() && !profile.topics.points.is_empty();
    let describer = if uses_vision {
        profile.calibration.camera.context("calibration.camera: an image topic needs the intrinsics")?;
        let backbone = profile.vision.backbone_spec()?.build()?;
        let fitted = match &input {
            Input::Recording(bag) => codebook(profile, bag, backbone.as_ref())?,
            Input::Live { .. } if profile.vision.codebook_file.is_empty() => bail!(
                "vision.codebook_file: a live node needs the profile's codebook (fit one with `salon codebook \
                 fit`, or take a labeller's codebook.bin); there is no recording to fit one on"
            ),
            Input::Live { .. } => codebook(profile, bag, backbone.as_ref())?,
        };
        match fitted {
            Some((codebook, residual_max)) => {
                Some(Describer { backbone, codebook, residual_max, projection: ProjectionConfig::default() })
            }
            None => {
                notes.push(format!(
                    "no decodable image on `{}`: no codebook, the maps stay unknown",
                    profile.topics.image
                ));
                None
            }
        }
    } else {
        notes.push("the profile names no image and point topics: the maps stay unknown".to_string());
        None
    };
    let config = crate::robots::engine_config(profile, describer.as_ref().and_then(|d| d.residual_max));
    let k = describer.as_ref().map_or(profile.vision.kmeans.k, |d| d.k());
    let engine = Salon::new(config, k)?;
    let max_image_age_s = Some(profile.replay.max_image_age_s);
    let velocity_tracking = engine.config().roughness_source == RoughnessSource::VelocityTracking;
    let mut r = Replayer {
        profile,
        driver: EngineFeed::new(engine, describer.as_ref(), max_image_age_s)
            .with_vision_latency(profile.replay.vision_latency_s)
            .map_err(|e| anyhow::anyhow!("replay.vision_latency_s: {e}"))?,
        overlay_points: vec![],
        clock_ns: None,
        next_update_ns: None,
        next_snapshot_ns: None,
        output: MapOutput::create(&out.join("maps.mcap"), publisher)?,
        out_dir: out.to_path_buf(),
        report: ReplayReport::default(),
        used: BTreeMap::new(),
        snapshots: 0,
        keep_frames: keep,
        kept: vec![],
        next_kept_ns: None,
        viewer,
        view_points: vec![],
    };
    let live_input = matches!(input, Input::Live { .. });
    let (span, mut source) = match input {
        Input::Recording(bag) => (
            salon_io::recording::time_span(bag),
            RecordingSource::open(bag, profile, describer.is_some(), velocity_tracking)?,
        ),
        Input::Live { messages, .. } => {
            (None, RecordingSource::from_messages(messages, profile, describer.is_some(), velocity_tracking))
        }
    };
    let mut readings = vec![];
    let mut drops_warned = DropWarnings { live: live_input, ..Default::default() };
    while source.poll(&mut readings)? {
        if let Some((topic, outcome)) = source.last.take() {
            r.handle(&topic, outcome, &mut readings);
        }
        drops_warned.note(&source.dropped, &r.report.dropped);
        r.maybe_update(&source)?;
        progress(source.newest_ns, span);
    }
    if let Some(viewer) = r.viewer.as_mut() {
        viewer.finish()?;
    }
    let Replayer { output, mut report, used, driver, kept, .. } = r;
    let engine = driver.engine;
    output.writer.finish()?.commit()?;
    for (reason, n) in std::mem::take(&mut source.dropped) {
        *report.dropped.entry(reason).or_default() += n;
    }
    report.faults.append(&mut source.faults);
    report.silences = std::mem::take(&mut source.silences);
    report.messages_read = source.messages_read;
    report.stopped = source.stopped.take();
    let (seen, first_log, newest) = (&source.seen, source.first_log_ns, source.newest_ns);
    report.messages_used = used.values().sum();
    report.wall_s = t0.elapsed().as_secs_f64();
    report.recording_s = match (first_log, newest) {
        (Some(a), b) if b > a => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    for name in [
        &profile.topics.image,
        &profile.topics.points,
        &profile.topics.imu,
        &profile.topics.odometry,
        &profile.topics.shock,
        &profile.topics.commanded_twist,
    ] {
        if !name.is_empty() && !seen.contains_key(name.as_str()) {
            notes.push(format!("topic `{name}` named in the profile is not in the recording"));
        }
    }
    if report.map_updates == 0 {
        let mut why = notes.clone();
        why.extend(report.dropped.iter().map(|(reason, n)| format!("{n} × {reason}")));
        if let Some(s) = &report.stopped {
            why.push(format!("reading stopped: {s}"));
        }
        bail!(
            "nothing could be done with {}: no map could be made from its {} messages (topics: {}). {}",
            bag.display(),
            report.messages_read,
            seen.keys().cloned().collect::<Vec<_>>().join(", "),
            why.join("; ")
        );
    }
    report.text = summary_text(bag, profile, &report, seen, &used, &notes);
    salon_io::atomic::write(out.join("summary.md"), &report.text).context("cannot write summary.md")?;
    Ok((report, ReplayEnd { engine, describer, frames: kept }))
}

fn summary_text(
    bag: &Path,
    profile: &Profile,
    r: &ReplayReport,
    seen: &BTreeMap<String, (String, usize)>,
    used: &BTreeMap<String, usize>,
    notes: &[String],
) -> String {
    let mut t = format!("# salon replay\n\nRecording `{}`, profile `{}`.\n\n", bag.display(), profile.name);
    let _ = writeln!(
        t,
        "{} messages read over {:.1} s of recording; {} used; {} dropped.\n",
        r.messages_read,
        r.recording_s,
        r.messages_used,
        r.dropped.values().sum::<usize>()
    );
    t += "| topic | type | messages | used |\n|---|---|---:|---:|\n";
    for (topic, (ty, n)) in seen {
        let _ = writeln!(t, "| `{topic}` | {ty} | {n} | {} |", used.get(topic).copied().unwrap_or(0));
    }
    if !r.dropped.is_empty() {
        t += "\nDropped, by reason:\n\n| reason | messages |\n|---|---:|\n";
        for (reason, n) in &r.dropped {
            let _ = writeln!(t, "| {reason} | {n} |");
        }
    }
    if !r.silences.is_empty() {
        let _ = writeln!(
            t,
            "\nSilences (a topic with nothing for more than {} s):\n\n| topic | silences | longest (s) |\n|---|---:|---:|",
            profile.replay.silence_s
        );
        for (topic, (n, longest)) in &r.silences {
            let _ = writeln!(t, "| `{topic}` | {n} | {longest:.2} |");
        }
    }
    if !r.faults.is_empty() {
        t += "\nFaults ridden through, by kind:\n\n| fault | times |\n|---|---:|\n";
        for (what, n) in &r.faults {
            let _ = writeln!(t, "| {what} | {n} |");
        }
    }
    let _ = writeln!(
        t,
        "\nMap updates: {} ({:.2} per recording second, {:.1} per wall-clock second). Buffer: {} rows. Points fused: {}.",
        r.map_updates,
        r.map_updates as f64 / r.recording_s.max(1e-9),
        r.map_updates as f64 / r.wall_s.max(1e-9),
        r.buffer_rows,
        r.points_fused
    );
    if r.frames_skipped > 0 {
        let _ = writeln!(
            t,
            "Camera frames skipped while vision was at work on an earlier one (`replay.vision_latency_s`): {}.",
            r.frames_skipped
        );
    }
    let w = &r.windows;
    let _ = writeln!(
        t,
        "Roughness windows: {} paired with map cells ({} admitted to the buffer); skipped: {} over unknown cells, \
         {} without odometry, {} with gaps in the IMU or shock stream.",
        w.windows_offered,
        w.windows_admitted,
        w.windows_over_unknown_cells,
        w.windows_without_pose,
        w.windows_with_gaps
    );
    let _ = writeln!(
        t,
        "Wall clock: {:.2} s ({:.0} messages/s, {:.1} recording seconds per second).",
        r.wall_s,
        r.messages_read as f64 / r.wall_s.max(1e-9),
        r.recording_s / r.wall_s.max(1e-9)
    );
    if let Some(s) = &r.stopped {
        let _ = writeln!(t, "\nReading stopped early: {s}");
    }
    for n in notes {
        let _ = writeln!(t, "\nNote: {n}");
    }
    t
}
