//! Decoded values to the types the pipeline uses, and the messages we write.
//! Fields are read by name, so ROS 1 and ROS 2 versions of a type both work.

use crate::error::{message_error, IoError, Result};
use crate::value::{time_value, Value};
use salon_core::image::RgbImage;
use salon_core::pose::Quaternion;
use salon_core::{ImuSample, Odometry};

/// `header.stamp` in nanoseconds.
pub fn header_stamp_ns(v: &Value) -> Result<i64> {
    v.stamp_ns_at("header.stamp")
}

pub fn header_frame(v: &Value) -> Result<&str> {
    v.str_at("header.frame_id")
}

fn quaternion_at(v: &Value, path: &str) -> Result<Quaternion> {
    let q = v.at(path)?;
    Ok([q.f64_at("w")?, q.f64_at("x")?, q.f64_at("y")?, q.f64_at("z")?])
}

/// sensor_msgs/Imu.
pub fn imu(v: &Value) -> Result<ImuSample> {
    Ok(ImuSample {
        stamp_ns: header_stamp_ns(v)?,
        accel_mps2: v.xyz_at("linear_acceleration")?,
        gyro_rps: v.xyz_at("angular_velocity")?,
    })
}

/// nav_msgs/Odometry, with its frame and child frame.
pub fn odometry(v: &Value) -> Result<(Odometry, String, String)> {
    let odom = Odometry {
        stamp_ns: header_stamp_ns(v)?,
        position_m: v.xyz_at("pose.pose.position")?,
        orientation: quaternion_at(v, "pose.pose.orientation")?,
        linear_velocity_mps: v.xyz_at("twist.twist.linear")?,
        angular_velocity_rps: v.xyz_at("twist.twist.angular")?,
    };
    Ok((odom, header_frame(v)?.to_string(), v.str_at("child_frame_id")?.to_string()))
}

/// geometry_msgs/TwistStamped as `(stamp, [vx, vy, vz, wx, wy, wz])`.
pub fn twist_stamped(v: &Value) -> Result<(i64, [f64; 6])> {
    let l = v.xyz_at("twist.linear")?;
    let a = v.xyz_at("twist.angular")?;
    Ok((header_stamp_ns(v)?, [l[0], l[1], l[2], a[0], a[1], a[2]]))
}

/// std_msgs/Float32 (or Float64).
pub fn float_data(v: &Value) -> Result<f64> {
    v.f64_at("data")
}

/// One transform: `parent_from_child` at `stamp_ns`.
#[derive(Debug, Clone, PartialEq)]
pub struct StampedTransform {
    pub stamp_ns: i64,
    pub parent: String,
    pub child: String,
    pub translation: [f64; 3],
    pub rotation: Quaternion,
}

/// tf2_msgs/TFMessage.
pub fn transforms(v: &Value) -> Result<Vec<StampedTransform>> {
    v.list_at("transforms")?
        .iter()
        .map(|t| {
            Ok(StampedTransform {
                stamp_ns: header_stamp_ns(t)?,
                parent: trim_slash(header_frame(t)?),
                child: trim_slash(t.str_at("child_frame_id")?),
                translation: t.xyz_at("transform.translation")?,
                rotation: quaternion_at(t, "transform.rotation")?,
            })
        })
        .collect()
}

/// tf2 frame ids carry no leading slash; ROS 1 bags often do.
pub fn trim_slash(frame: &str) -> String {
    frame.trim_start_matches('/').to_string()
}

