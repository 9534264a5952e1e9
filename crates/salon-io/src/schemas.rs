//! The ROS 2 message definitions we write, as `ros2msg` schema texts: the root
//! definition, then every type it uses after a `MSG:` line, as rosbag2 writes them.
//! The same text is parsed back to encode each message, so schema and bytes agree.

use crate::error::{IoError, Result};
use crate::msgdef::Registry;
use crate::value::Value;
use crate::wire::{encode, Wire};

const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    ("std_msgs/Float32", "float32 data\n"),
    ("std_msgs/MultiArrayDimension", "string label\nuint32 size\nuint32 stride\n"),
    ("std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n"),
    ("std_msgs/Float32MultiArray", "std_msgs/MultiArrayLayout layout\nfloat32[] data\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
    ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
    ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
    ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
    ("geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
    ("geometry_msgs/TwistStamped", "std_msgs/Header header\ngeometry_msgs/Twist twist\n"),
    ("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    ),
    ("tf2_msgs/TFMessage", "geometry_msgs/TransformStamped[] transforms\n"),
    (
        "sensor_msgs/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ),
    ("sensor_msgs/CompressedImage", "std_msgs/Header header\nstring format\nuint8[] data\n"),
    (
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    (
        "sensor_msgs/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\n\
         float64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    ),
    (
        "sensor_msgs/PointField",
        "uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\nuint8 UINT32=6\nuint8 FLOAT32=7\n\
         uint8 FLOAT64=8\nstring name\nuint32 offset\nuint8 datatype\nuint32 count\n",
    ),
    (
        "sensor_msgs/PointCloud2",
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\n\
         uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n",
    ),
    (
        "sensor_msgs/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n\
         geometry_msgs/TwistWithCovariance twist\n",
    ),
    (
        "nav_msgs/MapMetaData",
        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
    ),
    ("nav_msgs/OccupancyGrid", "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n"),
    ("grid_map_msgs/GridMapInfo", "float64 resolution\nfloat64 length_x\nfloat64 length_y\ngeometry_msgs/Pose pose\n"),
    (
        "grid_map_msgs/GridMap",
        "std_msgs/Header header\ngrid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\n\
         std_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n",
    ),
    (
        "sensor_msgs/NavSatStatus",
        "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\nint8 STATUS_GBAS_FIX=2\nint8 status\n\
         uint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\nuint16 SERVICE_COMPASS=4\nuint16 SERVICE_GALILEO=8\nuint16 service\n",
    ),
    (
        "sensor_msgs/NavSatFix",
        "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\n\
         float64[9] position_covariance\nuint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n\
         uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\nuint8 position_covariance_type\n",
    ),
    // The TartanDrive ATV's Racepak shock sensors (inches of travel); ROS 1 calls the type
    // `racepak/rp_shock_sensors`, ROS 2 needs a CamelCase name.
    (
        "racepak/RpShockSensors",
        "std_msgs/Header header\nfloat32 front_left\nfloat32 front_right\nfloat32 rear_left\nfloat32 rear_right\n",
    ),
];

/// The entry of a type we know how to write.
fn definition(name: &str) -> Result<(&'static str, &'static str)> {
    DEFINITIONS.iter().find(|(n, _)| *n == name).copied().ok_or_else(|| IoError::Invalid {
        field: "message type".into(),
        reason: format!("`{name}` is not one of the types salon writes"),
    })
}

/// The types a definition uses, in order of first use.
fn uses(def: &str) -> impl Iterator<Item = &str> {
    def.lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|t| t.contains('/'))
        .map(|t| t.split('[').next().unwrap_or(t))
}

/// One message type we write: its ROS 2 name, schema text, and an encoder.
pub struct MessageType {
    /// As MCAP names schemas: `sensor_msgs/msg/Image`.
    pub name: String,
    pub schema: String,
    registry: Registry,
    root: &'static str,
}

impl MessageType {
    /// `root` as `package/Type`, one of the definitions above (anything else is an error).
    pub fn new(root: &str) -> Result<MessageType> {
        let (root, root_definition) = definition(root)?;
        let mut order = vec![(root, root_definition)];
        let mut i = 0;
        while i < order.len() {
            for t in uses(order[i].1) {
                let entry = definition(t)?;
                if !order.contains(&entry) {
                    order.push(entry);
                }
            }
            i += 1;
        }
        let mut schema = root_definition.to_string();
        for (t, d) in &order[1..] {
            schema += &format!("{}\nMSG: {t}\n{d}", "=".repeat(80));
        }
        let registry = Registry::parse(root, &schema)?;
        let (package, ty) = root.split_once('/').unwrap_or(("", root));
        Ok(MessageType { name: format!("{package}/msg/{ty}"), schema, registry, root })
    }

    pub fn encode(&self, value: &Value) -> Result<Vec<u8>> {
        encode(value, self.root, &self.registry, Wire::Cdr)
    }

    /// The registry, to decode what was written (tests, tools).
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    pub fn root(&self) -> &'static str {
        self.root
    }
}

/// ROS 1 names whose ROS 2 type is spelled otherwise (ROS 2 wants CamelCase type names).
const ROS1_RENAMED: &[(&str, &str)] = &[("racepak/rp_shock_sensors", "racepak/RpShockSensors")];

/// ROS 1 messages as ROS 2 CDR, for `salon replay --publish` of a ROS 1 bag: a message is decoded
/// with the bag's own definition and encoded with salon's ROS 2 definition of the same type (the
/// sensor, odometry, TF and map types above). ROS 1's `Header.seq` has no ROS 2 field and is
/// left out; times and durations keep their values. A type without a ROS 2 definition here, or
/// one whose fields are named otherwise in ROS 2 (ROS 1's `CameraInfo.K` is ROS 2's `k`), is an
/// error naming it.
#[derive(Default)]
pub struct Ros1ToCdr {
    types: std::collections::BTreeMap<String, std::result::Result<MessageType, String>>,
}

impl Ros1ToCdr {
    /// The message's ROS 2 type (`package/msg/Type`) and its CDR bytes (with the 4-byte header).
    pub fn convert(&mut self, m: &crate::RawMessage) -> Result<(String, Vec<u8>)> {
        let ros1 = crate::msgdef::normalise(&m.channel.type_name);
        let ros2 = ROS1_RENAMED.iter().find(|(a, _)| *a == ros1).map_or(ros1.as_str(), |(_, b)| b).to_string();
        let message_type = self
            .types
            .entry(ros1.clone())
            .or_insert_with(|| MessageType::new(&ros2).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| IoError::Invalid {
                field: "message type".into(),
                reason: format!("`{ros1}` has no ROS 2 definition in salon to publish it with ({e})"),
            })?;
        let value = m.channel.decode(&m.data)?;
        Ok((message_type.name.clone(), message_type.encode(&value)?))
    }
}

/// An MCAP writer with a fixed list of typed topics: messages are values, encoded with their
/// topic's schema and written by the topic's index in the list.
pub struct TypedWriter<W: std::io::Write> {
    writer: crate::mcap::McapWriter<W>,
    channels: Vec<(u16, MessageType)>,
}

impl<W: std::io::Write> TypedWriter<W> {
    /// `topics`: (topic, `package/Type`) pairs, one channel each.
    pub fn new(out: W, options: crate::mcap::WriteOptions, topics: &[(&str, &str)]) -> Result<TypedWriter<W>> {
        let mut writer = crate::mcap::McapWriter::new(out, options)?;
        let mut channels = Vec::with_capacity(topics.len());
        for (topic, root) in topics {
            let t = MessageType::new(root)?;
            channels.push((writer.add_channel(topic, &t.name, &t.schema)?, t));
        }
        Ok(TypedWriter { writer, channels })
    }

    /// Writes `value` on topic number `topic` (its index in the list) at `stamp_ns` (negative: 0).
    pub fn write(&mut self, topic: usize, stamp_ns: i64, value: &Value) -> Result<()> {
        self.write_returning(topic, stamp_ns, value).map(|_| ())
    }

    /// [`TypedWriter::write`], handing back the CDR bytes written, for whoever sends the same
    /// message elsewhere (a live node publishes it): each message is encoded once.
    pub fn write_returning(&mut self, topic: usize, stamp_ns: i64, value: &Value) -> Result<Vec<u8>> {
        let (channel, message_type) = self.channels.get(topic).ok_or_else(|| IoError::Invalid {
            field: "topic".into(),
            reason: format!("{topic} is not one of the {} topics", self.channels.len()),
        })?;
        let bytes = message_type.encode(value)?;
        self.writer.write(*channel, stamp_ns.max(0) as u64, &bytes)?;
        Ok(bytes)
    }

    pub fn finish(self) -> Result<W> {
        self.writer.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_names_each_dependency_once_after_its_root() {
        let t = MessageType::new("grid_map_msgs/GridMap").unwrap();
        assert_eq!(t.name, "grid_map_msgs/msg/GridMap");
        for dep in ["std_msgs/Header", "builtin_interfaces/Time", "std_msgs/MultiArrayDimension", "geometry_msgs/Pose"]
        {
            assert_eq!(t.schema.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep}");
        }
        assert!(t.schema.starts_with("std_msgs/Header header\n"));
        for (name, _) in DEFINITIONS {
            MessageType::new(name).unwrap();
        }
    }
}
