//! The closed loop's stages, in the order a run takes them: the scene, the planner and the
//! judge are set up once; then every simulator step senses, remaps when due, and at every
//! control step judges and plans. [`super::run`] strings them together.

use super::{Hit, Intervention, Observer, Snapshot};
use crate::config::LoopConfig;
use crate::methods::{MapMethod, TruePlanner};
use crate::truth::SimTruth;
use anyhow::{Context, Result};
use salon_core::roughness::{RoughnessModel, Sample, SampleHistory, Signal};
use salon_core::Maps;
use salon_nav::metrics::{Course, Judge, VehicleNow, Verdict};
use salon_nav::motion::{MotionModel, PlannerState};
use salon_nav::mppi::{Mppi, MppiConfig};
use salon_nav::nav_map::NavMap;
use salon_pipeline::picture::figure::{Ramp, RobotMark};
use salon_pipeline::picture::overlay::camera_overlay;
use salon_pipeline::profile::Profile;
use salon_sim::sim::{SensorEvent, Simulator};
use salon_sim::vehicle::{Command, VehicleState};

/// The world a run drives in (the simulator, where it starts, the course it laps, the
/// vehicle's true model) and its truth. The caller makes it ([`Scene::new`]) and hands it to
/// [`super::run`], which drives in it: the loop does not know how worlds are made.
pub struct Scene {
    pub(super) sim: Simulator,
    pub(super) truth: SimTruth,
    pub(super) start: VehicleState,
    pub(super) plant: MotionModel,
    pub(super) course_points: Vec<[f64; 2]>,
}

impl Scene {
    /// Stage 1: the world of `config.world` at the run's seed, the robot's vehicle and sensors in
    /// it (perfect sensors if `config.perfect_sensing`).
    pub fn new(config: &LoopConfig, robot: &Profile) -> Result<Scene> {
        let salon_pipeline::scenario::LapScene { sim, start, course_points, plant } =
            salon_pipeline::scenario::lap_scene(&config.world, robot, config.seed, config.perfect_sensing)?;
        let truth = SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness);
        Ok(Scene { sim, truth, start, plant, course_points })
    }
}

/// The planner and what it knows of the vehicle.
pub(super) struct Planner {
    pub mppi: Mppi,
    /// The lags (speed, steering) it models the actuators with.
    pub lags: (f64, f64),
    /// Whether it is fed the vehicle's true actuator state rather than its own estimate.
    pub knows_true_state: bool,
    /// Lethal cells are grown by this much (m): the gap between the footprint's sample points.
    pub inflation_m: f64,
}

/// Stage 2: MPPI with the robot's planner model, or with the vehicle's true one when the method
/// asks for it (the oracle) or the run senses perfectly.
pub(super) fn planner(
    config: &LoopConfig,
    robot: &Profile,
    scene: &Scene,
    true_planner: Option<TruePlanner>,
) -> Result<Planner> {
    let mut model =
        robot.planner.clone().with_context(|| format!("robot `{}` has no [planner] section", robot.name))?;
    let knows_true_state = config.perfect_sensing || true_planner.is_some();
    if knows_true_state {
        model.speed_lag_s = scene.sim.vehicle.speed_lag_s;
        model.steer_lag_s = scene.sim.vehicle.steer_lag_s;
    }
    let mut mppi_config = MppiConfig { footprint_m: robot.robot.footprint_m, ..config.mppi.clone() };
    if let Some(own) = true_planner {
        model = scene.plant.clone();
        mppi_config.weights = own.weights;
        mppi_config.speed_limit_at = own.speed_limit_at;
    }
    let lags = (model.speed_lag_s, model.steer_lag_s);
    let footprint = robot.robot.footprint_m;
    let [nx, ny] = config.mppi.footprint_points;
    let gap = |n: usize, a: f64, b: f64| if n > 1 { (b - a) / (n - 1) as f64 } else { b - a };
    let inflation_m = 0.5 * gap(nx, footprint[0], footprint[1]).hypot(gap(ny, footprint[2], footprint[3]))
        + config.inflation_margin_m;
    Ok(Planner { mppi: Mppi::new(mppi_config, model)?, lags, knows_true_state, inflation_m })
}

/// Stage 3: the safety driver and lap judge on the course, with the robot's roughness budget.
pub(super) fn judge(config: &LoopConfig, robot: &Profile, scene: &Scene) -> Result<Judge> {
    let course = Course::new(scene.course_points.clone())?;
    let start = [scene.start.x, scene.start.y];
    Ok(Judge::new(config.judge.clone(), course, scene.sim.vehicle.footprint_m, scene.plant.clone(), start)?
        .with_budget(robot.salon.maps.r_max))
}

