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

use crate::picture::{write_grey_png, write_rgb_png, Canvas};
use anyhow::{Context, Result};
use salon_core::transform::Rigid;
use salon_io::mcap::WriteOptions;
use salon_io::messages::{self as msg, StampedTransform};
use salon_io::schemas::TypedWriter;
use salon_io::Value;
use salon_sim::sim::{expected_band_power, SensorEvent, Simulator, WaypointFollower};
use salon_sim::world::World;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::robots::{BASE_FRAME, CAMERA_FRAME, ODOM_FRAME, RANGE_FRAME};

const TOPICS: [(&str, &str); 9] = [
    ("/camera/image", "sensor_msgs/Image"),
    ("/lidar/points", "sensor_msgs/PointCloud2"),
    ("/imu/data", "sensor_msgs/Imu"),
    ("/shock", "racepak/RpShockSensors"),
    ("/odom", "nav_msgs/Odometry"),
    ("/cmd_vel", "geometry_msgs/TwistStamped"),
    ("/tf", "tf2_msgs/TFMessage"),
    ("/tf_static", "tf2_msgs/TFMessage"),
    ("/camera/camera_info", "sensor_msgs/CameraInfo"),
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
    CameraInfo,
}

pub struct SimRecorder {
    /// Topics indexed by [`Topic`].
    writer: TypedWriter<salon_io::atomic::AtomicFile>,
}

fn transform(stamp_ns: i64, parent: &str, child: &str, f: &Rigid) -> StampedTransform {
    StampedTransform {
        stamp_ns,
        parent: parent.into(),
        child: child.into(),
        translation: f.translation,
        rotation: f.quaternion(),
    }
}

impl SimRecorder {
    /// Creates the file and writes the static transforms of the sensor mounts.
    pub fn create(path: &Path, robot_from_camera: &Rigid, robot_from_range: &Rigid) -> Result<SimRecorder> {
        let file = salon_io::atomic::AtomicFile::create(path)?;
        // LZ4: camera frames dominate the file, and zstd in pure Rust would slow the simulator several-fold.
        let options = WriteOptions { compression: salon_io::Compression::Lz4, ..WriteOptions::default() };
        let mut r = SimRecorder { writer: TypedWriter::new(file, options, &TOPICS)? };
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
        self.writer.finish()?.commit()?;
        Ok(())
    }
}

/// One `salon sim` run: what to drive, and where to write it.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// World preset or TOML file.
    pub world: String,
    /// Robot: built-in name or profile file (default: the world's robot).
    pub robot: Option<String>,
    pub seed: u64,
    /// Simulated seconds.
    pub duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    pub speed: Option<f64>,
    /// Every n-th camera frame is also written as PNG.
    pub camera_every: usize,
    /// With each PNG frame, also its class-id image (`classes/NNNNNN.png`, 8-bit, the index into
    /// meta.toml's `classes`, 255 for sky): the ground truth a segmenter trains on.
    pub classes: bool,
    pub out: PathBuf,
}

impl SimRun {
    /// A plain recording run: a preset world with its own robot, PNG frames every 10 s.
    pub fn recording(world: &str, seed: u64, duration: f64, out: &Path) -> SimRun {
        SimRun {
            world: world.into(),
            robot: None,
            seed,
            duration,
            speed: None,
            camera_every: 100,
            classes: false,
            out: out.to_path_buf(),
        }
    }
}