/// sensor_msgs/Image in rgb8, bgr8, rgba8, bgra8 or mono8, to RGB.
pub fn image(v: &Value) -> Result<RgbImage> {
    let what = "sensor_msgs/Image";
    let width = size_at(v, "width", what)?;
    let height = size_at(v, "height", what)?;
    let step = size_at(v, "step", what)?;
    let encoding = v.str_at("encoding")?;
    let data = v.bytes_at("data")?;
    let (channels, order): (usize, [usize; 3]) = match encoding {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" | "8UC1" => (1, [0, 0, 0]),
        other => {
            return Err(message_error(
                "sensor_msgs/Image",
                format!("encoding `{other}` is not supported (rgb8, bgr8, rgba8, bgra8, mono8)"),
            ))
        }
    };
    if width == 0 || height == 0 || step < width * channels || data.len() < step * (height - 1) + width * channels {
        return Err(message_error(
            "sensor_msgs/Image",
            format!("{width} × {height} {encoding} with step {step} does not fit {} bytes", data.len()),
        ));
    }
    let mut rgb = Vec::with_capacity(width * height * 3);
    for row in data.chunks(step).take(height) {
        for px in row[..width * channels].chunks_exact(channels) {
            rgb.extend(order.iter().map(|&c| px[c]));
        }
    }
    RgbImage::new(width, height, rgb).map_err(|e| message_error("sensor_msgs/Image", e.to_string()))
}

/// sensor_msgs/CompressedImage holding a JPEG or a PNG.
pub fn compressed_image(v: &Value) -> Result<RgbImage> {
    let data = v.bytes_at("data")?;
    let format = v.str_at("format")?.to_ascii_lowercase();
    let what = "sensor_msgs/CompressedImage";
    if data.starts_with(b"\x89PNG") {
        return crate::image::decode_png(data, what).map_err(|e| message_error(what, e.to_string()));
    }
    if data.starts_with(&[0xFF, 0xD8]) {
        return crate::image::decode_jpeg(data, what);
    }
    Err(message_error(what, format!("format `{format}` is neither JPEG nor PNG")))
}

const POINT_FIELD_FLOAT32: i64 = 7;
const POINT_FIELD_FLOAT64: i64 = 8;

/// A size or offset field: a whole number that fits a u32 (the ROS types' own), whatever
/// integer type the file's schema declares it as, so that arithmetic on it cannot overflow.
fn size_at(v: &Value, path: &str, what: &str) -> Result<usize> {
    let n = v.i64_at(path)?;
    u32::try_from(n).map(|n| n as usize).map_err(|_| message_error(what, format!("`{path}` = {n} is not a size")))
}

/// sensor_msgs/PointCloud2's x, y, z (float32 or float64 at any offset and point
/// step; other fields ignored). Points with a non-finite coordinate are dropped.
pub fn point_cloud(v: &Value) -> Result<Vec<[f64; 3]>> {
    point_cloud_counted(v).map(|(points, _)| points)
}

