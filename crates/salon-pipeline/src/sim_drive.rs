//! The simulator as a source for the pipeline, shared by `salon drive`, `salon demo` and
//! the benchmarks: a prior codebook from another world, lidar points described through the
//! one describer, the one click on a tree, and open-loop drives.

use crate::describe::{ood_normaliser, Described, Describer};
use crate::profile::Profile;
use anyhow::Result;
use salon_core::camera::Pinhole;
use salon_core::codebook::KMeansConfig;
use salon_core::transform::Rigid;
use salon_core::Label;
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

/// The range scan now, as world points with the descriptor of the feature pixel each lands
/// on (points outside the camera's view, or hidden, are dropped).
pub fn described_scan(describer: &Describer, sim: &Simulator, camera: &Pinhole) -> Result<Described> {
    let features = describer.features(&sim.render_camera(), camera)?;
    let (points, robot_from_sensor) = sim.range_scan();
    let points: Vec<[f64; 3]> = points.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
    let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
    describer.describe(&features, &points, &camera_from_sensor, &world_from_sensor)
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
    let camera = sim.sensors.camera.intrinsics();
    if drive.click_tree {
        if let Some(label) = click_tree(describer, &sim)? {
            salon.add_label(&label)?;
        }
    }
    let rate = sim.sensors.imu_rate_hz;
    let steps = (drive.duration_s * rate).round() as usize;
    let mut scans = 0usize;
    for step in 0..steps {
        follower.speed_mps = (drive.speed_fraction)(step as f64 / rate) * v_max;
        let command = follower.command(&sim.state, &sim.vehicle);
        for e in sim.advance(&command) {
            match e {
                SensorEvent::Imu(imu) => feed_proprioception(salon, &sim, imu)?,
                SensorEvent::Odometry(o) => salon.push_odometry(o)?,
                SensorEvent::RangeDue { stamp_ns } => {
                    scans += 1;
                    if scans.is_multiple_of(drive.vision_every_scans.max(1)) {
                        let scan = described_scan(describer, &sim, &camera)?;
                        salon.push_points(stamp_ns, &scan.points_world, &scan.descriptors)?;
                    }
                    if scans.is_multiple_of(drive.update_every_scans.max(1)) {
                        let update = salon.update(stamp_ns)?;
                        on_update(stamp_ns as f64 * 1e-9, &update, &sim)?;
                    }
                }
                _ => {}
            }
        }
    }
    Ok(sim)
}

/// The IMU sample, or for a legged robot its velocity tracking, to the engine.
pub fn feed_proprioception(engine: &mut salon_core::Salon, sim: &Simulator, imu: salon_core::ImuSample) -> Result<()> {
    if engine.config().roughness_source == salon_core::config::RoughnessSource::VelocityTracking {
        let (commanded, measured) = tracking_twists(&sim.state);
        engine.push_velocity_tracking(imu.stamp_ns, &commanded, &measured)?;
    } else {
        engine.push_imu(imu)?;
    }
    Ok(())
}
