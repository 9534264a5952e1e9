//! `salon sim`: drive a course in a simulated world and write what the sensors saw.
//!
//! Output (documented in docs/formats.md): `recording.mcap` (every stream as standard ROS 2
//! messages, see `sim_recording`; `salon replay` reads it), `camera/*.png` + `camera.csv`, `lidar/*.bin` (float32 x, y, z
//! in the range sensor's frame) + `lidar.csv`, `imu.csv` (with the shock column), `odometry.csv`,
//! `world.png` (top-down, path coloured by speed), `truth.csv`, `meta.toml`.

use crate::picture::{write_rgb_png, Canvas};
use crate::sim_recording::{SimRecorder, Topic, BASE_FRAME, CAMERA_FRAME, RANGE_FRAME};
use anyhow::{Context, Result};
use clap::Args;
use salon_io::messages as msg;
use salon_sim::frame::Frame;
use salon_sim::sim::{expected_band_power, RangeSensor, SensorConfig, SensorEvent, Simulator, WaypointFollower};
use salon_sim::vehicle::{VehicleConfig, VehicleState};
use salon_sim::world::{World, WorldConfig};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args)]
pub struct SimArgs {
    /// World preset (offroad for the ATV, urban for the wheelchair, park for the quadruped),
    /// or a TOML file of a world configuration (see --print-config).
    #[arg(long, default_value = "offroad")]
    world: String,
    /// Vehicle preset (atv, wheelchair, quadruped; default: the world's robot), or a TOML file.
    #[arg(long)]
    vehicle: Option<String>,
    /// Print the world and vehicle configurations as TOML (to edit and pass back) and exit.
    #[arg(long)]
    print_config: bool,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    #[arg(long)]
    speed: Option<f64>,
    /// Write every n-th camera frame as PNG (the camera runs at 10 Hz).
    #[arg(long, default_value_t = 10)]
    camera_every: usize,
    #[arg(long)]
    out: Option<PathBuf>,
}

impl SimArgs {
    /// A plain recording run: a preset world with its own robot, PNG frames every 10 s.
    pub fn recording(world: &str, seed: u64, duration: f64, out: &Path) -> SimArgs {
        SimArgs {
            world: world.into(),
            vehicle: None,
            print_config: false,
            seed,
            duration,
            speed: None,
            camera_every: 100,
            out: Some(out.to_path_buf()),
        }
    }
}

fn is_file(name: &str) -> bool {
    name.ends_with(".toml")
}

fn load_toml<T: serde::de::DeserializeOwned>(path: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{path}: {e}"))
}

/// The world, vehicle and sensors of a preset, as `salon sim` and `salon bench sim` use them.
pub fn scenario(world: &str, vehicle: Option<&str>, seed: u64) -> Result<(World, VehicleConfig, SensorConfig)> {
    let (world_cfg, vehicle, vehicle_name) = configs(world, vehicle)?;
    let world = World::generate(world_cfg, seed)?;
    Ok((world, vehicle, sensors_for(&vehicle_name)))
}

/// The sensor mounting of each simulated robot.
fn sensors_for(vehicle_name: &str) -> SensorConfig {
    let mut sensors = SensorConfig::default();
    match vehicle_name {
        "wheelchair" => {
            sensors.range_sensor = RangeSensor::Depth;
            sensors.camera.position_m = [0.3, 0.0, 1.0];
            sensors.camera.max_range_m = 40.0;
        }
        "quadruped" => {
            sensors.camera.position_m = [0.4, 0.0, 0.6];
            sensors.lidar.position_m = [0.2, 0.0, 0.7];
            sensors.camera.max_range_m = 40.0;
        }
        _ => {}
    }
    sensors
}

/// The world configuration, vehicle and sensors of a preset, without generating the world.
pub fn scenario_without_world(
    world: &str,
    vehicle: Option<&str>,
) -> Result<(WorldConfig, VehicleConfig, SensorConfig)> {
    let (world_cfg, vehicle, vehicle_name) = configs(world, vehicle)?;
    Ok((world_cfg, vehicle, sensors_for(&vehicle_name)))
}