/// Drives the course and writes the outputs under `args.out`; returns the line that says what
/// was written (`salon sim` prints it; callers with output of their own, such as `salon bench
/// replay`, need not).
pub fn simulate(args: &SimRun) -> Result<String> {
    let out = args.out.clone();
    anyhow::ensure!(
        args.duration > 0.0 && args.duration.is_finite(),
        "--duration must be a positive number of seconds"
    );
    anyhow::ensure!(args.camera_every > 0, "--camera-every must be at least 1");
    let robot = crate::robots::for_world(&args.world, args.robot.as_deref())?;
    let (world, vehicle, sensors) = crate::scenario::scenario(&args.world, &robot, args.seed)?;
    let speed = args.speed.unwrap_or(0.4 * vehicle.max_speed_mps);
    let dirs: &[&str] = if args.classes { &["camera", "lidar", "classes"] } else { &["camera", "lidar"] };
    for dir in dirs {
        std::fs::create_dir_all(out.join(dir)).with_context(|| format!("cannot create {}", out.join(dir).display()))?;
    }
    let lookahead = (2.0 * vehicle.wheelbase_m).max(3.0 * speed.max(1.0) * 0.8);
    let mut follower = WaypointFollower::new(
        salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 2.0),
        lookahead,
        speed,
    )?;
    let start = crate::scenario::start_state(&world);
    let mut sim = Simulator::new(world, vehicle, sensors, start, args.seed)?;
    let mut recorder = SimRecorder::create(
        &out.join("recording.mcap"),
        &sim.sensors.camera.robot_from_camera(),
        &crate::scenario::range_frame(&sim.sensors),
    )?;
    let steps = (args.duration * sim.sensors.imu_rate_hz).round() as usize;
    let (mut imu, mut odom, mut cam, mut lidar) = (
        String::from("time,ax,ay,az,wx,wy,wz,shock\n"),
        String::from("time,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz\n"),
        String::from("time,file\n"),
        String::from("time,file,points\n"),
    );
    let mut path = vec![];
    let (mut frames, mut scans) = (0usize, 0usize);
    let t0 = Instant::now();
    let mut bar = salon_io::progress::Progress::new("salon sim", args.duration, "s simulated");
    for step in 0..steps {
        let command = follower.command(&sim.state, &sim.vehicle);
        let events = sim.advance(&command);
        let mut shock = None;
        for e in &events {
            match e {
                SensorEvent::Shock { travel_m, stamp_ns } => {
                    shock = Some(*travel_m);
                    recorder.write(Topic::Shock, *stamp_ns, &msg::shock_value(*stamp_ns, BASE_FRAME, *travel_m))?;
                }
                SensorEvent::Odometry(o) => {
                    recorder.odometry(o, &crate::sim_source::tracking_twists(&sim.state, sim.measured_twist()).0)?;
                    let _ = writeln!(
                        odom,
                        "{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        o.stamp_ns as f64 * 1e-9,
                        o.position_m[0],
                        o.position_m[1],
                        o.position_m[2],
                        o.orientation[0],
                        o.orientation[1],
                        o.orientation[2],
                        o.orientation[3],
                        o.linear_velocity_mps[0],
                        o.linear_velocity_mps[1],
                        o.linear_velocity_mps[2],
                        o.angular_velocity_rps[0],
                        o.angular_velocity_rps[1],
                        o.angular_velocity_rps[2]
                    );
                    path.push((o.position_m[0], o.position_m[1], o.speed_mps()));
                }
                SensorEvent::CameraDue { stamp_ns } => {
                    let written = frames % args.camera_every == 0;
                    let (image, classes) = if written && args.classes {
                        let (image, classes) = sim.render_camera_with_classes();
                        (image, Some(classes))
                    } else {
                        (sim.render_camera(), None)
                    };
                    recorder.write(Topic::Image, *stamp_ns, &msg::image_value(*stamp_ns, CAMERA_FRAME, &image))?;
                    let intrinsics = sim.sensors.camera.intrinsics();
                    let info = msg::camera_info_value(*stamp_ns, CAMERA_FRAME, &intrinsics);
                    recorder.write(Topic::CameraInfo, *stamp_ns, &info)?;
                    if written {
                        let name = format!("camera/{frames:06}.png");
                        write_rgb_png(&out.join(&name), image.width, image.height, &image.rgb)?;
                        if let Some(classes) = classes {
                            let path = out.join(format!("classes/{frames:06}.png"));
                            write_grey_png(&path, image.width, image.height, &classes)?;
                        }
                        let _ = writeln!(cam, "{:.6},{name}", *stamp_ns as f64 * 1e-9);
                    }
                    frames += 1;
                }
                SensorEvent::RangeDue { stamp_ns } => {
                    let (points, _) = sim.range_scan();
                    recorder.write(
                        Topic::Points,
                        *stamp_ns,
                        &msg::point_cloud_value(*stamp_ns, RANGE_FRAME, &points),
                    )?;
                    let name = format!("lidar/{scans:06}.bin");
                    let bytes: Vec<u8> = points.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
                    salon_io::atomic::write(out.join(&name), bytes).with_context(|| format!("cannot write {name}"))?;
                    let _ = writeln!(lidar, "{:.6},{name},{}", *stamp_ns as f64 * 1e-9, points.len());
                    scans += 1;
                }
                SensorEvent::Imu(_) => {}
            }
        }
        if let Some(SensorEvent::Imu(s)) = events.first() {
            recorder.write(Topic::Imu, s.stamp_ns, &msg::imu_value(s, BASE_FRAME))?;
            let shock = shock.map_or(String::new(), |v| v.to_string());
            let _ = writeln!(
                imu,
                "{:.6},{},{},{},{},{},{},{shock}",
                s.stamp_ns as f64 * 1e-9,
                s.accel_mps2[0],
                s.accel_mps2[1],
                s.accel_mps2[2],
                s.gyro_rps[0],
                s.gyro_rps[1],
                s.gyro_rps[2]
            );
        }
        if step % (sim.sensors.imu_rate_hz as usize) == 0 {
            bar.update(step as f64 / sim.sensors.imu_rate_hz, "");
        }
    }
    recorder.finish()?;
    let wall = t0.elapsed().as_secs_f64();
    bar.finish(args.duration, &format!("{:.1}× real time, writing included", args.duration / wall));
    for (name, text) in [("imu.csv", &imu), ("odometry.csv", &odom), ("camera.csv", &cam), ("lidar.csv", &lidar)] {
        salon_io::atomic::write(out.join(name), text).with_context(|| format!("cannot write {name}"))?;
    }
    write_truth(&out, &sim)?;
    write_meta(args, &out, &sim, speed)?;
    world_picture(&sim.world, &path, speed.max(0.1))?.save(&out.join("world.png"))?;
    Ok(format!(
        "wrote {} ({} camera frames, {} scans, {} IMU samples)",
        out.display(),
        frames.div_ceil(args.camera_every),
        scans,
        steps
    ))
}

