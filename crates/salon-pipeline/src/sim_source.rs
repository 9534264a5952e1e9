//! The simulator as a source for the pipeline, shared by `salon drive`, `salon demo` and
//! the benchmarks: a prior codebook from another world, lidar points described through the
//! one describer, the clicks on a prior run's frame, and open-loop drives.

use crate::describe::{ood_normaliser, Describer};
use crate::engine_feed::{EngineFeed, RangeScan, Reading, Source};
use crate::profile::Profile;
use anyhow::Result;
use salon_core::codebook::KMeansConfig;
use salon_core::config::RoughnessSource;
use salon_core::transform::Rigid;
use salon_core::Label;
use salon_sim::camera::render_with_classes;
use salon_sim::sim::{SensorEvent, Simulator, WaypointFollower};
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
    for i in 0..course.len() {
        let pose = camera_on_course(&sim, &course, i);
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

/// `world_from_camera` of the robot standing on waypoint `i` of `course`, facing the next one.
fn camera_on_course(sim: &Simulator, course: &[[f64; 2]], i: usize) -> Rigid {
    let (w, next) = (course[i], course[(i + 1) % course.len()]);
    let yaw = (next[1] - w[1]).atan2(next[0] - w[0]);
    let g = sim.world.ground_height(w[0], w[1]);
    Rigid::from_ypr(yaw, 0.0, 0.0, [w[0], w[1], g + sim.vehicle.base_height_m])
        .compose(&sim.sensors.camera.robot_from_camera())
}

/// The camera frame and the range scan now, as a source gives them: the scan placed with the
/// odometry's pose (the pose the engine has from its odometry at this time; it drifts from the
/// truth as a robot's does, `Simulator::odometry_pose`).
pub fn scan_readings(sim: &Simulator, stamp_ns: i64) -> [Reading; 2] {
    let camera = Reading::Camera { stamp_ns, image: sim.render_camera(), camera: sim.sensors.camera.intrinsics() };
    let (points, robot_from_sensor) = sim.range_scan();
    let points: Vec<[f64; 3]> = points.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    let camera_from_points = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
    let world_from_points = Some(sim.odometry_pose().compose(&robot_from_sensor));
    let scan =
        RangeScan { stamp_ns, points, camera_from_points, base_from_points: robot_from_sensor, world_from_points };
    [camera, Reading::Scan(Box::new(scan))]
}

/// An IMU sample as a source gives it: the sample, or for a robot that learns from its
/// velocity tracking, the commanded and measured twists at its time.
pub fn proprioception(sim: &Simulator, imu: salon_core::ImuSample, velocity_tracking: bool) -> Reading {
    if velocity_tracking {
        let (commanded, measured) = tracking_twists(&sim.state, sim.measured_twist());
        Reading::Twists { stamp_ns: imu.stamp_ns, commanded, measured }
    } else {
        Reading::Imu(imu)
    }
}

/// The clicks a user makes before driving, as the benches make them: for each of the robot's
/// `sim.click_classes`, one pixel on a camera frame of a *prior* run (world `prior_seed`, not the
/// world driven), in the first frame along that world's course where the class covers at least
/// `MIN_CLICK_PIXELS`, at the pixel with the most of the class around it (the middle of a clearly
/// visible tree, as a person would click). A class never seen well enough gives no click.
pub fn prior_clicks(world_name: &str, prior_seed: u64, robot: &Profile, describer: &Describer) -> Result<Vec<Label>> {
    let wanted = &crate::robots::sim_of(robot)?.click_classes;
    let (world, vehicle, sensors) = crate::scenario::scenario(world_name, robot, prior_seed)?;
    let sim = Simulator::new(world, vehicle, sensors, VehicleState::default(), 0)?;
    let classes: Vec<u8> = wanted
        .iter()
        .map(|name| {
            sim.world.config.class_index(name).map(|c| c as u8).ok_or_else(|| {
                anyhow::anyhow!("sim.click_classes: world `{world_name}` has no class `{name}` to click")
            })
        })
        .collect::<Result<_>>()?;
    // Along the course every 2 m, as a robot's camera would record it; each frame is looked at
    // for every class not clicked yet.
    let course =
        salon_sim::course::figure_eight([sim.world.config.size_m / 2.0; 2], sim.world.config.course_radius_m, 2.0);
    let mut labels: Vec<Option<Label>> = vec![None; wanted.len()];
    for i in 0..course.len() {
        if labels.iter().all(Option::is_some) {
            break;
        }
        let pose = camera_on_course(&sim, &course, i);
        let (image, ids) = render_with_classes(&sim.world, &sim.sensors.camera, &pose, i as u64);
        for (k, &class) in classes.iter().enumerate() {
            if labels[k].is_some() {
                continue;
            }
            if let Some(pixel) = click_pixel(&ids, image.width, class) {
                labels[k] = Some(click_on_image(describer, &image, pixel, &wanted[k])?);
            }
        }
    }
    Ok(labels.into_iter().flatten().collect())
}

/// Pixels of a class a frame must show for the benches' click.
pub const MIN_CLICK_PIXELS: usize = 60;

/// The pixel of `class` with the most pixels of it in the 7 × 7 window around (of those, the
/// one nearest their centroid: the middle of the clearest blob), if the frame shows at least
/// [`MIN_CLICK_PIXELS`] of it.
pub fn click_pixel(classes: &[u8], width: usize, class: u8) -> Option<[usize; 2]> {
    if classes.iter().filter(|&&c| c == class).count() < MIN_CLICK_PIXELS {
        return None;
    }
    let height = classes.len() / width;
    let (mut most, mut best): (usize, Vec<[usize; 2]>) = (0, vec![]);
    for y in 3..height.saturating_sub(3) {
        for x in 3..width.saturating_sub(3) {
            if classes[y * width + x] != class {
                continue;
            }
            let around = (y - 3..=y + 3)
                .map(|v| classes[v * width + x - 3..=v * width + x + 3].iter().filter(|&&c| c == class).count())
                .sum::<usize>();
            if around > most {
                (most, best) = (around, vec![[x, y]]);
            } else if around == most {
                best.push([x, y]);
            }
        }
    }
    let n = best.len().max(1) as f64;
    let centroid = best.iter().fold([0.0, 0.0], |c, p| [c[0] + p[0] as f64 / n, c[1] + p[1] as f64 / n]);
    let distance = |p: &[usize; 2]| (p[0] as f64 - centroid[0]).powi(2) + (p[1] as f64 - centroid[1]).powi(2);
    best.into_iter().fold(None, |chosen: Option<[usize; 2]>, p| match chosen {
        Some(c) if distance(&c) <= distance(&p) => Some(c),
        _ => Some(p),
    })
}

/// A person's click: the descriptor at `pixel` of an image (a frame of a prior run, as
/// `salon sim` writes them), named `name`.
pub fn click_on_image(
    describer: &Describer,
    image: &salon_core::image::RgbImage,
    pixel: [usize; 2],
    name: &str,
) -> Result<Label> {
    let descriptor =
        salon_vision::labels::click_descriptor(image, describer.backbone.as_ref(), &describer.codebook, pixel, 2)?;
    Ok(Label { name: name.into(), descriptor, cost: 1.0 })
}

/// The commanded (the actuators' targets) and measured twists `[vx, vy, vz, wx, wy, wz]` of a
/// simulated legged robot, for the velocity-tracking cost: the measured one is what its odometry
/// measured (`Simulator::measured_twist`: noisy, scale-biased), not the true motion.
pub fn tracking_twists(state: &VehicleState, measured: [f64; 3]) -> ([f64; 6], [f64; 6]) {
    (
        [state.speed_actuator, state.lateral_actuator, 0.0, 0.0, 0.0, state.steer_actuator],
        [measured[0], measured[1], 0.0, 0.0, 0.0, measured[2]],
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
    /// Labels clicked before driving (see [`prior_clicks`]).
    pub clicks: &'a [Label],
}

/// The simulator driving itself (a follower on the figure-8), as a [`Source`]: each poll is
/// one of its sensor events, turned into readings. (The closed loop steers the simulator with
/// its planner instead, and turns the events into readings with the same two functions,
/// [`proprioception`] and [`scan_readings`].)
pub struct SimSource<'a> {
    pub sim: Simulator,
    follower: WaypointFollower,
    /// Follower speed as a fraction of the top speed, as a function of time (s).
    speed_fraction: &'a dyn Fn(f64) -> f64,
    steps: usize,
    step: usize,
    /// Events of the last physics step not yet polled.
    pending: std::collections::VecDeque<SensorEvent>,
    velocity_tracking: bool,
    vision_every_scans: usize,
    /// Range scans so far (described or not), and the stamp of the last.
    pub scans: usize,
    pub last_scan_ns: i64,
}

impl<'a> SimSource<'a> {
    /// `drive`'s world and robot, started on the figure-8 (a robot that learns from velocity
    /// tracking gets its twists instead of its IMU).
    pub fn new(drive: &OpenLoopDrive<'a>, velocity_tracking: bool) -> Result<SimSource<'a>> {
        let (world, vehicle, sensors) = crate::scenario::scenario(drive.world, drive.robot, drive.seed)?;
        let first = (drive.speed_fraction)(0.0) * vehicle.max_speed_mps;
        let (start, follower) = crate::scenario::figure_eight_follower(&world, 3.0 * first.max(1.0), first)?;
        let sim = Simulator::new(world, vehicle, sensors, start, drive.seed)?;
        let steps = (drive.duration_s * sim.sensors.imu_rate_hz).round() as usize;
        Ok(SimSource {
            sim,
            follower,
            speed_fraction: drive.speed_fraction,
            steps,
            step: 0,
            pending: Default::default(),
            velocity_tracking,
            vision_every_scans: drive.vision_every_scans.max(1),
            scans: 0,
            last_scan_ns: 0,
        })
    }
}

impl Source for SimSource<'_> {
    fn poll(&mut self, out: &mut Vec<Reading>) -> Result<bool> {
        while self.pending.is_empty() {
            if self.step == self.steps {
                return Ok(false);
            }
            let rate = self.sim.sensors.imu_rate_hz;
            self.follower.speed_mps = (self.speed_fraction)(self.step as f64 / rate) * self.sim.vehicle.max_speed_mps;
            let command = self.follower.command(&self.sim.state, &self.sim.vehicle);
            self.pending.extend(self.sim.advance(&command));
            self.step += 1;
        }
        match self.pending.pop_front() {
            Some(SensorEvent::Imu(imu)) => out.push(proprioception(&self.sim, imu, self.velocity_tracking)),
            Some(SensorEvent::Odometry(o)) => out.push(Reading::Odometry(o)),
            Some(SensorEvent::RangeDue { stamp_ns }) => {
                self.scans += 1;
                self.last_scan_ns = stamp_ns;
                if self.scans.is_multiple_of(self.vision_every_scans) {
                    out.extend(scan_readings(&self.sim, stamp_ns));
                }
            }
            // The simulated robots learn from `az` alone: their shock travel is not fed.
            _ => {}
        }
        Ok(true)
    }
}

/// Runs `drive` with `salon` (whose configuration the caller chose), calling `on_update` after
/// every map update with the time, the update and the simulator. Returns the simulator at the end.
pub fn open_loop_drive(
    drive: &OpenLoopDrive,
    describer: &Describer,
    salon: &mut salon_core::Salon,
    on_update: &mut dyn FnMut(f64, &salon_core::MapUpdate, &Simulator) -> Result<()>,
) -> Result<Simulator> {
    let velocity_tracking = salon.config().roughness_source == RoughnessSource::VelocityTracking;
    let mut source = SimSource::new(drive, velocity_tracking)?;
    for label in drive.clicks {
        salon.add_label(label)?;
    }
    let mut driver = EngineFeed::new(salon, Some(describer), None);
    let (mut readings, mut scans) = (vec![], 0);
    while source.poll(&mut readings)? {
        for r in readings.drain(..) {
            driver.feed(r).map_err(anyhow::Error::msg)?;
        }
        if source.scans > scans {
            scans = source.scans;
            if scans.is_multiple_of(drive.update_every_scans.max(1)) {
                let update = driver.engine.update(source.last_scan_ns)?;
                on_update(source.last_scan_ns as f64 * 1e-9, &update, &source.sim)?;
            }
        }
    }
    Ok(source.sim)
}