/// The vehicle a world and vehicle name give, without generating the world.
pub fn vehicle_config(world: &str, vehicle: Option<&str>) -> Result<VehicleConfig> {
    Ok(configs(world, vehicle)?.1)
}

/// The world and vehicle configurations named by presets or TOML files, and the vehicle's preset name
/// (which decides the sensor mounting).
fn configs(world: &str, vehicle: Option<&str>) -> Result<(WorldConfig, VehicleConfig, String)> {
    let world_cfg: WorldConfig = if is_file(world) { load_toml(world)? } else { WorldConfig::preset(world)? };
    world_cfg.validate().with_context(|| format!("world `{world}`"))?;
    let default_vehicle = match world {
        "urban" => "wheelchair",
        "park" => "quadruped",
        _ => "atv",
    };
    let name = vehicle.unwrap_or(default_vehicle);
    let vehicle: VehicleConfig = if is_file(name) { load_toml(name)? } else { VehicleConfig::preset(name)? };
    vehicle.validate().with_context(|| format!("vehicle `{name}`"))?;
    let kind = match vehicle.kind {
        salon_sim::vehicle::VehicleKind::Ackermann => "atv",
        salon_sim::vehicle::VehicleKind::SkidSteer => "wheelchair",
        salon_sim::vehicle::VehicleKind::Legged => "quadruped",
    };
    Ok((world_cfg, vehicle, kind.to_string()))
}

/// The simulator's camera as salon-vision's pinhole: the rasteriser puts pixel corners at integers,
/// salon-vision pixel centres, so the principal point moves by half a pixel.
pub fn vision_pinhole(k: &salon_sim::camera::Intrinsics) -> salon_vision::camera::Pinhole {
    salon_vision::camera::Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx - 0.5,
        cy: k.cy - 0.5,
        width: k.width,
        height: k.height,
    }
}

/// A start on the densified figure-8 (2 m between waypoints), facing along it, and a pure-pursuit
/// follower on it.
pub fn figure_eight_follower(
    world: &World,
    lookahead_m: f64,
    speed_mps: f64,
) -> Result<(VehicleState, WaypointFollower)> {
    let course = salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 2.0);
    let start =
        VehicleState::at(course[0][0], course[0][1], (course[1][1] - course[0][1]).atan2(course[1][0] - course[0][0]));
    Ok((start, WaypointFollower::new(course, lookahead_m, speed_mps)?))
}

fn start_state(world: &World) -> VehicleState {
    let (a, b) = (world.course[0], world.course[1]);
    VehicleState::at(a[0], a[1], (b[1] - a[1]).atan2(b[0] - a[0]))
}

fn matrix_toml(name: &str, f: &Frame) -> String {
    let r = &f.r;
    format!(
        "[{name}]\nrotation = [[{}, {}, {}], [{}, {}, {}], [{}, {}, {}]]\ntranslation_m = [{}, {}, {}]\n\n",
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2], f.t[0], f.t[1], f.t[2]
    )
}

pub fn run(args: SimArgs) -> Result<()> {
    if args.print_config {
        let (world, vehicle, _) = configs(&args.world, args.vehicle.as_deref())?;
        println!("# world (save as world.toml, pass with --world world.toml)\n{}", toml::to_string(&world)?);
        println!("# vehicle (save as vehicle.toml, pass with --vehicle vehicle.toml)\n{}", toml::to_string(&vehicle)?);
        return Ok(());
    }
    println!("{}", simulate(args)?);
    Ok(())
}