fn write_truth(out: &Path, sim: &Simulator) -> Result<()> {
    let mut text = String::from("class,lethal,speed_mps,az_band_power_2_30hz\n");
    for (ci, c) in sim.world.config.classes.iter().enumerate() {
        for s in 1..=10 {
            let v = s as f64;
            let _ = writeln!(
                text,
                "{},{},{v},{}",
                c.name,
                c.lethal,
                expected_band_power(&sim.world, &sim.vehicle, ci, v, 2.0, 30.0)
            );
        }
    }
    salon_io::atomic::write(out.join("truth.csv"), text).context("cannot write truth.csv")
}

fn write_meta(args: &SimRun, out: &Path, sim: &Simulator, speed: f64) -> Result<()> {
    let k = sim.sensors.camera.intrinsics();
    let range_frame = crate::scenario::range_frame(&sim.sensors);
    // The class list that `classes/*.png` index (255 is the sky).
    let names: Vec<String> = sim.world.config.classes.iter().map(|c| format!("\"{}\"", c.name)).collect();
    let lethal: Vec<String> = sim.world.config.classes.iter().map(|c| c.lethal.to_string()).collect();
    let (names, lethal) = (names.join(", "), lethal.join(", "));
    let mut text = format!(
        "# salon sim output\nworld = \"{}\"\nseed = {}\nduration_s = {}\nspeed_mps = {speed}\nrange_sensor = \"{:?}\"\nclasses = [{names}]\nlethal = [{lethal}]\n\n[camera]\nwidth = {}\nheight = {}\nfx = {}\nfy = {}\ncx = {}\ncy = {}\nrate_hz = {}\n\n",
        args.world, args.seed, args.duration, sim.sensors.range_sensor, k.width, k.height, k.fx, k.fy, k.cx, k.cy, sim.sensors.camera.rate_hz
    );
    text += &matrix_toml("robot_from_camera", &sim.sensors.camera.robot_from_camera());
    text += &matrix_toml("robot_from_range_sensor", &range_frame);
    salon_io::atomic::write(out.join("meta.toml"), text).context("cannot write meta.toml")?;
    // The calibration `salon codebook fit --points` reads: range-sensor points into the camera.
    let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&range_frame);
    let calib = salon_vision::labels::PointCalibration {
        camera: k,
        camera_from_sensor: camera_from_sensor.to_rows(),
        floats_per_point: 3,
    };
    salon_io::atomic::write(out.join("calib.toml"), toml::to_string(&calib)?).context("cannot write calib.toml")
}

/// Top-down albedo with the driven path coloured from blue (slow) to red (fast).
pub fn world_picture(world: &World, path: &[(f64, f64, f64)], max_speed: f64) -> Result<Canvas> {
    let side = world.texels.min(1000);
    let step = world.config.size_m / side as f64;
    let mut canvas = Canvas::new(side, side);
    for y in 0..side {
        for x in 0..side {
            let (wx, wy) = ((x as f64 + 0.5) * step, world.config.size_m - (y as f64 + 0.5) * step);
            let mut c = world.albedo_at(wx, wy);
            if world.is_lethal_at(wx, wy) {
                c = [c[0] / 2, c[1] / 2, c[2] / 2];
            }
            canvas.set(x as i64, y as i64, c);
        }
    }
    for &(x, y, v) in path {
        let t = (v / max_speed).clamp(0.0, 1.0);
        canvas.dot(x / step, (world.config.size_m - y) / step, 1.5, [(255.0 * t) as u8, 40, (255.0 * (1.0 - t)) as u8]);
    }
    Ok(canvas)
}

fn matrix_toml(name: &str, f: &Rigid) -> String {
    let (r, t) = (&f.rotation, f.translation);
    format!(
        "[{name}]\nrotation = [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]]\ntranslation_m = [{}, {}, {}]\n\n",
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2], t[0], t[1], t[2]
    )
}