/// [`point_cloud`], and how many points were left out for a NaN or infinite coordinate.
pub fn point_cloud_counted(v: &Value) -> Result<(Vec<[f64; 3]>, usize)> {
    let what = "sensor_msgs/PointCloud2";
    let width = size_at(v, "width", what)?;
    let height = size_at(v, "height", what)?;
    let point_step = size_at(v, "point_step", what)?;
    let row_step = size_at(v, "row_step", what)?;
    let big_endian = v.at("is_bigendian")?.as_i64().unwrap_or(0) != 0;
    let data = v.bytes_at("data")?;
    let mut xyz = [None; 3];
    for f in v.list_at("fields")? {
        let name = f.str_at("name")?;
        let Some(axis) = ["x", "y", "z"].iter().position(|&n| n == name) else { continue };
        let offset = size_at(f, "offset", what)?;
        let size = match f.i64_at("datatype")? {
            POINT_FIELD_FLOAT32 => 4,
            POINT_FIELD_FLOAT64 => 8,
            other => {
                return Err(message_error(
                    what,
                    format!("field `{name}` has datatype {other}; x, y, z must be float32 or float64"),
                ))
            }
        };
        if offset + size > point_step {
            return Err(message_error(
                what,
                format!("field `{name}` at offset {offset} ({size} bytes) does not fit the point step {point_step}"),
            ));
        }
        xyz[axis] = Some((offset, size));
    }
    let [Some(x), Some(y), Some(z)] = xyz else {
        return Err(message_error(what, "the cloud lacks an x, y or z field"));
    };
    if row_step < width * point_step || data.len() < row_step * height.saturating_sub(1) + width * point_step {
        return Err(message_error(
            what,
            format!(
                "{width} × {height} points of {point_step} bytes (row step {row_step}) do not fit {} bytes",
                data.len()
            ),
        ));
    }
    let read = |p: &[u8], (o, size): (usize, usize)| -> f64 {
        let mut b = [0u8; 8];
        b[..size].copy_from_slice(&p[o..o + size]);
        let [b4 @ .., _, _, _, _] = b;
        match (size, big_endian) {
            (4, false) => f32::from_le_bytes(b4) as f64,
            (4, true) => f32::from_be_bytes(b4) as f64,
            (_, false) => f64::from_le_bytes(b),
            (_, true) => f64::from_be_bytes(b),
        }
    };
    let mut points = Vec::with_capacity(width * height);
    let mut non_finite = 0;
    for r in 0..height {
        let row = &data[r * row_step..r * row_step + width * point_step];
        for p in row.chunks_exact(point_step) {
            let q = [read(p, x), read(p, y), read(p, z)];
            if q.iter().all(|c| c.is_finite()) {
                points.push(q);
            } else {
                non_finite += 1;
            }
        }
    }
    Ok((points, non_finite))
}

// ---- building the messages we write -------------------------------------------------------

pub fn header(stamp_ns: i64, frame: &str) -> Value {
    Value::record([("stamp", time_value(stamp_ns)), ("frame_id", Value::Str(frame.into()))])
}

fn vector3(v: [f64; 3]) -> Value {
    Value::record([("x", Value::Float(v[0])), ("y", Value::Float(v[1])), ("z", Value::Float(v[2]))])
}

fn quaternion(q: Quaternion) -> Value {
    Value::record([
        ("x", Value::Float(q[1])),
        ("y", Value::Float(q[2])),
        ("z", Value::Float(q[3])),
        ("w", Value::Float(q[0])),
    ])
}

fn pose(position: [f64; 3], orientation: Quaternion) -> Value {
    Value::record([("position", vector3(position)), ("orientation", quaternion(orientation))])
}

fn zeros(n: usize) -> Value {
    Value::floats(std::iter::repeat_n(0.0, n))
}

pub fn image_value(stamp_ns: i64, frame: &str, image: &RgbImage) -> Value {
    Value::record([
        ("header", header(stamp_ns, frame)),
        ("height", Value::UInt(image.height as u64)),
        ("width", Value::UInt(image.width as u64)),
        ("encoding", Value::Str("rgb8".into())),
        ("is_bigendian", Value::UInt(0)),
        ("step", Value::UInt(3 * image.width as u64)),
        ("data", Value::Bytes(image.rgb.clone())),
    ])
}

/// sensor_msgs/CameraInfo of a distortion-free pinhole camera (`plumb_bob` with zero
/// coefficients): K, and P = [K | 0], R the identity.
pub fn camera_info_value(stamp_ns: i64, frame: &str, k: &salon_core::camera::Pinhole) -> Value {
    let matrix = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
    let projection = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0];
    let roi = Value::record([
        ("x_offset", Value::UInt(0)),
        ("y_offset", Value::UInt(0)),
        ("height", Value::UInt(0)),
        ("width", Value::UInt(0)),
        ("do_rectify", Value::Bool(false)),
    ]);
    Value::record([
        ("header", header(stamp_ns, frame)),
        ("height", Value::UInt(k.height as u64)),
        ("width", Value::UInt(k.width as u64)),
        ("distortion_model", Value::Str("plumb_bob".into())),
        ("d", Value::floats([0.0; 5])),
        ("k", Value::floats(matrix)),
        ("r", Value::floats([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])),
        ("p", Value::floats(projection)),
        ("binning_x", Value::UInt(0)),
        ("binning_y", Value::UInt(0)),
        ("roi", roi),
    ])
}