/// The loop's own settings the judging and planning stages read at every control step, copied
/// from [`LoopConfig`] when the drive starts.
struct DriveSettings {
    control_period_s: f64,
    waypoint_spacing_m: f64,
    waypoint_reached_m: f64,
    stuck_progress_m: f64,
    stuck_s: f64,
}

/// What the loop carries from one step to the next.
pub(super) struct Drive {
    settings: DriveSettings,
    roughness_model: RoughnessModel,
    imu_history: SampleHistory,
    hop_ns: i64,
    next_roughness_ns: i64,
    pub rate_hz: f64,
    pub control_every: u64,
    map_every: u64,
    pub step: u64,
    pub nav_map: Option<NavMap>,
    pub command: Command,
    /// (x, y, speed) every control step.
    pub path: Vec<[f64; 3]>,
    pub snapshots: Vec<Snapshot>,
    pending_snapshots: Vec<f64>,
    progress_mark: Option<(f64, f64)>,
    pub interventions: Vec<Intervention>,
    pub lap_started_s: f64,
    pub last_maps: Option<Maps>,
    /// What the planner knows of its actuators: the measured speed (odometry), and the steering
    /// and sideways speed from its own lag model run on the commands it sent.
    measured_speed: f64,
    believed: Command,
    /// The next waypoint on the course (world frame), as the judge gave it at this control step.
    waypoint: [f64; 2],
    /// Whether each map update is made into a view for the observer's viewer, and the one made
    /// at the last update, waiting for the planner's path.
    viewing: bool,
    pub view: Option<View>,
}

/// One map update for a viewer: what [`salon_pipeline::view::ViewFrame`] shows, owned until the
/// planner has planned on the maps.
pub struct View {
    pub time_s: f64,
    pub maps: Maps,
    pub camera_with_costmap: salon_core::image::RgbImage,
    /// The range scan in the odometry's frame (the maps').
    pub points_m: Vec<[f64; 3]>,
    pub robot: Option<RobotMark>,
}

impl Drive {
    pub fn new(config: &LoopConfig, robot: &Profile, sim: &Simulator, observer: &Observer) -> Result<Drive> {
        let roughness_model = RoughnessModel::new(robot.salon.roughness.clone())?;
        let imu_history = SampleHistory::new(roughness_model.config());
        let hop_ns = (roughness_model.config().hop_s * 1e9).round() as i64;
        let next_roughness_ns = (roughness_model.config().window_s * 1e9).round() as i64;
        let rate_hz = sim.sensors.imu_rate_hz;
        let settings = DriveSettings {
            control_period_s: config.control_period_s,
            waypoint_spacing_m: config.waypoint_spacing_m,
            waypoint_reached_m: config.waypoint_reached_m,
            stuck_progress_m: config.stuck_progress_m,
            stuck_s: config.stuck_s,
        };
        Ok(Drive {
            settings,
            roughness_model,
            imu_history,
            hop_ns,
            next_roughness_ns,
            rate_hz,
            control_every: (config.control_period_s * rate_hz).round().max(1.0) as u64,
            map_every: (config.map_period_s * rate_hz).round().max(1.0) as u64,
            step: 0,
            nav_map: None,
            command: Command::default(),
            path: vec![],
            snapshots: vec![],
            pending_snapshots: observer.snapshot_times_s.clone(),
            progress_mark: None,
            interventions: vec![],
            lap_started_s: 0.0,
            last_maps: None,
            measured_speed: 0.0,
            believed: Command::default(),
            waypoint: [0.0; 2],
            viewing: observer.viewer.is_some(),
            view: None,
        })
    }

    /// Stage 4, every simulator step: the simulator advances under the last command, the method
    /// hears its sensors, and the judge the roughness felt.
    pub fn sense(&mut self, sim: &mut Simulator, maker: &mut dyn MapMethod, judge: &mut Judge) -> Result<()> {
        let events = sim.advance(&self.command);
        self.step += 1;
        for e in events {
            match e {
                SensorEvent::Imu(imu) => {
                    let sample = Sample { stamp_ns: imu.stamp_ns, value: imu.accel_mps2[2] };
                    self.imu_history.push(Signal::Az, sample)?;
                    maker.on_imu(sim, imu)?;
                }
                SensorEvent::Odometry(o) => {
                    self.measured_speed = o.linear_velocity_mps[0];
                    maker.on_odometry(o)?
                }
                SensorEvent::RangeDue { stamp_ns } => maker.on_scan(sim, stamp_ns)?,
                _ => {}
            }
        }
        let now_ns = sim.stamp_ns();
        while now_ns >= self.next_roughness_ns {
            if let Ok(w) = self.imu_history.window(self.roughness_model.config(), self.next_roughness_ns) {
                judge.record_roughness(self.roughness_model.roughness(&w)?);
            }
            self.next_roughness_ns += self.hop_ns;
        }
        Ok(())
    }

