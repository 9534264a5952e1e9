//! The closed loop: a method turns the simulated sensors into a map for the planner,
//! MPPI drives the vehicle on it, and a judge with the ground truth counts laps,
//! safety-driver interventions and undesirable behaviours. The methods are in
//! [`crate::methods`], one file each; all drive with the same MPPI and the same judge.

pub use crate::config::{LoopConfig, SemanticConfig};
use crate::methods::geometry::Geometry;
use crate::methods::offline::OfflineModel;
use crate::methods::oracle::Oracle;
use crate::methods::semantic::Semantic;
use crate::methods::{self, MapMethod, Method, VisionSchedule, VisionStats};
use crate::rivals::Rivals;
use crate::truth::SimTruth;
use anyhow::{bail, Context, Result};
use salon_core::roughness::{RoughnessModel, Sample, SampleHistory, Signal};
use salon_core::{Maps, Salon};
use salon_nav::metrics::{Course, Judge, LapStats, VehicleNow, Verdict};
use salon_nav::motion::PlannerState;
use salon_nav::mppi::{Mppi, MppiConfig};
use salon_nav::nav_map::NavMap;
use salon_pipeline::describe::Describer;
use salon_pipeline::picture::figure::{Ramp, RobotMark};
use salon_pipeline::picture::overlay::camera_overlay;
use salon_pipeline::profile::Profile;
use salon_pipeline::robots::engine_config;
use salon_sim::sim::{SensorEvent, Simulator};
use salon_sim::vehicle::{Command, VehicleState};

/// Everything recorded of one run.
pub struct RunResult {
    pub method: Method,
    pub seed: u64,
    pub laps: Vec<LapStats>,
    /// (x, y, speed) every control step.
    pub path: Vec<[f64; 3]>,
    /// Seconds simulated, and whether every lap was finished.
    pub sim_s: f64,
    pub finished: bool,
    /// Maps kept at the requested times (learned methods): time, maps, the costs at the two
    /// cost speeds.
    pub snapshots: Vec<Snapshot>,
    pub buffer_rows: usize,
    /// Camera frames a seeing method took, and the wall time (s) they cost on this machine
    /// (backbone, projection, fusion): the vision rate it could sustain in real time.
    pub vision: VisionStats,
    /// Every take-over of the safety driver, in order.
    pub interventions: Vec<Intervention>,
}

/// One take-over of the safety driver, and what the method's map said of the point it saved the
/// vehicle from: the benchmark's record of where each method fails.
#[derive(Debug, Clone, PartialEq)]
pub struct Intervention {
    /// The lap it happened in (1 for the first).
    pub lap: usize,
    pub time_s: f64,
    /// The vehicle's position and speed (m/s) when the driver took over.
    pub position: [f64; 2],
    pub speed_mps: f64,
    /// The lethal point the swept footprint reached, its terrain class and what the planner's map
    /// held there; None when the vehicle was stuck (no headway) rather than about to collide.
    pub hit: Option<Hit>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub point: [f64; 2],
    /// The world's class index at `point`.
    pub class: usize,
    /// The planner's map cell over `point` (None before the first map).
    pub map: Option<salon_nav::nav_map::CellValue>,
}

pub struct Snapshot {
    pub time_s: f64,
    pub maps: Maps,
    /// What the camera saw then.
    pub camera: salon_core::image::RgbImage,
    /// The terrain class seen at each pixel of `camera` (the world's class index,
    /// `salon_sim::camera::SKY_CLASS` for the sky): ground truth for the labeler's tests.
    pub camera_classes: Vec<u8>,
    /// The same frame with the costmap drawn onto the ground it sees.
    pub camera_with_costmap: salon_core::image::RgbImage,
    /// The robot in the maps' (odometry) frame, and the path it planned next (none when the run
    /// ended before it planned again).
    pub robot: Option<RobotMark>,
}

/// Hears the time driven, the laps driven (the completed ones and the share of the current one)
/// and the completed laps' statistics, now and then.
pub type ProgressHook<'a> = &'a mut dyn FnMut(f64, f64, &[LapStats]);
/// Called with the engine and its last maps after the last lap (for the risk pictures).
pub type AtEndHook<'a> = &'a mut dyn FnMut(&Salon, &Maps) -> Result<()>;
/// Called with the simulated time at every control step, before the planner plans (the soak
/// holds the loop to real time with it).
pub type ClockHook<'a> = &'a mut dyn FnMut(f64);

