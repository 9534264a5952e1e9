//! The simulator's sensor streams as a ROS 2 MCAP recording with the standard
//! message types, so that `salon sim` → `salon replay` runs the same path as a
//! real robot's recording.
//!
//! | topic | type | frame |
//! |---|---|---|
//! | `/camera/image` | sensor_msgs/Image (rgb8), 10 Hz | `camera_optical` |
//! | `/lidar/points` | sensor_msgs/PointCloud2 (float32 x, y, z), 10 Hz | `range_sensor` |
//! | `/imu/data` | sensor_msgs/Imu, 100 Hz | `base_link` |
//! | `/shock` | racepak/RpShockSensors (m; the rear-left wheel, copied to all four), 50 Hz | `base_link` |
//! | `/odom` | nav_msgs/Odometry, 50 Hz | `odom` → `base_link` |
//! | `/cmd_vel` | geometry_msgs/TwistStamped (the actuators' targets), 50 Hz | `base_link` |
//! | `/tf` | tf2_msgs/TFMessage: `odom` → `base_link` with each odometry | |
//! | `/tf_static` | tf2_msgs/TFMessage: `base_link` → `camera_optical`, `range_sensor` | |

use anyhow::{Context, Result};
use salon_io::mcap::WriteOptions;
use salon_io::messages::{self as msg, StampedTransform};
use salon_io::schemas::TypedWriter;
use salon_io::Value;
use salon_sim::frame::Frame;
use std::io::BufWriter;
use std::path::Path;

pub const BASE_FRAME: &str = "base_link";
pub const CAMERA_FRAME: &str = "camera_optical";
pub const RANGE_FRAME: &str = "range_sensor";
pub const ODOM_FRAME: &str = "odom";

const TOPICS: [(&str, &str); 8] = [
    ("/camera/image", "sensor_msgs/Image"),
    ("/lidar/points", "sensor_msgs/PointCloud2"),
    ("/imu/data", "sensor_msgs/Imu"),
    ("/shock", "racepak/RpShockSensors"),
    ("/odom", "nav_msgs/Odometry"),
    ("/cmd_vel", "geometry_msgs/TwistStamped"),
    ("/tf", "tf2_msgs/TFMessage"),
    ("/tf_static", "tf2_msgs/TFMessage"),
];

#[derive(Clone, Copy)]
pub enum Topic {
    Image = 0,
    Points,
    Imu,
    Shock,
    Odometry,
    Command,
    Tf,
    TfStatic,
}

pub struct SimRecorder {
    /// Topics indexed by [`Topic`].
    writer: TypedWriter<BufWriter<std::fs::File>>,
}

fn transform(stamp_ns: i64, parent: &str, child: &str, f: &Frame) -> StampedTransform {
    StampedTransform {
        stamp_ns,
        parent: parent.into(),
        child: child.into(),
        translation: f.t,
        rotation: f.quaternion(),
    }
}

impl SimRecorder {
    /// Creates the file and writes the static transforms of the sensor mounts.
    pub fn create(path: &Path, robot_from_camera: &Frame, robot_from_range: &Frame) -> Result<SimRecorder> {
        let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        // LZ4: camera frames dominate the file, and zstd in pure Rust would slow the simulator several-fold.
        let options = WriteOptions { compression: salon_io::Compression::Lz4, ..WriteOptions::default() };
        let mut r = SimRecorder { writer: TypedWriter::new(BufWriter::new(file), options, &TOPICS)? };
        let statics = [
            transform(0, BASE_FRAME, CAMERA_FRAME, robot_from_camera),
            transform(0, BASE_FRAME, RANGE_FRAME, robot_from_range),
        ];
        r.write(Topic::TfStatic, 0, &msg::tf_value(&statics))?;
        Ok(r)
    }

    pub fn write(&mut self, topic: Topic, stamp_ns: i64, value: &Value) -> Result<()> {
        Ok(self.writer.write(topic as usize, stamp_ns, value)?)
    }

    /// Odometry, its TF, and the commanded twist at the same time.
    pub fn odometry(&mut self, o: &salon_core::Odometry, commanded: &[f64; 6]) -> Result<()> {
        self.write(Topic::Odometry, o.stamp_ns, &msg::odometry_value(o, ODOM_FRAME, BASE_FRAME))?;
        let world_from_robot = StampedTransform {
            stamp_ns: o.stamp_ns,
            parent: ODOM_FRAME.into(),
            child: BASE_FRAME.into(),
            translation: o.position_m,
            rotation: o.orientation,
        };
        self.write(Topic::Tf, o.stamp_ns, &msg::tf_value(&[world_from_robot]))?;
        self.write(Topic::Command, o.stamp_ns, &msg::twist_stamped_value(o.stamp_ns, BASE_FRAME, commanded))
    }

    pub fn finish(self) -> Result<()> {
        self.writer.finish()?;
        Ok(())
    }
}