    /// Stage 5, when a map is due: the method's map for the planner (lethal cells grown, the
    /// speed floor applied), and the engine's maps kept at the observer's times.
    pub fn remap(&mut self, sim: &Simulator, maker: &mut dyn MapMethod, remap: &Remap) -> Result<()> {
        if !(self.step.is_multiple_of(self.map_every) || self.nav_map.is_none()) {
            return Ok(());
        }
        let now_ns = sim.stamp_ns();
        let t = now_ns as f64 * 1e-9;
        let (mut map, maps) = maker.build_map(sim, now_ns, remap.cost_speeds)?;
        map.inflate_lethal(remap.inflation_m);
        map.floor_speed_limits(remap.speed_floor_mps);
        self.nav_map = Some(map);
        if let Some(maps) = maps {
            if self.pending_snapshots.first().is_some_and(|&s| t + 1e-9 >= s) {
                self.pending_snapshots.remove(0);
                let (camera, camera_classes) = sim.render_camera_with_classes();
                let camera_with_costmap = costmap_on_camera(sim, &camera, &maps);
                let maps = maps.clone();
                self.snapshots.push(Snapshot {
                    time_s: t,
                    maps,
                    camera,
                    camera_classes,
                    camera_with_costmap,
                    robot: None,
                });
            }
            if self.viewing {
                let camera = sim.render_camera();
                let (points, robot_from_sensor) = sim.range_scan();
                let odometry_from_sensor = sim.odometry_pose().compose(&robot_from_sensor);
                self.view = Some(View {
                    time_s: t,
                    camera_with_costmap: costmap_on_camera(sim, &camera, &maps),
                    points_m: points.iter().map(|p| odometry_from_sensor.apply(p.map(f64::from))).collect(),
                    maps: maps.clone(),
                    robot: None,
                });
            }
            self.last_maps = Some(maps);
        }
        Ok(())
    }

    /// Stage 6, every control step: the judge's verdict on the vehicle now, a take-over when it
    /// is about to hit something lethal or has made no headway, and otherwise the next waypoint
    /// the course gives the planner. Whether the driver took over.
    pub fn judge(&mut self, sim: &mut Simulator, truth: &SimTruth, judge: &mut Judge, mppi: &mut Mppi) -> bool {
        let t = sim.stamp_ns() as f64 * 1e-9;
        let s = &sim.state;
        self.path.push([s.x, s.y, s.vx.hypot(s.vy)]);
        let laps_before = judge.laps().len();
        let speed = s.vx.signum() * s.vx.hypot(s.vy);
        let now = VehicleNow {
            position: [s.x, s.y],
            yaw: s.yaw,
            speed_mps: speed,
            yaw_rate_rps: s.yaw_rate,
            steer: s.steer_actuator,
            lateral_mps: s.lateral_actuator,
        };
        let mut verdict = judge.step(&truth.on(&sim.world), t, &now);
        let mut stuck = false;
        if judge.laps().len() > laps_before {
            self.lap_started_s = t;
        }
        // A vehicle that makes no headway also needs the safety driver.
        let (since, progress_then) = *self.progress_mark.get_or_insert((t, judge.progress_m()));
        if judge.progress_m() - progress_then >= self.settings.stuck_progress_m {
            self.progress_mark = Some((t, judge.progress_m()));
        } else if t - since > self.settings.stuck_s && verdict == Verdict::Continue {
            verdict = judge.take_over(&truth.on(&sim.world));
            stuck = true;
        }
        if verdict != Verdict::Continue {
            self.progress_mark = None;
        }
        let Verdict::Intervene { position, yaw } = verdict else {
            self.waypoint = judge.next_waypoint(self.settings.waypoint_spacing_m, self.settings.waypoint_reached_m);
            return false;
        };
        let hit = if stuck { None } else { judge.last_hit() };
        let hit = hit.map(|point| {
            // The map is in the odometry frame, the hit in the world's.
            let in_odometry = sim.world_from_odometry().inverse().apply([point[0], point[1], 0.0]);
            let map = self.nav_map.as_ref().map(|m| m.value_at(in_odometry[0], in_odometry[1]));
            Hit { point, class: sim.world.class_at(point[0], point[1]), map }
        });
        let (lap, position_then) = (judge.laps().len() + 1, [s.x, s.y]);
        self.interventions.push(Intervention { lap, time_s: t, position: position_then, speed_mps: speed.abs(), hit });
        sim.state = VehicleState::at(position[0], position[1], yaw);
        mppi.reset(0.0);
        self.command = Command::default();
        (self.believed, self.measured_speed) = (Command::default(), 0.0);
        true
    }