/// Hooks for `salon demo` and the soak: maps to keep, a progress report, the clock.
#[derive(Default)]
pub struct Observer<'a> {
    pub snapshot_times_s: Vec<f64>,
    pub progress: Option<ProgressHook<'a>>,
    pub at_end: Option<AtEndHook<'a>>,
    pub clock: Option<ClockHook<'a>>,
}

/// What the methods trained beforehand bring to the loop (a bench trains them once, for every
/// seed): `offline`'s buffer, and the segmenter, roughness lines and geometry samples of
/// `semantic` and `geometry`.
#[derive(Default)]
pub struct Trained {
    pub offline: Option<OfflineModel>,
    pub rivals: Option<Rivals>,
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
    camera_overlay(camera, &intrinsics, maps, &maps.cost, &Ramp::cost(), &to_camera)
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

/// Runs one method for `config.laps` laps of the figure-8 with `robot` (a profile with
/// `[sim]` and `[planner]` sections).
pub fn run(
    config: &LoopConfig,
    robot: &Profile,
    method: Method,
    describer: Option<&Describer>,
    trained: &Trained,
    observer: &mut Observer,
) -> Result<RunResult> {
    let (world, vehicle, mut sensors) = salon_pipeline::scenario::scenario(&config.world, robot, config.seed)?;
    if config.perfect_sensing {
        sensors = sensors.with_exact_odometry();
    }
    let mut planner =
        robot.planner.clone().with_context(|| format!("robot `{}` has no [planner] section", robot.name))?;
    // The true vehicle, as the safety driver and the oracle know it.
    let plant = salon_pipeline::robots::plant_motion_model(&vehicle);
    // The oracle plans with the vehicle's true model and state, and its own objective.
    let knows_true_state = config.perfect_sensing || method == Method::Oracle;
    if knows_true_state {
        planner.speed_lag_s = vehicle.speed_lag_s;
        planner.steer_lag_s = vehicle.steer_lag_s;
    }
    let mut mppi_config = MppiConfig { footprint_m: robot.robot.footprint_m, ..config.mppi.clone() };
    if method == Method::Oracle {
        planner = plant.clone();
        mppi_config.weights = config.oracle.weights.clone();
        mppi_config.speed_limit_at = config.oracle.speed_limit_at;
    }
    let planner_lags = (planner.speed_lag_s, planner.steer_lag_s);
    let (start, _) = salon_pipeline::scenario::figure_eight_follower(&world, 5.0, 1.0)?;
    let course_points =
        salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 1.0);
    let mut sim = Simulator::new(world, vehicle, sensors, start, config.seed)?;
    let truth = SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness);
    let v_max = sim.vehicle.max_speed_mps;
    let cost_speeds = [config.cost_speed_fractions[0] * v_max, config.cost_speed_fractions[1] * v_max];
    // The planner plans with the profile's footprint; the judge checks the simulated vehicle's.
    let footprint = robot.robot.footprint_m;
    let mut mppi = Mppi::new(mppi_config, planner)?;
    let inflation_m = {
        let [nx, ny] = config.mppi.footprint_points;
        let gap = |n: usize, a: f64, b: f64| if n > 1 { (b - a) / (n - 1) as f64 } else { b - a };
        0.5 * gap(nx, footprint[0], footprint[1]).hypot(gap(ny, footprint[2], footprint[3])) + config.inflation_margin_m
    };
    let course = Course::new(course_points)?;
    let mut judge = Judge::new(config.judge.clone(), course, sim.vehicle.footprint_m, plant, [start.x, start.y])?
        .with_budget(robot.salon.maps.r_max);
    let speed_floor = config.speed_floor_mps.min(v_max);
    // Every method maps on the robot's engine grid.
    let (res, map_cells) = crate::methods::grid(&robot.salon.map)?;
    let engine_config = || {
        let describer = describer.context("the learned methods need the describer")?;
        anyhow::Ok((engine_config(robot, describer.residual_max), describer))
    };
    let mut maker: Box<dyn MapMethod + '_> = match method {
        Method::Salon => {
            let (c, describer) = engine_config()?;
            let clicks = config.clicks(robot, describer)?;
            let vision = VisionSchedule::new(config.vision_every_scans, config.vision_latency_s)?;
            Box::new(methods::salon::salon(c, describer, &clicks, vision, config.lethal_cost)?)
        }
        Method::Offline => {
            let (c, describer) = engine_config()?;
            Box::new(methods::offline::offline(c, describer, trained.offline.as_ref(), config)?)
        }
        // The rivals get the robot's R_max, top speed and unknown cell, as SALON does.
        Method::Geometry => {
            let rivals = trained.rivals.as_ref().context("geometry needs its training (rivals::train_rivals)")?;
            let searched = rivals.geometry.search(&config.geometry_base(), robot.salon.maps.r_max, v_max)?;
            let geometry = salon_nav::geometry::GeometryConfig {
                unknown_cost: robot.salon.maps.unknown_cost,
                unknown_speed_mps: robot.salon.maps.unknown_speed_mps.min(v_max),
                ..searched
            };
            Box::new(Geometry::new(res, map_cells, geometry)?)
        }
        Method::Semantic => {
            let rivals = trained.rivals.as_ref().context("semantic needs its training (rivals::train_rivals)")?;
            let describer = describer.context("semantic segments the backbone's features: it needs the describer")?;
            let m = &robot.salon.maps;
            Box::new(Semantic::new(
                res,
                map_cells,
                [start.x, start.y],
                &rivals.semantic,
                &sim.world.config.classes,
                describer,
                config.semantic.clone(),
                salon_nav::nav_map::CellValue::flat(m.unknown_cost, m.unknown_speed_mps.min(v_max)),
                m.r_max,
                v_max,
                VisionSchedule::new(config.vision_every_scans, config.vision_latency_s)?,
            )?)
        }
        Method::Oracle => {
            Box::new(Oracle::new(&truth, res, &config.oracle, robot.salon.maps.r_max, v_max, config.speed_floor_mps)?)
        }
    };
    let roughness_model = RoughnessModel::new(robot.salon.roughness.clone())?;
    let mut imu_history = SampleHistory::new(roughness_model.config());
    let hop_ns = (roughness_model.config().hop_s * 1e9).round() as i64;
    let mut next_roughness_ns = (roughness_model.config().window_s * 1e9).round() as i64;
    let rate = sim.sensors.imu_rate_hz;
    let control_every = (config.control_period_s * rate).round().max(1.0) as u64;
    let map_every = (config.map_period_s * rate).round().max(1.0) as u64;
    let mut nav_map: Option<NavMap> = None;
    let mut command = Command::default();
    let mut path = vec![];
    let mut snapshots = vec![];
    let mut pending_snapshots: Vec<f64> = observer.snapshot_times_s.clone();
    let mut progress_mark: Option<(f64, f64)> = None;
    let mut interventions = vec![];
    let mut step: u64 = 0;
    let mut lap_started_s = 0.0;
    let mut last_maps: Option<Maps> = None;
    // What the planner knows of its actuators: the measured speed (odometry), and the steering and
    // sideways speed from its own lag model run on the commands it sent.
    let mut measured_speed = 0.0;
    let mut believed = Command::default();
    let finished = loop {
        let t = step as f64 / rate;
        if judge.laps().len() >= config.laps {
            break true;
        }
        if t - lap_started_s > config.max_lap_s || t >= config.max_total_s {
            break false;
        }
        let events = sim.advance(&command);
        step += 1;
        let now_ns = sim.stamp_ns();
        let t = now_ns as f64 * 1e-9;
        for e in events {
            match e {
                SensorEvent::Imu(imu) => {
                    imu_history.push(Signal::Az, Sample { stamp_ns: imu.stamp_ns, value: imu.accel_mps2[2] })?;
                    maker.on_imu(&sim, imu)?;
                }
                SensorEvent::Odometry(o) => {
                    measured_speed = o.linear_velocity_mps[0];
                    maker.on_odometry(o)?
                }
                SensorEvent::RangeDue { stamp_ns } => maker.on_scan(&sim, stamp_ns)?,
                _ => {}
            }
        }
        while now_ns >= next_roughness_ns {
            if let Ok(w) = imu_history.window(roughness_model.config(), next_roughness_ns) {
                judge.record_roughness(roughness_model.roughness(&w)?);
            }
            next_roughness_ns += hop_ns;
        }
        if step.is_multiple_of(map_every) || nav_map.is_none() {
            let (mut map, maps) = maker.build_map(&sim, now_ns, cost_speeds)?;
            map.inflate_lethal(inflation_m);
            map.floor_speed_limits(speed_floor);
            nav_map = Some(map);
            if let Some(maps) = maps {
                if pending_snapshots.first().is_some_and(|&s| t + 1e-9 >= s) {
                    pending_snapshots.remove(0);
                    let (camera, camera_classes) = sim.render_camera_with_classes();
                    let camera_with_costmap = costmap_on_camera(&sim, &camera, &maps);
                    snapshots.push(Snapshot {
                        time_s: t,
                        maps: maps.clone(),
                        camera,
                        camera_classes,
                        camera_with_costmap,
                        robot: None,
                    });
                }
                last_maps = Some(maps);
            }
        }
        if !step.is_multiple_of(control_every) {
            continue;
        }
        if let Some(clock) = observer.clock.as_mut() {
            clock(t);
        }
        let s = &sim.state;
        path.push([s.x, s.y, s.vx.hypot(s.vy)]);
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
            lap_started_s = t;
        }
        // A vehicle that makes no headway also needs the safety driver.
        let (since, progress_then) = *progress_mark.get_or_insert((t, judge.progress_m()));
        if judge.progress_m() - progress_then >= config.stuck_progress_m {
            progress_mark = Some((t, judge.progress_m()));
        } else if t - since > config.stuck_s && verdict == Verdict::Continue {
            verdict = judge.take_over(&truth.on(&sim.world));
            stuck = true;
        }
        if verdict != Verdict::Continue {
            progress_mark = None;
        }
        if let Verdict::Intervene { position, yaw } = verdict {
            let hit = if stuck { None } else { judge.last_hit() };
            let hit = hit.map(|point| {
                // The map is in the odometry frame, the hit in the world's.
                let in_odometry = sim.world_from_odometry().inverse().apply([point[0], point[1], 0.0]);
                Hit {
                    point,
                    class: sim.world.class_at(point[0], point[1]),
                    map: nav_map.as_ref().map(|m| m.value_at(in_odometry[0], in_odometry[1])),
                }
            });
            interventions.push(Intervention {
                lap: judge.laps().len() + 1,
                time_s: t,
                position: [s.x, s.y],
                speed_mps: speed.abs(),
                hit,
            });
            sim.state = VehicleState::at(position[0], position[1], yaw);
            mppi.reset(0.0);
            command = Command::default();
            (believed, measured_speed) = (Command::default(), 0.0);
            continue;
        }
        let follow =
            |state: f64, target: f64, tau: f64| state + (target - state) * (config.control_period_s / tau).min(1.0);
        believed.steer = follow(believed.steer, command.steer, planner_lags.1);
        believed.lateral_mps = follow(believed.lateral_mps, command.lateral_mps, planner_lags.0);
        // The planner plans in the odometry's frame, where the maps are, from where the odometry
        // puts the robot; the waypoint is given relative to the robot, as GPS waypoints are.
        let target = judge.next_waypoint(config.waypoint_spacing_m, config.waypoint_reached_m);
        let target = sim.world_from_odometry().inverse().apply([target[0], target[1], 0.0]);
        let (speed, steer, lateral) = if knows_true_state {
            (s.speed_actuator, s.steer_actuator, s.lateral_actuator)
        } else {
            (measured_speed, believed.steer, believed.lateral_mps)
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
        let map = nav_map.as_ref().context("no map yet")?;
        let plan = mppi.plan(&state, map, [target[0], target[1]]);
        if let Some(snapshot) = snapshots.last_mut().filter(|s| s.robot.is_none()) {
            snapshot.robot = Some(RobotMark {
                pose: [x, y, yaw],
                footprint_m: sim.vehicle.footprint_m,
                path: planned_path(&mppi, state, &plan.control),
            });
        }
        command = Command {
            speed_mps: plan.control[0] as f64,
            steer: plan.control[1] as f64,
            lateral_mps: plan.control[2] as f64,
        };
        if let Some(report) = observer.progress.as_mut() {
            if step.is_multiple_of(control_every * 50) {
                let done = judge.laps().len() as f64;
                let driven = judge.progress_m() / judge.course().length_m();
                report(t, driven.clamp(done, done + 0.99), judge.laps());
            }
        }
    };
    let buffer_rows = match maker.engine() {
        Some(engine) => {
            if let (Some(hook), Some(maps)) = (observer.at_end.as_mut(), last_maps.as_ref()) {
                hook(engine, maps)?;
            }
            engine.buffer().data_count()
        }
        None => 0,
    };
    Ok(RunResult {
        method,
        seed: config.seed,
        laps: judge.laps().to_vec(),
        path,
        sim_s: step as f64 / rate,
        finished,
        snapshots,
        buffer_rows,
        vision: maker.vision_stats(),
        interventions,
    })
}

/// Checks a method list against what the caller prepared.
pub fn check_inputs(methods: &[Method], describer: Option<&Describer>, trained: &Trained) -> Result<()> {
    for m in methods {
        match m {
            Method::Salon | Method::Offline | Method::Semantic if describer.is_none() => {
                bail!("method {} needs the describer", m.name())
            }
            Method::Offline if trained.offline.is_none() => bail!("method offline needs its trained buffer"),
            Method::Semantic | Method::Geometry if trained.rivals.is_none() => {
                bail!("method {} needs its training on other worlds", m.name())
            }
            _ => {}
        }
    }
    Ok(())
}
