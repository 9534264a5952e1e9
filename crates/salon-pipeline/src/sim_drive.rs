//! The simulator as a source for the pipeline, shared by `salon drive`, `salon demo` and
//! the benchmarks: a prior codebook from another world, lidar points described through the
//! one describer, the one click on a tree, and open-loop drives.

use crate::describe::{ood_normaliser, Describer};
use crate::driver::{Driver, RangeScan, Reading};
use crate::profile::Profile;
use anyhow::Result;
use salon_core::codebook::KMeansConfig;
use salon_core::config::RoughnessSource;
use salon_core::transform::Rigid;
use salon_core::{Label, Salon};
use salon_sim::camera::render_with_classes;
use salon_sim::sim::{SensorEvent, Simulator};
use salon_sim::vehicle::VehicleState;
use salon_vision::camera::ProjectionConfig;
use salon_vision::spec::BackboneSpec;

/// A describer with a codebook of the robot's `vision.kmeans.k` centres from its camera's
/// frames along the course of *another* world (`prior_seed`, also the k-means seed): prior
/// data, as the paper's clusters come from other runs. The OOD normaliser is the robot's
/// `vision.ood_quantile` of the fitting data, so that OOD means "farther from every centre
/// than almost all training pixels".
pub fn prior_describer(
    world_name: &str,
    prior_seed: u64,
    robot: &Profile,
    backbone: &BackboneSpec,
) -> Result<Describer> {
    let backbone = backbone.build()?;
    let vision = &robot.vision;
    let (world, vehicle, sensors) = crate::scenario::scenario(world_name, robot, prior_seed)?;
    let course = world.course.clone();
    let mut frames = vec![];
    let sim = Simulator::new(world, vehicle, sensors, VehicleState::default(), 0)?;
    for (i, w) in course.iter().enumerate() {
        let next = course[(i + 1) % course.len()];
        let yaw = (next[1] - w[1]).atan2(next[0] - w[0]);
        let g = sim.world.ground_height(w[0], w[1]);
        let pose = Rigid::from_ypr(yaw, 0.0, 0.0, [w[0], w[1], g + sim.vehicle.base_height_m])
            .compose(&sim.sensors.camera.robot_from_camera());
        frames.push(salon_sim::camera::render(&sim.world, &sim.sensors.camera, &pose, i as u64));
    }
    let codebook = salon_vision::labels::fit_codebook(
        &frames,
        backbone.as_ref(),
        vision.codebook_samples_per_image,
        &KMeansConfig { seed: prior_seed, ..vision.kmeans.clone() },
    )?;
    let residual_max = ood_normaliser(&frames, backbone.as_ref(), &codebook, vision.ood_quantile)?;
    Ok(Describer { backbone, codebook, residual_max: Some(residual_max), projection: ProjectionConfig::default() })
}

/// The camera frame and the range scan now, as a source gives them: the scan with its true
/// pose (the simulator knows where its sensor is; the engine's odometry drifts).
pub fn scan_readings(sim: &Simulator, stamp_ns: i64) -> [Reading; 2] {
    let camera = Reading::Camera { stamp_ns, image: sim.render_camera(), camera: sim.sensors.camera.intrinsics() };
    let (points, robot_from_sensor) = sim.range_scan();
    let points: Vec<[f64; 3]> = points.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    let camera_from_points = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
    let world_from_points = Some(sim.world_from_robot().compose(&robot_from_sensor));
    let scan =
        RangeScan { stamp_ns, points, camera_from_points, base_from_points: robot_from_sensor, world_from_points };
    [camera, Reading::Scan(Box::new(scan))]
}

/// An IMU sample as a source gives it: the sample, or for a robot that learns from its
/// velocity tracking, the commanded and measured twists at its time.
pub fn proprioception(sim: &Simulator, imu: salon_core::ImuSample, velocity_tracking: bool) -> Reading {
    if velocity_tracking {
        let (commanded, measured) = tracking_twists(&sim.state);
        Reading::Twists { stamp_ns: imu.stamp_ns, commanded, measured }
    } else {
        Reading::Imu(imu)
    }
}