    /// Stage 7, every control step the driver let pass: MPPI plans in the odometry's frame, where
    /// the maps are, from where the odometry puts the robot, towards the judge's next waypoint
    /// given relative to the robot (as GPS waypoints are).
    pub fn plan(&mut self, sim: &Simulator, planner: &mut Planner) -> Result<()> {
        let follow = |state: f64, target: f64, tau: f64| {
            state + (target - state) * (self.settings.control_period_s / tau).min(1.0)
        };
        self.believed.steer = follow(self.believed.steer, self.command.steer, planner.lags.1);
        self.believed.lateral_mps = follow(self.believed.lateral_mps, self.command.lateral_mps, planner.lags.0);
        let target = sim.world_from_odometry().inverse().apply([self.waypoint[0], self.waypoint[1], 0.0]);
        let s = &sim.state;
        let (speed, steer, lateral) = if planner.knows_true_state {
            (s.speed_actuator, s.steer_actuator, s.lateral_actuator)
        } else {
            (self.measured_speed, self.believed.steer, self.believed.lateral_mps)
        };
        let [x, y, yaw] = sim.odometry_planar();
        let state = PlannerState {
            x: x as f32,
            y: y as f32,
            yaw: yaw as f32,
            speed: speed as f32,
            steer: steer as f32,
            lateral: lateral as f32,
        };
        let map = self.nav_map.as_ref().context("no map yet")?;
        let plan = planner.mppi.plan(&state, map, [target[0], target[1]]);
        let mark = || RobotMark {
            pose: [x, y, yaw],
            footprint_m: sim.vehicle.footprint_m,
            path: planned_path(&planner.mppi, state, &plan.control),
        };
        if let Some(snapshot) = self.snapshots.last_mut().filter(|s| s.robot.is_none()) {
            snapshot.robot = Some(mark());
        }
        if let Some(view) = self.view.as_mut().filter(|v| v.robot.is_none()) {
            view.robot = Some(mark());
        }
        let [speed_mps, steer, lateral_mps] = plan.control.map(|c| c as f64);
        self.command = Command { speed_mps, steer, lateral_mps };
        Ok(())
    }

    /// Stage 8, after planning: the observer's viewer shown the last map update with the path
    /// planned on it, and its progress hook told the laps driven every 50 control steps.
    pub fn observe(&mut self, observer: &mut Observer, judge: &Judge, t: f64, max_speed_mps: f64) -> Result<()> {
        if let (Some(viewer), Some(view)) = (observer.viewer.as_mut(), self.view.take_if(|v| v.robot.is_some())) {
            viewer.show(&salon_pipeline::view::ViewFrame {
                time_s: view.time_s,
                maps: &view.maps,
                camera_with_costmap: Some(&view.camera_with_costmap),
                points_m: &view.points_m,
                robot: view.robot.as_ref(),
                max_speed_mps,
            })?;
        }
        match observer.progress.as_mut() {
            Some(report) if self.step.is_multiple_of(self.control_every * 50) => {
                let (done, driven) = (judge.laps().len() as f64, judge.progress_m() / judge.course().length_m());
                report(t, driven.clamp(done, done + 0.99), judge.laps());
            }
            _ => {}
        }
        Ok(())
    }
}

/// What every remap applies to the method's map.
pub(super) struct Remap {
    /// The two speeds the planner's costs are taken at (m/s).
    pub cost_speeds: [f64; 2],
    pub inflation_m: f64,
    pub speed_floor_mps: f64,
}

/// `camera` (the simulator's frame now) with `maps`' costmap on the ground it sees: cells from
/// the odometry's frame into the world, onto the terrain's surface, into the camera.
fn costmap_on_camera(
    sim: &Simulator,
    camera: &salon_core::image::RgbImage,
    maps: &Maps,
) -> salon_core::image::RgbImage {
    let world_from_odometry = sim.world_from_odometry();
    let camera_from_world = sim.world_from_camera().inverse();
    let to_camera = |p: [f64; 2]| {
        let w = world_from_odometry.apply([p[0], p[1], 0.0]);
        camera_from_world.apply([w[0], w[1], sim.world.ground_height(w[0], w[1])])
    };
    let intrinsics = sim.sensors.camera.intrinsics();
    camera_overlay(camera, &intrinsics, maps, maps.cost(), &Ramp::cost(), &to_camera)
}

/// Where the planner means to go: `state` stepped with the control it applies now, then with
/// the rest of its nominal sequence (which `plan` has shifted by one step).
fn planned_path(mppi: &Mppi, mut state: PlannerState, now: &salon_nav::motion::Control) -> Vec<[f64; 2]> {
    let dt = mppi.config().dt_s;
    let mut path = vec![[state.x as f64, state.y as f64]];
    let nominal = mppi.nominal();
    for u in std::iter::once(now).chain(nominal.iter().take(nominal.len().saturating_sub(1))) {
        mppi.model().step(&mut state, u, dt);
        path.push([state.x as f64, state.y as f64]);
    }
    path
}