/// The intrinsics of a sensor_msgs/CameraInfo (ROS 2 `k`, or ROS 1 `K`): fx, fy, cx, cy and
/// the image size. Distortion is not applied: salon expects rectified images.
pub fn camera_info(v: &Value) -> Result<salon_core::camera::Pinhole> {
    let what = "sensor_msgs/CameraInfo";
    let k = v.list_at("k").or_else(|_| v.list_at("K"))?;
    let at = |i: usize| {
        k.get(i).and_then(Value::as_f64).ok_or_else(|| message_error(what, format!("`k` has no number at {i}")))
    };
    let camera = salon_core::camera::Pinhole {
        width: size_at(v, "width", what)?,
        height: size_at(v, "height", what)?,
        fx: at(0)?,
        fy: at(4)?,
        cx: at(2)?,
        cy: at(5)?,
    };
    camera.validate().map_err(|e| message_error(what, e.to_string()))?;
    Ok(camera)
}

/// An unordered float32 x, y, z cloud.
pub fn point_cloud_value(stamp_ns: i64, frame: &str, points: &[[f32; 3]]) -> Value {
    let field = |name: &str, offset: u64| {
        Value::record([
            ("name", Value::Str(name.into())),
            ("offset", Value::UInt(offset)),
            ("datatype", Value::UInt(POINT_FIELD_FLOAT32 as u64)),
            ("count", Value::UInt(1)),
        ])
    };
    let data: Vec<u8> = points.iter().flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes())).collect();
    Value::record([
        ("header", header(stamp_ns, frame)),
        ("height", Value::UInt(1)),
        ("width", Value::UInt(points.len() as u64)),
        ("fields", Value::List(vec![field("x", 0), field("y", 4), field("z", 8)])),
        ("is_bigendian", Value::Bool(false)),
        ("point_step", Value::UInt(12)),
        ("row_step", Value::UInt(12 * points.len() as u64)),
        ("data", Value::Bytes(data)),
        ("is_dense", Value::Bool(true)),
    ])
}

pub fn imu_value(sample: &ImuSample, frame: &str) -> Value {
    // Orientation unknown: covariance[0] = −1, as sensor_msgs/Imu documents.
    let mut unknown = vec![Value::Float(-1.0)];
    unknown.extend(std::iter::repeat_n(Value::Float(0.0), 8));
    Value::record([
        ("header", header(sample.stamp_ns, frame)),
        ("orientation", quaternion([1.0, 0.0, 0.0, 0.0])),
        ("orientation_covariance", Value::List(unknown)),
        ("angular_velocity", vector3(sample.gyro_rps)),
        ("angular_velocity_covariance", zeros(9)),
        ("linear_acceleration", vector3(sample.accel_mps2)),
        ("linear_acceleration_covariance", zeros(9)),
    ])
}

pub fn odometry_value(o: &Odometry, frame: &str, child: &str) -> Value {
    Value::record([
        ("header", header(o.stamp_ns, frame)),
        ("child_frame_id", Value::Str(child.into())),
        ("pose", Value::record([("pose", pose(o.position_m, o.orientation)), ("covariance", zeros(36))])),
        (
            "twist",
            Value::record([
                (
                    "twist",
                    Value::record([
                        ("linear", vector3(o.linear_velocity_mps)),
                        ("angular", vector3(o.angular_velocity_rps)),
                    ]),
                ),
                ("covariance", zeros(36)),
            ]),
        ),
    ])
}

pub fn twist_stamped_value(stamp_ns: i64, frame: &str, twist: &[f64; 6]) -> Value {
    Value::record([
        ("header", header(stamp_ns, frame)),
        (
            "twist",
            Value::record([
                ("linear", vector3([twist[0], twist[1], twist[2]])),
                ("angular", vector3([twist[3], twist[4], twist[5]])),
            ]),
        ),
    ])
}

