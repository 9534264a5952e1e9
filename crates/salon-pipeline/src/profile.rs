//! A robot's profile (TOML): which topics and frames carry its sensors, its
//! calibration, its shape, how to see (backbone, codebook), how to replay, and the
//! whole engine configuration under `[salon.*]`. Every key has a documented
//! default (see `salon profile --print` and docs/replay.md); unknown keys are
//! refused with their name and line.

use salon_core::camera::Pinhole;
use salon_core::codebook::KMeansConfig;
use salon_core::transform::Rigid;
use salon_core::SalonConfig;
use salon_io::error::{IoError, Result};
use salon_nav::motion::MotionModel;
use salon_sim::sim::SensorConfig;
use salon_sim::vehicle::VehicleConfig;
use salon_vision::builtin::BuiltinConfig;
use salon_vision::dinov2_config::Dinov2Config;
use salon_vision::spec::BackboneSpec;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// sensor_msgs/Image or sensor_msgs/CompressedImage (JPEG, PNG). Empty: no camera.
    pub image: String,
    /// sensor_msgs/PointCloud2 (lidar, or a depth camera's points). Empty: none.
    pub points: String,
    /// sensor_msgs/Imu.
    pub imu: String,
    /// nav_msgs/Odometry: the robot's pose in the map frame, and its twist.
    pub odometry: String,
    /// Shock travel: std_msgs/Float32, or any message with the field `shock_field`. Empty: none.
    pub shock: String,
    /// The field of the shock message to read (`data` for std_msgs/Float32).
    pub shock_field: String,
    /// geometry_msgs/TwistStamped of the commanded velocity, for legged robots'
    /// velocity-tracking cost (`salon.roughness_source = "velocity_tracking"`).
    pub commanded_twist: String,
    pub tf: String,
    pub tf_static: String,
    /// sensor_msgs/CameraInfo: `salon node` takes the intrinsics from it when the profile has no
    /// `calibration.camera` (a replay takes the profile's). Empty: none.
    pub camera_info: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            image: "/camera/image".into(),
            points: "/lidar/points".into(),
            imu: "/imu/data".into(),
            odometry: "/odom".into(),
            shock: String::new(),
            shock_field: "data".into(),
            commanded_twist: String::new(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            camera_info: String::new(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Frames {
    /// The robot's body frame: the odometry's child frame, where the tyre points are given.
    pub base: String,
    /// The camera's optical frame (z forward, x right, y down). Empty: the image header's.
    pub camera: String,
    /// The point cloud's frame. Empty: the cloud header's.
    pub points: String,
}

impl Default for Frames {
    fn default() -> Self {
        Frames { base: "base_link".into(), camera: String::new(), points: String::new() }
    }
}

/// A fixed transform `parent_from_child`, as URDF and static_transform_publisher
/// write it: translation, then roll, pitch, yaw about fixed x, y, z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extrinsic {
    pub xyz_m: [f64; 3],
    pub rpy_rad: [f64; 3],
}

impl Extrinsic {
    pub fn rigid(&self) -> Rigid {
        let [r, p, y] = self.rpy_rad;
        let (cr, sr, cp, sp, cy, sy) =
            ((0.5 * r).cos(), (0.5 * r).sin(), (0.5 * p).cos(), (0.5 * p).sin(), (0.5 * y).cos(), (0.5 * y).sin());
        // q = q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll)
        let q = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ];
        Rigid::from_quaternion(&q, self.xyz_m)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Calibration {
    /// Needed when `topics.image` is set.
    /// The camera's intrinsics, pixel centres at integers (ROS `CameraInfo`'s convention).
    pub camera: Option<Pinhole>,
    /// `base_from_camera`; absent: looked up in the recording's TF.
    pub camera_extrinsic: Option<Extrinsic>,
    /// `base_from_points`; absent: looked up in the recording's TF.
    pub points_extrinsic: Option<Extrinsic>,
    /// `base_from_imu`, applied to the IMU's vectors; absent: the IMU is aligned with the base
    /// (or found in TF under the IMU message's frame).
    pub imu_extrinsic: Option<Extrinsic>,
    /// Shock travel in metres = `shock_scale` × (raw − `shock_offset`) (Racepak inches: 0.0254).
    pub shock_scale: f64,
    pub shock_offset: f64,
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            camera: None,
            camera_extrinsic: None,
            points_extrinsic: None,
            imu_extrinsic: None,
            shock_scale: 1.0,
            shock_offset: 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Shape {
    /// The body's rectangle in the base frame: [x_min, x_max, y_min, y_max] (m). The
    /// tyre (or foot) contact points are `salon.robot.tyre_points_m`.
    pub footprint_m: [f64; 4],
}

impl Default for Shape {
    fn default() -> Self {
        // The reference ATV: tyres 0.59 m ahead of and 2.41 m behind the base, 0.72 m to the sides.
        Shape { footprint_m: [-2.7, 0.9, -0.9, 0.9] }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisionSettings {
    /// `builtin` (colour and texture), or `dinov2` with the cargo feature and `weights`.
    pub backbone: String,
    pub builtin: BuiltinConfig,
    /// safetensors of a DINOv2 model (backbone `dinov2`).
    pub weights: String,
    /// DINOv2's input size, block, facet and normalisations (backbone `dinov2`).
    pub dinov2: Dinov2Config,
    /// A codebook from `salon codebook fit`. Empty: fitted on the recording's first images.
    pub codebook_file: String,
    /// k-means settings when the codebook is fitted here (`k` is the descriptor length).
    pub kmeans: KMeansConfig,
    /// Images used to fit the codebook, one every `codebook_every_s` of recording time.
    pub codebook_images: usize,
    pub codebook_every_s: f64,
    /// Feature pixels sampled per image for k-means.
    pub codebook_samples_per_image: usize,
    /// The OOD normaliser (`salon.ood.residual_max`) is set to this quantile of the
    /// smallest descriptor entry over the fitting images, when the codebook is fitted here.
    pub ood_quantile: f64,
}

impl VisionSettings {
    /// The backbone these settings name.
    pub fn backbone_spec(&self) -> Result<BackboneSpec> {
        let weights = std::path::Path::new(&self.weights);
        BackboneSpec::from_name(&self.backbone, &self.builtin, &self.dinov2, Some(weights))
            .map_err(|e| invalid("vision.backbone", e.to_string()))
    }
}

impl Default for VisionSettings {
    fn default() -> Self {
        VisionSettings {
            backbone: "builtin".into(),
            builtin: BuiltinConfig::default(),
            weights: String::new(),
            dinov2: Dinov2Config::default(),
            codebook_file: String::new(),
            kmeans: KMeansConfig::default(),
            codebook_images: 12,
            codebook_every_s: 2.0,
            codebook_samples_per_image: 3000,
            ood_quantile: 0.995,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplaySettings {
    /// Maps are computed and written every this many seconds of recording time.
    pub map_period_s: f64,
    /// PNG snapshots of the costmap and speedmap every this many seconds (0: none).
    pub snapshot_every_s: f64,
    /// The map layers drawn at each snapshot, by name (`snapshots/<layer>_NNNN.png`): any of
    /// cost, speed, ood, obstacle, known, top_z, bottom_z, scan_relief. Default: cost and speed.
    pub snapshot_layers: Vec<String>,
    /// Messages are merged in log-time order within this window; later arrivals are dropped.
    pub reorder_window_s: f64,
    /// A point cloud is described with the latest image if that is at most this old (plus
    /// `vision_latency_s`).
    pub max_image_age_s: f64,
    /// Seconds (of recording time) from a camera frame until its features are usable: the
    /// backbone's time per frame on the robot (`salon bench dinov2`). Frames that arrive
    /// meanwhile are skipped, and clouds are described with the newest finished frame, moved
    /// by the odometry between the two times. 0: each frame at once (the built-in backbone).
    pub vision_latency_s: f64,
    /// Describe every n-th point cloud (the rest only move time on).
    pub describe_every_clouds: usize,
    /// The speed the written costmap is conditioned on (m/s). Absent: the robot's current speed.
    pub cost_speed_mps: Option<f64>,
    /// Cost written as 100 in the OccupancyGrid.
    pub occupancy_full_cost: f64,
    /// Dynamic transforms kept, and how far outside their span a lookup may reach (s).
    pub tf_history_s: f64,
    pub tf_tolerance_s: f64,
    /// The map frame written in the output (default: the odometry's frame).
    pub map_frame: String,
    /// A stamp this far (s) from the replay's clock, either way, is a clock jump: the engine's
    /// time series restart from it (what it learned is kept), and the jump is counted.
    pub clock_jump_s: f64,
    /// A topic of the profile that sends nothing for longer than this (s) is counted as silent
    /// in the summary.
    pub silence_s: f64,
}

impl Default for ReplaySettings {
    fn default() -> Self {
        ReplaySettings {
            map_period_s: 1.0,
            snapshot_every_s: 10.0,
            snapshot_layers: vec!["cost".into(), "speed".into()],
            reorder_window_s: 0.5,
            max_image_age_s: 0.15,
            vision_latency_s: 0.0,
            describe_every_clouds: 1,
            cost_speed_mps: None,
            occupancy_full_cost: 1.0,
            tf_history_s: 30.0,
            tf_tolerance_s: 0.1,
            map_frame: String::new(),
            clock_jump_s: 10.0,
            silence_s: 0.5,
        }
    }
}

/// The simulator's model of a robot: what `salon sim`, `salon demo`, `salon drive` and the
/// benchmarks drive. Real robots leave it out.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimRobot {
    pub vehicle: VehicleConfig,
    /// Where the camera and the range sensor sit, and their rates and noise.
    pub sensors: SensorConfig,
    /// The classes a user clicks as lethal before driving, each once, on a frame of a prior run
    /// (another world seed): what the paper clicks for this robot (trees for the ATV, cars for the
    /// wheelchair, trees and walls for the quadruped).
    #[serde(default = "default_click_classes")]
    pub click_classes: Vec<String>,
}

fn default_click_classes() -> Vec<String> {
    vec!["tree".into()]
}

/// The bounds on what `salon node` holds. A thread takes each sample off DDS as it comes into
/// a queue per topic, where it waits for the pipeline; a queue over either bound loses its
/// oldest message (counted in the summary, with a warning naming the topic). RustDDS itself
/// keeps each topic's newest `dds_depth` samples (`dds_depth_large` for images and point
/// clouds) after they are taken, until its next clean-up (every 4 s), so those depths and the
/// topic's rate bound its memory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeLimits {
    /// The most megabytes (MiB) of messages waiting per topic.
    pub queue_mb: usize,
    /// The most messages waiting per topic.
    pub queue_messages: usize,
    /// RustDDS's reader history per topic, in samples, for small messages.
    pub dds_depth: i32,
    /// The same for `sensor_msgs/Image`, `CompressedImage` and `PointCloud2`.
    pub dds_depth_large: i32,
    /// The receive buffer (MiB) the node asks the kernel for on each of its DDS sockets. A
    /// 1280 × 720 frame is 2.8 MB; Linux grants at most `net.core.rmem_max` (the node warns,
    /// naming it, when it gets less). 0: the kernel's default.
    pub receive_buffer_mb: usize,
    /// glibc only: allocations of at least this many KiB get their own pages, given back when
    /// freed. glibc's default threshold climbs to 32 MiB as large blocks are freed, after which
    /// every frame and cloud comes out of its heaps, which grow and do not shrink (measured:
    /// 630 MB resident instead of about 300 at 1280 × 720). 0: glibc's default.
    pub malloc_mmap_threshold_kb: usize,
    /// glibc only: at most this many allocator arenas (it makes up to 8 per core, one per
    /// thread that allocates, and each keeps its own free memory). 0: glibc's default.
    pub malloc_arenas: usize,
}

impl Default for NodeLimits {
    fn default() -> Self {
        NodeLimits {
            queue_mb: 64,
            queue_messages: 2000,
            dds_depth: 64,
            dds_depth_large: 4,
            receive_buffer_mb: 16,
            malloc_mmap_threshold_kb: 128,
            malloc_arenas: 2,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Profile {
    pub name: String,
    pub topics: Topics,
    pub frames: Frames,
    pub calibration: Calibration,
    pub robot: Shape,
    pub vision: VisionSettings,
    pub replay: ReplaySettings,
    /// What `salon node` holds of each topic, and its sockets.
    pub node: NodeLimits,
    pub salon: SalonConfig,
    /// The planner's motion model (MPPI in the closed loop); absent: the robot is not driven here.
    pub planner: Option<MotionModel>,
    /// The simulator's vehicle and sensor mounts; absent: a real robot.
    pub sim: Option<SimRobot>,
}

fn invalid(field: &str, reason: impl Into<String>) -> IoError {
    IoError::Invalid { field: field.to_string(), reason: reason.into() }
}

impl Profile {
    /// Parses and checks a profile; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Profile> {
        let profile: Profile =
            toml::from_str(text).map_err(|e| IoError::Format { path: origin.to_string(), reason: e.to_string() })?;
        profile.validate().map_err(|e| IoError::Format { path: origin.to_string(), reason: e.to_string() })?;
        Ok(profile)
    }

    pub fn load(path: &std::path::Path) -> Result<Profile> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| IoError::File { path: path.display().to_string(), source })?;
        Profile::parse(&text, &path.display().to_string())
    }

    pub fn validate(&self) -> Result<()> {
        self.salon.validate()?;
        if !self.topics.image.is_empty() {
            // Without intrinsics here, `salon node` takes them from `topics.camera_info`; a replay
            // refuses to start without them.
            match self.calibration.camera {
                None if self.topics.camera_info.is_empty() => {
                    return Err(invalid(
                        "calibration.camera",
                        "the image topic is set, so the camera intrinsics are needed (or topics.camera_info, for salon node)",
                    ))
                }
                Some(k)
                    if k.width == 0
                        || k.height == 0
                        || !(k.fx > 0.0 && k.fy > 0.0)
                        || !k.cx.is_finite()
                        || !k.cy.is_finite() =>
                {
                    return Err(invalid("calibration.camera", "needs a positive size and focal lengths"));
                }
                _ => {}
            }
        }
        if self.topics.odometry.is_empty() {
            return Err(invalid("topics.odometry", "the engine needs the robot's pose"));
        }
        if self.topics.imu.is_empty() && self.salon.roughness_source == salon_core::config::RoughnessSource::Imu {
            return Err(invalid("topics.imu", "roughness comes from the IMU, so the IMU topic is needed"));
        }
        if self.topics.commanded_twist.is_empty()
            && self.salon.roughness_source == salon_core::config::RoughnessSource::VelocityTracking
        {
            return Err(invalid("topics.commanded_twist", "the velocity-tracking cost needs the commanded twist"));
        }
        if !BackboneSpec::NAMES.contains(&self.vision.backbone.as_str()) {
            return Err(invalid(
                "vision.backbone",
                format!("`{}` is not one of {}", self.vision.backbone, BackboneSpec::NAMES.join(", ")),
            ));
        }
        self.vision.dinov2.validate().map_err(|e| invalid("vision.dinov2", e.to_string()))?;
        if self.vision.codebook_file.is_empty() && self.vision.codebook_images == 0 {
            return Err(invalid("vision.codebook_images", "need at least one image to fit a codebook"));
        }
        if !(self.vision.ood_quantile > 0.0 && self.vision.ood_quantile <= 1.0) {
            return Err(invalid("vision.ood_quantile", "must lie in (0, 1]"));
        }
        let n = &self.node;
        if n.queue_mb == 0 || n.queue_messages == 0 || n.dds_depth < 1 || n.dds_depth_large < 1 {
            return Err(invalid("node", "queue_mb, queue_messages, dds_depth and dds_depth_large must be at least 1"));
        }
        if n.receive_buffer_mb > 1024 {
            return Err(invalid("node.receive_buffer_mb", "at most 1024"));
        }
        if n.malloc_mmap_threshold_kb > 32 << 10 || n.malloc_arenas > 1024 {
            return Err(invalid(
                "node",
                "malloc_mmap_threshold_kb is at most 32768 (glibc's limit), malloc_arenas 1024",
            ));
        }
        let r = &self.replay;
        for (name, v) in [
            ("replay.map_period_s", r.map_period_s),
            ("replay.max_image_age_s", r.max_image_age_s),
            ("replay.occupancy_full_cost", r.occupancy_full_cost),
            ("replay.tf_history_s", r.tf_history_s),
            ("replay.clock_jump_s", r.clock_jump_s),
            ("replay.silence_s", r.silence_s),
            ("vision.codebook_every_s", self.vision.codebook_every_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(invalid(name, "must be a positive number"));
            }
        }
        if let Some(unknown) = r.snapshot_layers.iter().find(|n| !salon_core::maps::layer::ALL.contains(&n.as_str())) {
            let known = salon_core::maps::layer::ALL.join(", ");
            return Err(invalid("replay.snapshot_layers", format!("no map layer `{unknown}` (the layers: {known})")));
        }
        for (name, v) in [
            ("replay.snapshot_every_s", r.snapshot_every_s),
            ("replay.reorder_window_s", r.reorder_window_s),
            ("replay.tf_tolerance_s", r.tf_tolerance_s),
            ("replay.vision_latency_s", r.vision_latency_s),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(invalid(name, "must be zero or positive"));
            }
        }
        // The window and the TF history hold messages in memory: bounded so that a profile
        // cannot make a long replay grow without limit.
        for (name, v, limit) in
            [("replay.reorder_window_s", r.reorder_window_s, 60.0), ("replay.tf_history_s", r.tf_history_s, 3600.0)]
        {
            if v > limit {
                return Err(invalid(name, format!("{v} s is more than the limit of {limit} s (held in memory)")));
            }
        }
        let [x0, x1, y0, y1] = self.robot.footprint_m;
        if !(x0 < x1 && y0 < y1) {
            return Err(invalid("robot.footprint_m", "needs x_min < x_max and y_min < y_max"));
        }
        if r.describe_every_clouds == 0 {
            return Err(invalid("replay.describe_every_clouds", "must be at least 1"));
        }
        if let Some(planner) = &self.planner {
            planner.validate().map_err(|e| invalid("planner", e.to_string()))?;
        }
        if let Some(sim) = &self.sim {
            sim.vehicle.validate().map_err(|e| invalid("sim", e.to_string()))?;
            sim.sensors.validate().map_err(|e| invalid("sim", e.to_string()))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_refused_with_their_name_and_line() {
        let err = Profile::parse("name = \"x\"\n[topics]\nimu = \"/imu\"\nimmu = \"/i\"\n", "p.toml").unwrap_err();
        let text = err.to_string();
        assert!(text.contains("immu") && text.contains("line 4") && text.contains("p.toml"), "{text}");
        let err = Profile::parse("[salon.roughness]\nwindow = 1\n", "p.toml").unwrap_err().to_string();
        assert!(err.contains("window") && err.contains("line 2"), "{err}");
    }

    #[test]
    fn dinov2_settings_are_read_and_bad_ones_refused_by_name() {
        let atv = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles/atv.toml")).unwrap();
        let with = |from: &str, to: &str| {
            assert!(atv.contains(from), "profiles/atv.toml has no `{from}`");
            Profile::parse(&atv.replace(from, to), "atv.toml")
        };
        let p = with("input_width = 686", "input_width = 322\nblock = 10\nnum_heads = 2").unwrap();
        assert_eq!(
            (p.vision.dinov2.input_width, p.vision.dinov2.block, p.vision.dinov2.num_heads),
            (322, Some(10), Some(2))
        );
        let err = with("input_width = 686", "input_width = 320").unwrap_err().to_string();
        assert!(err.contains("vision.dinov2") && err.contains("multiples of 14"), "{err}");
        let err = with("attention_query_block = 64", "attention_query_block = 0").unwrap_err().to_string();
        assert!(err.contains("attention_query_block"), "{err}");
        let err = with("facet = \"output\"", "facet = \"keys\"").unwrap_err().to_string();
        assert!(err.contains("keys"), "{err}");
    }

    #[test]
    fn snapshot_layers_are_map_layers() {
        let atv = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles/atv.toml")).unwrap();
        let from = "snapshot_layers = [\"cost\", \"speed\"]";
        assert!(atv.contains(from), "profiles/atv.toml has no `{from}`");
        let p = Profile::parse(&atv.replace(from, "snapshot_layers = [\"top_z\", \"obstacle\"]"), "atv.toml").unwrap();
        assert_eq!(p.replay.snapshot_layers, ["top_z", "obstacle"]);
        let err = Profile::parse(&atv.replace(from, "snapshot_layers = [\"relief\"]"), "atv.toml").unwrap_err();
        let err = err.to_string();
        assert!(err.contains("replay.snapshot_layers") && err.contains("`relief`") && err.contains("top_z"), "{err}");
    }

    #[test]
    fn the_node_section_is_read_and_checked() {
        let atv = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles/atv.toml")).unwrap();
        assert_eq!(Profile::parse(&atv, "atv.toml").unwrap().node, NodeLimits::default());
        // A profile without [node] takes the defaults.
        let (start, end) = (atv.find("[node]").unwrap(), atv.find("[salon]").unwrap());
        let without = format!("{}{}", &atv[..start], &atv[end..]);
        assert_eq!(Profile::parse(&without, "atv.toml").unwrap().node, NodeLimits::default());
        let with = |keys: &str| Profile::parse(&format!("{without}\n[node]\n{keys}\n"), "atv.toml");
        let p = with("queue_mb = 8\ndds_depth_large = 2").unwrap();
        assert_eq!((p.node.queue_mb, p.node.dds_depth_large, p.node.dds_depth), (8, 2, 64));
        for bad in ["queue_mb = 0", "dds_depth = 0", "receive_buffer_mb = 2048", "malloc_mmap_threshold_kb = 65536"] {
            let err = with(bad).unwrap_err().to_string();
            assert!(err.contains("node"), "{bad}: {err}");
        }
        let err = with("queue_bytes = 1").unwrap_err().to_string();
        assert!(err.contains("queue_bytes"), "an unknown key is named: {err}");
    }

    #[test]
    fn an_image_topic_needs_intrinsics() {
        let err = Profile::parse("", "p.toml").unwrap_err().to_string();
        assert!(err.contains("calibration.camera"), "{err}");
        // Or a CameraInfo topic to take them from, live.
        let p = Profile::parse("[topics]\ncamera_info = \"/camera/camera_info\"\n", "p.toml").unwrap();
        assert!(p.calibration.camera.is_none());
    }

    #[test]
    fn rpy_follows_the_fixed_axis_convention() {
        // Yaw 90° then the point (1, 0, 0) points along +y; roll 90° takes +y to +z.
        let e = Extrinsic { xyz_m: [0.0; 3], rpy_rad: [std::f64::consts::FRAC_PI_2, 0.0, std::f64::consts::FRAC_PI_2] };
        let r = e.rigid();
        // R = Rz(90°) Rx(90°): x → (Rx) x → (Rz) y.  y → z → z.  z → −y → x.
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(p, q)| (p - q).abs() < 1e-12);
        assert!(close(r.apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
        assert!(close(r.apply([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]));
        assert!(close(r.apply([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
    }
}