/// The descriptor of the first "tree" pixel in the camera now: the one click.
pub fn click_tree(describer: &Describer, sim: &Simulator) -> Result<Option<Label>> {
    let Some(tree) = sim.world.config.class_index("tree") else { return Ok(None) };
    let (image, classes) = render_with_classes(&sim.world, &sim.sensors.camera, &sim.world_from_camera(), 0);
    let w = image.width;
    let Some(at) = classes.iter().position(|&c| c as usize == tree) else { return Ok(None) };
    let descriptor = salon_vision::labels::click_descriptor(
        &image,
        describer.backbone.as_ref(),
        &describer.codebook,
        [at % w, at / w],
        2,
    )?;
    Ok(Some(Label { name: "tree".into(), descriptor, cost: 1.0 }))
}

/// The commanded (the actuators' targets) and measured twists `[vx, vy, vz, wx, wy, wz]` of a
/// simulated legged robot, for the velocity-tracking cost.
pub fn tracking_twists(state: &VehicleState) -> ([f64; 6], [f64; 6]) {
    (
        [state.speed_actuator, state.lateral_actuator, 0.0, 0.0, 0.0, state.steer_actuator],
        [state.vx, state.vy, 0.0, 0.0, 0.0, state.yaw_rate],
    )
}

/// An open-loop learning drive: a pure-pursuit follower on the figure-8 at a speed that may
/// change with time, the engine fed with every sensor stream.
pub struct OpenLoopDrive<'a> {
    pub world: &'a str,
    pub robot: &'a Profile,
    pub seed: u64,
    pub duration_s: f64,
    /// Follower speed as a fraction of the top speed, as a function of time (s).
    pub speed_fraction: &'a dyn Fn(f64) -> f64,
    /// Camera frames are described on every n-th range scan.
    pub vision_every_scans: usize,
    /// `update()` runs on every n-th range scan.
    pub update_every_scans: usize,
    /// Click a tree (one label) before driving.
    pub click_tree: bool,
}

/// Runs `drive` with `salon` (whose configuration the caller chose), calling `on_update` after
/// every map update with the time, the update and the simulator. Returns the simulator at the end.
pub fn open_loop_drive(
    drive: &OpenLoopDrive,
    describer: &Describer,
    salon: &mut salon_core::Salon,
    on_update: &mut dyn FnMut(f64, &salon_core::MapUpdate, &Simulator) -> Result<()>,
) -> Result<Simulator> {
    let (world, vehicle, sensors) = crate::scenario::scenario(drive.world, drive.robot, drive.seed)?;
    let v_max = vehicle.max_speed_mps;
    let first = (drive.speed_fraction)(0.0) * v_max;
    let (start, mut follower) = crate::scenario::figure_eight_follower(&world, 3.0 * first.max(1.0), first)?;
    let mut sim = Simulator::new(world, vehicle, sensors, start, drive.seed)?;
    if drive.click_tree {
        if let Some(label) = click_tree(describer, &sim)? {
            salon.add_label(&label)?;
        }
    }
    let velocity_tracking = salon.config().roughness_source == RoughnessSource::VelocityTracking;
    let mut driver = Driver::new(salon, Some(describer), None);
    let feed = |driver: &mut Driver<&mut Salon>, r: Reading| driver.feed(r).map(|_| ()).map_err(anyhow::Error::msg);
    let rate = sim.sensors.imu_rate_hz;
    let steps = (drive.duration_s * rate).round() as usize;
    let mut scans = 0usize;
    for step in 0..steps {
        follower.speed_mps = (drive.speed_fraction)(step as f64 / rate) * v_max;
        let command = follower.command(&sim.state, &sim.vehicle);
        for e in sim.advance(&command) {
            match e {
                SensorEvent::Imu(imu) => feed(&mut driver, proprioception(&sim, imu, velocity_tracking))?,
                SensorEvent::Odometry(o) => feed(&mut driver, Reading::Odometry(o))?,
                SensorEvent::RangeDue { stamp_ns } => {
                    scans += 1;
                    if scans.is_multiple_of(drive.vision_every_scans.max(1)) {
                        for r in scan_readings(&sim, stamp_ns) {
                            feed(&mut driver, r)?;
                        }
                    }
                    if scans.is_multiple_of(drive.update_every_scans.max(1)) {
                        let update = driver.engine.update(stamp_ns)?;
                        on_update(stamp_ns as f64 * 1e-9, &update, &sim)?;
                    }
                }
                _ => {}
            }
        }
    }
    Ok(sim)
}