/// Drives the course and writes the outputs under `--out`; returns the line that says what was
/// written (`salon sim` prints it; callers with output of their own, such as `salon bench replay`,
/// need not).
pub fn simulate(args: SimArgs) -> Result<String> {
    let Some(out) = args.out.clone() else { anyhow::bail!("`salon sim` needs --out DIR (or --print-config)") };
    anyhow::ensure!(
        args.duration > 0.0 && args.duration.is_finite(),
        "--duration must be a positive number of seconds"
    );
    anyhow::ensure!(args.camera_every > 0, "--camera-every must be at least 1");
    let (world, vehicle, sensors) = scenario(&args.world, args.vehicle.as_deref(), args.seed)?;
    let speed = args.speed.unwrap_or(0.4 * vehicle.max_speed_mps);
    for dir in ["camera", "lidar"] {
        std::fs::create_dir_all(out.join(dir)).with_context(|| format!("cannot create {}", out.join(dir).display()))?;
    }
    let lookahead = (2.0 * vehicle.wheelbase_m).max(3.0 * speed.max(1.0) * 0.8);
    let mut follower = WaypointFollower::new(
        salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 2.0),
        lookahead,
        speed,
    )?;
    let start = start_state(&world);
    let mut sim = Simulator::new(world, vehicle, sensors, start, args.seed)?;
    let mut recorder = SimRecorder::create(
        &out.join("recording.mcap"),
        &sim.sensors.camera.robot_from_camera(),
        &range_frame(&sim.sensors),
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
                    recorder.odometry(o, &crate::pipeline::tracking_twists(&sim.state).0)?;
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
                    let image = crate::pipeline::to_rgb(sim.render_camera())?;
                    recorder.write(Topic::Image, *stamp_ns, &msg::image_value(*stamp_ns, CAMERA_FRAME, &image))?;
                    if frames % args.camera_every == 0 {
                        let name = format!("camera/{frames:06}.png");
                        write_rgb_png(&out.join(&name), image.width, image.height, &image.rgb)?;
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
                    std::fs::write(out.join(&name), bytes).with_context(|| format!("cannot write {name}"))?;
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
        if step % (10 * sim.sensors.imu_rate_hz as usize) == 0 {
            eprint!("\rsimulated {:>6.1} s of {:.1} s", step as f64 / sim.sensors.imu_rate_hz, args.duration);
        }
    }
    recorder.finish()?;
    let wall = t0.elapsed().as_secs_f64();
    eprintln!(
        "\rsimulated {:.1} s in {:.1} s wall ({:.1}× real time, writing included)",
        args.duration,
        wall,
        args.duration / wall
    );
    for (name, text) in [("imu.csv", &imu), ("odometry.csv", &odom), ("camera.csv", &cam), ("lidar.csv", &lidar)] {
        std::fs::write(out.join(name), text).with_context(|| format!("cannot write {name}"))?;
    }
    write_truth(&out, &sim)?;
    write_meta(&args, &out, &sim, speed)?;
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
    std::fs::write(out.join("truth.csv"), text).context("cannot write truth.csv")
}

fn write_meta(args: &SimArgs, out: &Path, sim: &Simulator, speed: f64) -> Result<()> {
    let k = sim.sensors.camera.intrinsics();
    let range_frame = range_frame(&sim.sensors);
    let mut text = format!(
        "# salon sim output\nworld = \"{}\"\nseed = {}\nduration_s = {}\nspeed_mps = {speed}\nrange_sensor = \"{:?}\"\n\n[camera]\nwidth = {}\nheight = {}\nfx = {}\nfy = {}\ncx = {}\ncy = {}\nrate_hz = {}\n\n",
        args.world, args.seed, args.duration, sim.sensors.range_sensor, k.width, k.height, k.fx, k.fy, k.cx, k.cy, sim.sensors.camera.rate_hz
    );
    text += &matrix_toml("robot_from_camera", &sim.sensors.camera.robot_from_camera());
    text += &matrix_toml("robot_from_range_sensor", &range_frame);
    std::fs::write(out.join("meta.toml"), text).context("cannot write meta.toml")?;
    // The calibration `salon codebook fit --points` reads: range-sensor points into the camera.
    let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&range_frame);
    let calib = salon_vision::labels::PointCalibration {
        camera: vision_pinhole(&k),
        camera_from_sensor: camera_from_sensor.to_rows(),
        floats_per_point: 3,
    };
    std::fs::write(out.join("calib.toml"), toml::to_string(&calib)?).context("cannot write calib.toml")
}

/// `robot_from_range_sensor`: the lidar's mount, or the depth camera's (the camera's own frame).
pub fn range_frame(sensors: &SensorConfig) -> Frame {
    match sensors.range_sensor {
        RangeSensor::Lidar => Frame { t: sensors.lidar.position_m, ..Frame::IDENTITY },
        RangeSensor::Depth => sensors.camera.robot_from_camera(),
    }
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