pub fn tf_value(transforms: &[StampedTransform]) -> Value {
    Value::record([(
        "transforms",
        Value::List(
            transforms
                .iter()
                .map(|t| {
                    Value::record([
                        ("header", header(t.stamp_ns, &t.parent)),
                        ("child_frame_id", Value::Str(t.child.clone())),
                        (
                            "transform",
                            Value::record([
                                ("translation", vector3(t.translation)),
                                ("rotation", quaternion(t.rotation)),
                            ]),
                        ),
                    ])
                })
                .collect(),
        ),
    )])
}

/// racepak/RpShockSensors with every wheel at `travel` (the simulator models one).
pub fn shock_value(stamp_ns: i64, frame: &str, travel: f64) -> Value {
    let t = Value::Float(travel);
    Value::record([
        ("header", header(stamp_ns, frame)),
        ("front_left", t.clone()),
        ("front_right", t.clone()),
        ("rear_left", t.clone()),
        ("rear_right", t),
    ])
}

/// A square map in the engine's layout: `values[j * n + i]` is cell (i, j), i along +x
/// from `origin_m`, j along +y.
pub struct GridLayers<'a> {
    pub stamp_ns: i64,
    pub frame: &'a str,
    pub size: [usize; 2],
    pub resolution_m: f64,
    pub origin_m: [f64; 2],
    /// The map's height in the frame (the robot's), for the viewer.
    pub z_m: f64,
    pub layers: Vec<(&'a str, &'a [f32])>,
}

/// grid_map_msgs/GridMap in grid_map's convention (reference §1.4): each layer is a
/// column-major matrix whose row index counts cells down from +x and whose column index
/// counts down from +y, start indices 0.
pub fn grid_map_value(g: &GridLayers) -> Result<Value> {
    let [nx, ny] = g.size;
    let mut data = vec![];
    for (name, values) in &g.layers {
        if values.len() != nx * ny {
            return Err(IoError::Invalid {
                field: format!("grid map layer `{name}`"),
                reason: format!("{} values for {nx} × {ny} cells", values.len()),
            });
        }
        // Flat k = row + column · rows, row = nx − 1 − i, column = ny − 1 − j.
        let mut flat = Vec::with_capacity(nx * ny);
        for column in 0..ny {
            for row in 0..nx {
                let (i, j) = (nx - 1 - row, ny - 1 - column);
                flat.push(Value::Float(values[j * nx + i] as f64));
            }
        }
        let dim = |label: &str, size: usize, stride: usize| {
            Value::record([
                ("label", Value::Str(label.into())),
                ("size", Value::UInt(size as u64)),
                ("stride", Value::UInt(stride as u64)),
            ])
        };
        data.push(Value::record([
            (
                "layout",
                Value::record([
                    ("dim", Value::List(vec![dim("column_index", ny, nx * ny), dim("row_index", nx, nx)])),
                    ("data_offset", Value::UInt(0)),
                ]),
            ),
            ("data", Value::List(flat)),
        ]));
    }
    let length = [nx as f64 * g.resolution_m, ny as f64 * g.resolution_m];
    let centre = [g.origin_m[0] + 0.5 * length[0], g.origin_m[1] + 0.5 * length[1], g.z_m];
    Ok(Value::record([
        ("header", header(g.stamp_ns, g.frame)),
        (
            "info",
            Value::record([
                ("resolution", Value::Float(g.resolution_m)),
                ("length_x", Value::Float(length[0])),
                ("length_y", Value::Float(length[1])),
                ("pose", pose(centre, [1.0, 0.0, 0.0, 0.0])),
            ]),
        ),
        ("layers", Value::List(g.layers.iter().map(|(n, _)| Value::Str(n.to_string())).collect())),
        ("basic_layers", Value::List(vec![])),
        ("data", Value::List(data)),
        ("outer_start_index", Value::UInt(0)),
        ("inner_start_index", Value::UInt(0)),
    ]))
}

/// A grid_map layer back in the engine's layout (`values[j * n + i]`), checking the convention.
pub fn grid_map_layer(v: &Value, name: &str) -> Result<Vec<f32>> {
    let what = "grid_map_msgs/GridMap";
    let layers = v.list_at("layers")?;
    let index = layers
        .iter()
        .position(|l| matches!(l, Value::Str(s) if s == name))
        .ok_or_else(|| message_error(what, format!("no layer `{name}`")))?;
    let array = &v.list_at("data")?[index];
    let dims = array.list_at("layout.dim")?;
    if dims.len() != 2 || dims[0].str_at("label")? != "column_index" {
        return Err(message_error(what, "layout is not column_index, row_index"));
    }
    let size = |d: &Value| -> Result<usize> {
        usize::try_from(d.i64_at("size")?).map_err(|_| message_error(what, "a negative layer size"))
    };
    let (ny, nx) = (size(&dims[0])?, size(&dims[1])?);
    let flat = array.list_at("data")?;
    if nx.checked_mul(ny) != Some(flat.len()) {
        return Err(message_error(what, format!("layer `{name}` has {} values for {nx} × {ny}", flat.len())));
    }
    let mut out = vec![0f32; nx * ny];
    for (k, value) in flat.iter().enumerate() {
        let (row, column) = (k % nx, k / nx);
        out[(ny - 1 - column) * nx + (nx - 1 - row)] = value.as_f64().unwrap_or(f64::NAN) as f32;
    }
    Ok(out)
}

/// nav_msgs/OccupancyGrid of a cost layer: cost 0–`full_cost` scaled to 0–100, unknown
/// cells −1, row-major from the origin cell (x fastest).
pub fn occupancy_value(g: &GridLayers, cost: &[f32], known: &[bool], full_cost: f64) -> Value {
    let data: Vec<u8> = cost
        .iter()
        .zip(known)
        .map(
            |(&c, &k)| {
                if k && c.is_finite() {
                    (100.0 * (c as f64 / full_cost).clamp(0.0, 1.0)).round() as i8
                } else {
                    -1
                }
            },
        )
        .map(|v| v as u8)
        .collect();
    Value::record([
        ("header", header(g.stamp_ns, g.frame)),
        (
            "info",
            Value::record([
                ("map_load_time", time_value(g.stamp_ns)),
                ("resolution", Value::Float(g.resolution_m)),
                ("width", Value::UInt(g.size[0] as u64)),
                ("height", Value::UInt(g.size[1] as u64)),
                ("origin", pose([g.origin_m[0], g.origin_m[1], g.z_m], [1.0, 0.0, 0.0, 0.0])),
            ]),
        ),
        ("data", Value::Bytes(data)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_goes_through_cdr_and_back() {
        let k = salon_core::camera::Pinhole { width: 640, height: 480, fx: 500.5, fy: 501.25, cx: 319.5, cy: 239.75 };
        let t = crate::schemas::MessageType::new("sensor_msgs/CameraInfo").unwrap();
        let bytes = t.encode(&camera_info_value(7, "camera", &k)).unwrap();
        let channel = crate::Channel::new("/info", &t.name, &t.schema, Ok(crate::wire::Wire::Cdr));
        let back = camera_info(&channel.decode(&bytes).unwrap()).unwrap();
        assert_eq!(back, k);
        let mut bad = camera_info_value(7, "camera", &salon_core::camera::Pinhole { fx: 0.0, ..k });
        assert!(camera_info(&bad).is_err(), "fx 0 is refused");
        if let Value::Record(fields) = &mut bad {
            fields.retain(|(name, _)| name != "k");
        }
        assert!(camera_info(&bad).is_err());
    }
}
