//! The closed loop: a method turns the simulated sensors into a map for the
//! planner, MPPI drives the vehicle on it, and a judge with the ground truth
//! counts laps, safety-driver interventions and undesirable behaviours.
//!
//! Methods (all drive with the same MPPI and the same judge):
//! * `salon`: starts with an empty buffer and one click on a tree, and learns online;
//! * `geometry`: slope, step height and planarity of the lidar height map;
//! * `semantic`: the true class seen in the camera, with blob-wise confusions, through
//!   hand-tuned cost and speed tables (the stand-in for GANav);
//! * `offline`: SALON's GPs trained beforehand on other worlds, then frozen (the stand-in
//!   for Velociraptor and HDIF);
//! * `oracle`: the true roughness at every speed, everywhere (an upper bound).

use crate::pipeline::{sim_roughness, Vision};
use anyhow::{bail, Context, Result};
use salon_core::buffer::ExperienceBuffer;
use salon_core::grid_map::GridMap;
use salon_core::roughness::{RoughnessModel, Sample, SampleHistory, Signal};
use salon_core::{Maps, Salon};
use salon_nav::geometry::{GeometryConfig, HeightMap};
use salon_nav::metrics::{Course, GroundTruth, Judge, JudgeConfig, LapStats, Verdict};
use salon_nav::motion::{MotionKind, MotionModel, PlannerState};
use salon_nav::mppi::{Mppi, MppiConfig};
use salon_nav::nav_map::{CellValue, NavMap};
use salon_sim::sim::{SensorEvent, Simulator};
use salon_sim::vehicle::{Command, VehicleConfig, VehicleKind, VehicleState};
use salon_sim::world::World;
use salon_vision::camera::Pinhole;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Salon,
    Geometry,
    Semantic,
    Offline,
    Oracle,
}

impl Method {
    pub const ALL: [Method; 5] = [Method::Geometry, Method::Semantic, Method::Offline, Method::Salon, Method::Oracle];

    pub fn name(self) -> &'static str {
        match self {
            Method::Salon => "salon",
            Method::Geometry => "geometry",
            Method::Semantic => "semantic",
            Method::Offline => "offline",
            Method::Oracle => "oracle",
        }
    }

    /// `all` or a comma-separated list of method names.
    pub fn parse_list(text: &str) -> Result<Vec<Method>> {
        if text == "all" {
            return Ok(Method::ALL.to_vec());
        }
        text.split(',')
            .map(|name| {
                Method::ALL.into_iter().find(|m| m.name() == name.trim()).with_context(|| {
                    format!("unknown method `{name}` (known: salon, geometry, semantic, offline, oracle, all)")
                })
            })
            .collect()
    }
}

/// Settings of one closed-loop run. Every constant of the loop is here; all but the run's
/// identity (world, vehicle, seed, laps, time limit) can be set from a TOML file
/// (`salon demo --nav-config FILE`; `salon config --nav` prints the defaults).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    #[serde(skip)]
    pub world: String,
    #[serde(skip)]
    pub vehicle: Option<String>,
    #[serde(skip)]
    pub seed: u64,
    #[serde(skip)]
    pub laps: usize,
    /// The tolerated roughness for the speedmaps (and the oracle's speed limits).
    pub r_max: f64,
    /// A lap not finished in this many seconds ends the run.
    pub max_lap_s: f64,
    /// The run ends after this much driving in any case (s).
    #[serde(skip)]
    pub max_total_s: f64,
    /// Maps are rebuilt this often (s); the planner runs every `control_period_s`.
    pub map_period_s: f64,
    pub control_period_s: f64,
    /// Camera frames are described on every n-th range scan (the rest of the scans are dropped
    /// by the learned methods, as a slower perception thread would).
    pub vision_every_scans: usize,
    /// The planner's target lies this many seconds at top speed ahead on the course
    /// (at least `min_lookahead_m`).
    pub lookahead_s: f64,
    pub min_lookahead_m: f64,
    /// Cost speeds of the planner's map, as fractions of the top speed.
    pub cost_speed_fractions: [f64; 2],
    /// A learned cell whose low-speed cost reaches this is lethal for the planner.
    pub lethal_cost: f64,
    /// Lethal cells are inflated by half the diagonal between neighbouring footprint points
    /// plus this margin (m), so that no obstacle slips between the points.
    pub inflation_margin_m: f64,
    /// The safety driver also takes over when the vehicle has made less than `stuck_progress_m`
    /// of course progress in the last `stuck_s` seconds.
    pub stuck_progress_m: f64,
    pub stuck_s: f64,
    pub mppi: MppiConfig,
    pub judge: JudgeConfig,
    pub geometry: GeometryConfig,
    pub semantic: SemanticConfig,
    /// Codebook size of the learned methods.
    pub k: usize,
    /// Data rows of the learned methods' experience buffer (the reference: 400).
    pub buffer_capacity: usize,
    /// Seed of the world the prior codebook is fitted on.
    pub prior_seed: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig::new("offroad", 0, 5)
    }
}

impl LoopConfig {
    /// Reads the tunable part from TOML; an unknown key is refused with its name and line.
    pub fn parse_toml(text: &str, origin: &str) -> Result<LoopConfig> {
        let config: LoopConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        config.mppi.validate().with_context(|| origin.to_string())?;
        config.judge.validate().with_context(|| origin.to_string())?;
        config.geometry.validate().with_context(|| origin.to_string())?;
        anyhow::ensure!(config.r_max > 0.0, "{origin}: r_max must be positive");
        anyhow::ensure!(
            config.map_period_s > 0.0 && config.control_period_s > 0.0,
            "{origin}: periods must be positive"
        );
        anyhow::ensure!(config.k >= 2, "{origin}: k must be at least 2");
        anyhow::ensure!(config.buffer_capacity >= 1, "{origin}: buffer_capacity must be at least 1");
        Ok(config)
    }

    /// The defaults, or the file's settings.
    pub fn load(path: Option<&std::path::Path>) -> Result<LoopConfig> {
        match path {
            None => Ok(LoopConfig::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
                LoopConfig::parse_toml(&text, &p.display().to_string())
            }
        }
    }

    /// This configuration for another run.
    pub fn for_run(&self, world: &str, vehicle: Option<&str>, seed: u64, laps: usize) -> LoopConfig {
        LoopConfig { world: world.to_string(), vehicle: vehicle.map(str::to_string), seed, laps, ..self.clone() }
    }

    pub fn new(world: &str, seed: u64, laps: usize) -> LoopConfig {
        LoopConfig {
            world: world.to_string(),
            vehicle: None,
            seed,
            laps,
            r_max: 0.3,
            max_lap_s: 400.0,
            max_total_s: f64::INFINITY,
            map_period_s: 1.0,
            control_period_s: 0.1,
            vision_every_scans: 2,
            lookahead_s: 2.0,
            min_lookahead_m: 4.0,
            cost_speed_fractions: [0.3, 0.8],
            lethal_cost: 0.95,
            inflation_margin_m: 0.5,
            stuck_progress_m: 2.0,
            stuck_s: 10.0,
            mppi: MppiConfig::default(),
            judge: JudgeConfig::default(),
            geometry: GeometryConfig::default(),
            semantic: SemanticConfig::default(),
            k: 8,
            buffer_capacity: 400,
            prior_seed: 1000,
        }
    }
}

/// The stand-in for a semantic segmentation network (GANav): the true class of what the camera
/// sees, wrong on whole blobs at a fixed rate, mapped through hand-tuned tables.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SemanticConfig {
    /// Fraction of blobs given a wrong class.
    pub confusion_rate: f64,
    /// Side of a confusion blob (m).
    pub blob_m: f64,
    /// (class name, cost, speed limit m/s): the hand-tuned tables. Lethal classes are lethal.
    pub table: Vec<(String, f64, f64)>,
    /// Cost and speed of a class missing from the table.
    pub default_cost: f64,
    pub default_speed_mps: f64,
}

impl Default for SemanticConfig {
    fn default() -> Self {
        let t = |n: &str, c: f64, s: f64| (n.to_string(), c, s);
        SemanticConfig {
            confusion_rate: 0.1,
            blob_m: 2.0,
            // A segmenter sees shape and colour, not vibration: gravel passes for trail.
            table: vec![
                t("trail", 0.1, 6.0),
                t("short_grass", 0.2, 5.0),
                t("tall_vegetation", 0.6, 2.5),
                t("rough_gravel", 0.25, 5.0),
                t("mud", 0.35, 3.5),
                t("sidewalk", 0.1, 1.5),
                t("cobblestone", 0.3, 1.2),
                t("grass", 0.3, 1.0),
                t("dirt_path", 0.15, 1.5),
                t("gravel", 0.3, 1.2),
                t("pavement", 0.1, 1.5),
            ],
            default_cost: 0.3,
            default_speed_mps: 3.0,
        }
    }
}

/// The simulator's ground truth for the judge and the oracle: true roughness per class,
/// tabulated over speed, with the same roughness signal the vehicle measures. It holds no
/// reference to the world, so it is built once per world; [`SimTruth::on`] pairs it with one.
pub struct SimTruth {
    speed_step: f64,
    /// `[class][speed index]`.
    table: Vec<Vec<f64>>,
}

impl SimTruth {
    pub fn new(world: &World, vehicle: &VehicleConfig) -> SimTruth {
        let roughness = sim_roughness();
        let speed_step = vehicle.max_speed_mps / 40.0;
        let table = (0..world.config.classes.len())
            .map(|c| {
                (0..=41)
                    .map(|i| salon_sim::sim::expected_roughness(world, vehicle, c, i as f64 * speed_step, &roughness))
                    .collect()
            })
            .collect();
        SimTruth { speed_step, table }
    }

    /// The truth about `world` (the one the table was built from), for the judge.
    pub fn on<'a>(&'a self, world: &'a World) -> WorldTruth<'a> {
        WorldTruth { truth: self, world }
    }

    pub fn class_roughness(&self, class: usize, speed_mps: f64) -> f64 {
        let row = &self.table[class];
        let u = (speed_mps.max(0.0) / self.speed_step).min((row.len() - 1) as f64);
        let i = (u.floor() as usize).min(row.len() - 2);
        let f = u - i as f64;
        row[i] + (row[i + 1] - row[i]) * f
    }

    /// The fastest tabulated speed at which a class stays within `r_max`.
    pub fn class_speed_limit(&self, class: usize, r_max: f64) -> f64 {
        let row = &self.table[class];
        let mut best = 0.0;
        for (i, &r) in row.iter().enumerate().take(41) {
            if r <= r_max {
                best = i as f64 * self.speed_step;
            } else {
                break;
            }
        }
        best
    }
}

/// [`SimTruth`] with its world: what the judge asks of a point.
pub struct WorldTruth<'a> {
    truth: &'a SimTruth,
    world: &'a World,
}

impl GroundTruth for WorldTruth<'_> {
    fn is_lethal(&self, x: f64, y: f64) -> bool {
        self.world.is_lethal_at(x, y)
    }
    fn roughness(&self, x: f64, y: f64, speed_mps: f64) -> f64 {
        self.truth.class_roughness(self.world.class_at(x, y), speed_mps)
    }
}

pub fn motion_model(v: &VehicleConfig) -> MotionModel {
    MotionModel {
        kind: match v.kind {
            VehicleKind::Ackermann => MotionKind::Ackermann,
            VehicleKind::SkidSteer => MotionKind::SkidSteer,
            VehicleKind::Legged => MotionKind::Omnidirectional,
        },
        wheelbase_m: v.wheelbase_m,
        max_steer_rad: v.max_steer_rad,
        max_yaw_rate_rps: v.max_yaw_rate_rps,
        max_speed_mps: v.max_speed_mps,
        max_reverse_mps: 0.2 * v.max_speed_mps,
        max_lateral_mps: if v.kind == VehicleKind::Legged { 0.5 * v.max_speed_mps } else { 0.0 },
        max_accel_mps2: v.max_accel_mps2,
        speed_lag_s: v.speed_lag_s,
        steer_lag_s: v.steer_lag_s,
    }
}

/// An experience buffer gathered beforehand on other worlds, for the `offline` method.
pub struct OfflineModel {
    pub buffer: ExperienceBuffer,
    /// Seconds of driving it was gathered from.
    pub driving_s: f64,
}

/// Drives `worlds` other worlds (seeds 2000, 2001, …) open loop at speeds from 30 % to 80 % of
/// the top speed, learning as SALON does; returns the buffer at the end.
pub fn train_offline(config: &LoopConfig, vision: &Vision, worlds: usize, seconds_each: f64) -> Result<OfflineModel> {
    let vehicle = crate::sim_cmd::vehicle_config(&config.world, config.vehicle.as_deref())?;
    let mut salon =
        Salon::new(crate::pipeline::learning_config(&vehicle, vision.residual_max, config.r_max), vision.k())?;
    for w in 0..worlds {
        let fraction = 0.3 + 0.5 * w as f64 / (worlds.max(2) - 1) as f64;
        let drive = crate::pipeline::OpenLoopDrive {
            world: &config.world,
            vehicle: config.vehicle.as_deref(),
            seed: 2000 + w as u64,
            duration_s: seconds_each,
            speed_fraction: &|_| fraction,
            vision_every_scans: config.vision_every_scans,
            update_every_scans: 5,
            click_tree: w == 0,
        };
        crate::pipeline::open_loop_drive(&drive, vision, &mut salon, &mut |_, _, _| Ok(()))?;
        // Every world's clock starts at zero: a new engine per world, carrying the buffer over.
        let buffer = salon.buffer().clone();
        salon = Salon::new(salon.config().clone(), vision.k())?;
        salon.replace_buffer(buffer)?;
    }
    Ok(OfflineModel { buffer: salon.buffer().clone(), driving_s: worlds as f64 * seconds_each })
}

/// What a method keeps between map rebuilds.
enum MapMaker<'v> {
    Learned { engine: Salon, vision: &'v Vision, camera: Pinhole, scans: usize },
    Geometry { height: HeightMap },
    Semantic { labels: GridMap },
    Oracle,
}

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
    /// Where the safety driver took over: position, and whether for being stuck (not a collision).
    pub interventions: Vec<([f64; 2], bool)>,
}

pub struct Snapshot {
    pub time_s: f64,
    pub maps: Maps,
    /// What the camera saw then.
    pub camera: salon_sim::camera::Image,
}

/// Hooks for `salon demo`: maps to keep, and a progress report.
#[derive(Default)]
pub struct Observer<'a> {
    pub snapshot_times_s: Vec<f64>,
    pub progress: Option<&'a mut dyn FnMut(f64, usize, &[LapStats])>,
    /// Called with the engine after the last lap (for the risk pictures).
    pub at_end: Option<&'a mut dyn FnMut(&Salon, &Maps) -> Result<()>>,
}

/// Runs one method for `config.laps` laps of the figure-8.
pub fn run(
    config: &LoopConfig,
    method: Method,
    vision: Option<&Vision>,
    offline: Option<&OfflineModel>,
    observer: &mut Observer,
) -> Result<RunResult> {
    let (world, vehicle, sensors) = crate::sim_cmd::scenario(&config.world, config.vehicle.as_deref(), config.seed)?;
    let (start, _) = crate::sim_cmd::figure_eight_follower(&world, 5.0, 1.0)?;
    let course_points =
        salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 1.0);
    let mut sim = Simulator::new(world, vehicle, sensors, start, config.seed)?;
    let truth = SimTruth::new(&sim.world, &sim.vehicle);
    let v_max = sim.vehicle.max_speed_mps;
    let cost_speeds = [config.cost_speed_fractions[0] * v_max, config.cost_speed_fractions[1] * v_max];
    let footprint = sim.vehicle.footprint_m;
    let mut mppi = Mppi::new(MppiConfig { footprint_m: footprint, ..config.mppi.clone() }, motion_model(&sim.vehicle))?;
    let inflation_m = {
        let [nx, ny] = config.mppi.footprint_points;
        let gap = |n: usize, a: f64, b: f64| if n > 1 { (b - a) / (n - 1) as f64 } else { b - a };
        0.5 * gap(nx, footprint[0], footprint[1]).hypot(gap(ny, footprint[2], footprint[3])) + config.inflation_margin_m
    };
    let mut judge = Judge::new(config.judge.clone(), Course::new(course_points)?, footprint, [start.x, start.y])?;
    let (res, map_cells) = (crate::pipeline::SIM_MAP.resolution_m, crate::pipeline::SIM_MAP.cells_per_side()?);
    let mut maker = match method {
        Method::Salon | Method::Offline => {
            let vision = vision.context("the learned methods need the vision pipeline")?;
            let mut engine_config = crate::pipeline::learning_config(&sim.vehicle, vision.residual_max, config.r_max);
            engine_config.buffer.capacity = config.buffer_capacity;
            let mut engine = if method == Method::Offline {
                engine_config.engine.learn = false;
                let model = offline.context("the offline method needs its trained buffer")?;
                let mut e = Salon::new(engine_config, vision.k())?;
                e.replace_buffer(model.buffer.clone())?;
                e
            } else {
                Salon::new(engine_config, vision.k())?
            };
            if method == Method::Salon {
                if let Some(label) = vision.click_tree(&sim)? {
                    engine.add_label(&label)?;
                }
            }
            let camera = crate::sim_cmd::vision_pinhole(&sim.sensors.camera.intrinsics());
            MapMaker::Learned { engine, vision, camera, scans: 0 }
        }
        Method::Geometry => MapMaker::Geometry { height: HeightMap::new(res, map_cells, config.geometry.clone())? },
        Method::Semantic => {
            let mut labels = GridMap::new(res, map_cells, map_cells, [start.x, start.y])?;
            labels.add_layer("class", -1.0);
            MapMaker::Semantic { labels }
        }
        Method::Oracle => MapMaker::Oracle,
    };
    let roughness_model = RoughnessModel::new(sim_roughness())?;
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
                    if let MapMaker::Learned { engine, .. } = &mut maker {
                        crate::pipeline::feed_proprioception(engine, &sim, imu)?;
                    }
                }
                SensorEvent::Odometry(o) => {
                    if let MapMaker::Learned { engine, .. } = &mut maker {
                        engine.push_odometry(o)?;
                    }
                }
                SensorEvent::RangeDue { stamp_ns } => on_scan(&mut maker, &sim, stamp_ns, config)?,
                _ => {}
            }
        }
        while now_ns >= next_roughness_ns {
            if let Ok(w) = imu_history.window(roughness_model.config(), next_roughness_ns) {
                judge.record_roughness(roughness_model.roughness(&w)?);
            }
            next_roughness_ns += hop_ns;
        }
        if step % map_every == 0 || nav_map.is_none() {
            let (mut map, maps) = build_map(&mut maker, &sim, &truth, now_ns, cost_speeds, config)?;
            map.inflate_lethal(inflation_m);
            nav_map = Some(map);
            if let Some(maps) = maps {
                if pending_snapshots.first().is_some_and(|&s| t + 1e-9 >= s) {
                    pending_snapshots.remove(0);
                    snapshots.push(Snapshot { time_s: t, maps: maps.clone(), camera: sim.render_camera() });
                }
                last_maps = Some(maps);
            }
        }
        if step % control_every != 0 {
            continue;
        }
        let s = &sim.state;
        path.push([s.x, s.y, s.vx.hypot(s.vy)]);
        let laps_before = judge.laps().len();
        let speed = s.vx.signum() * s.vx.hypot(s.vy);
        let mut verdict = judge.step(&truth.on(&sim.world), t, [s.x, s.y], s.yaw, speed, s.yaw_rate);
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
            interventions.push(([s.x, s.y], stuck));
            sim.state = VehicleState::at(position[0], position[1], yaw);
            mppi.reset(0.0);
            command = Command::default();
            continue;
        }
        let lookahead = (config.lookahead_s * v_max).max(config.min_lookahead_m);
        let target = judge.target(lookahead);
        let state = PlannerState {
            x: s.x as f32,
            y: s.y as f32,
            yaw: s.yaw as f32,
            speed: s.speed_actuator as f32,
            steer: s.steer_actuator as f32,
            lateral: s.lateral_actuator as f32,
        };
        let map = nav_map.as_ref().context("no map yet")?;
        let plan = mppi.plan(&state, map, target);
        command = Command {
            speed_mps: plan.control[0] as f64,
            steer: plan.control[1] as f64,
            lateral_mps: plan.control[2] as f64,
        };
        if let Some(report) = observer.progress.as_mut() {
            if step % (control_every * 50) == 0 {
                report(t, judge.laps().len(), judge.laps());
            }
        }
    };
    let buffer_rows = match &maker {
        MapMaker::Learned { engine, .. } => {
            if let (Some(hook), Some(maps)) = (observer.at_end.as_mut(), last_maps.as_ref()) {
                hook(engine, maps)?;
            }
            engine.buffer().data_count()
        }
        _ => 0,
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
        interventions,
    })
}

fn on_scan(maker: &mut MapMaker, sim: &Simulator, stamp_ns: i64, config: &LoopConfig) -> Result<()> {
    match maker {
        MapMaker::Learned { engine, vision, camera, scans } => {
            *scans += 1;
            if *scans % config.vision_every_scans.max(1) == 0 {
                let (points, descriptors) = vision.described_scan(sim, camera)?;
                engine.push_points(stamp_ns, &points, &descriptors)?;
            }
        }
        MapMaker::Geometry { height } => {
            let (points, robot_from_sensor) = sim.range_scan();
            let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
            let in_world: Vec<[f64; 3]> =
                points.iter().map(|p| world_from_sensor.apply([p[0] as f64, p[1] as f64, p[2] as f64])).collect();
            height.move_to([sim.state.x, sim.state.y])?;
            height.add_points(&in_world);
        }
        MapMaker::Semantic { labels } => {
            // What the camera sees: range points inside its image, labelled with their true class,
            // or a wrong one on confused blobs.
            let (points, robot_from_sensor) = sim.range_scan();
            let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
            let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
            let k = sim.sensors.camera.intrinsics();
            labels.move_to([sim.state.x, sim.state.y])?;
            let layer = labels.layer_index("class").context("semantic layer")?;
            let classes = &sim.world.config.classes;
            for p in &points {
                let p = [p[0] as f64, p[1] as f64, p[2] as f64];
                let c = camera_from_sensor.apply(p);
                if c[2] <= 0.1 {
                    continue;
                }
                let (u, v) = (k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy);
                if !(u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64) {
                    continue;
                }
                let w = world_from_sensor.apply(p);
                let Some(cell) = labels.cell_of([w[0], w[1]]) else { continue };
                let truth = sim.world.class_at(w[0], w[1]);
                let class = confused_class(truth, classes, w, config);
                labels.set(layer, cell, class as f32);
            }
        }
        MapMaker::Oracle => {}
    }
    Ok(())
}

/// The segmenter's class at a world point: the truth, except on blobs picked (by a hash of the
/// blob and the run's seed) at `confusion_rate`, where it is a ground (non-lethal) class other
/// than the truth, picked the same way: terrains are confused with each other, and obstacles
/// are sometimes missed, but ground is never taken for an obstacle.
fn confused_class(truth: usize, classes: &[salon_sim::world::TerrainClass], p: [f64; 3], config: &LoopConfig) -> usize {
    let s = &config.semantic;
    let (bx, by) = ((p[0] / s.blob_m).floor() as i64, (p[1] / s.blob_m).floor() as i64);
    let mut h = config.seed ^ 0x5e3a_971c_u64;
    for v in [bx as u64, by as u64] {
        h = (h ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        h ^= h >> 29;
    }
    let u = (h >> 11) as f64 / (1u64 << 53) as f64;
    let ground: Vec<usize> = (0..classes.len()).filter(|&c| !classes[c].lethal && c != truth).collect();
    if u >= s.confusion_rate || ground.is_empty() {
        return truth;
    }
    ground[(h as usize) % ground.len()]
}

/// The planner's map from a method, and (learned methods) the engine's maps.
fn build_map(
    maker: &mut MapMaker,
    sim: &Simulator,
    truth: &SimTruth,
    now_ns: i64,
    cost_speeds: [f64; 2],
    config: &LoopConfig,
) -> Result<(NavMap, Option<Maps>)> {
    let classes = &sim.world.config.classes;
    match maker {
        MapMaker::Learned { engine, .. } => {
            // Both cost speeds from one evaluation of the kernel per changed cell.
            let mut update = engine.update_at_speeds(now_ns, &cost_speeds)?;
            let (_, high) = update.maps.costs_at.pop().context("the update's costmap at the high speed")?;
            let maps = update.maps;
            let m = &engine.config().maps;
            let unknown = CellValue::flat(m.unknown_cost, m.unknown_speed_mps);
            let mut nav = NavMap::new(maps.size, maps.resolution_m, maps.origin_m, cost_speeds, unknown, unknown)?;
            for j in 0..maps.size[1] {
                for i in 0..maps.size[0] {
                    let idx = maps.index([i, j]);
                    nav.set(
                        [i, j],
                        CellValue {
                            cost_low: maps.cost[idx],
                            cost_high: high[idx].max(maps.cost[idx]),
                            speed_limit_mps: maps.speed_mps[idx],
                            lethal: maps.ood[idx] || maps.cost[idx] as f64 >= config.lethal_cost,
                        },
                    )?;
                }
            }
            Ok((nav, Some(maps)))
        }
        MapMaker::Geometry { height } => {
            height.move_to([sim.state.x, sim.state.y])?;
            Ok((height.nav_map(cost_speeds)?, None))
        }
        MapMaker::Semantic { labels } => {
            labels.move_to([sim.state.x, sim.state.y])?;
            let layer = labels.layer_index("class").context("semantic layer")?;
            let s = &config.semantic;
            let unknown = CellValue::flat(s.default_cost, s.default_speed_mps);
            let size = labels.size();
            let mut nav = NavMap::new(size, labels.resolution_m(), labels.origin_m(), cost_speeds, unknown, unknown)?;
            for j in 0..size[1] {
                for i in 0..size[0] {
                    let c = labels.get(layer, [i, j]);
                    if c < 0.0 {
                        continue;
                    }
                    let class = &classes[c as usize];
                    let (cost, speed) = s
                        .table
                        .iter()
                        .find(|(n, _, _)| *n == class.name)
                        .map_or((s.default_cost, s.default_speed_mps), |(_, c, v)| (*c, *v));
                    nav.set([i, j], CellValue { lethal: class.lethal, ..CellValue::flat(cost, speed) })?;
                }
            }
            Ok((nav, None))
        }
        MapMaker::Oracle => {
            let map = crate::pipeline::SIM_MAP;
            let (res, half) = (map.resolution_m, 0.5 * map.length_m);
            let cells = map.cells_per_side()?;
            let size = [cells, cells];
            let origin = [((sim.state.x - half) / res).floor() * res, ((sim.state.y - half) / res).floor() * res];
            let free = CellValue::flat(0.0, 1.0);
            let mut nav = NavMap::new(size, res, origin, cost_speeds, free, free)?;
            for j in 0..size[1] {
                for i in 0..size[0] {
                    let p = nav.cell_centre([i, j]);
                    let c = sim.world.class_at(p[0], p[1]);
                    nav.set(
                        [i, j],
                        CellValue {
                            cost_low: truth.class_roughness(c, cost_speeds[0]) as f32,
                            cost_high: truth.class_roughness(c, cost_speeds[1]) as f32,
                            speed_limit_mps: truth.class_speed_limit(c, config.r_max) as f32,
                            lethal: classes[c].lethal,
                        },
                    )?;
                }
            }
            Ok((nav, None))
        }
    }
}

/// Checks a method list against what the caller prepared.
pub fn check_inputs(methods: &[Method], vision: Option<&Vision>, offline: Option<&OfflineModel>) -> Result<()> {
    for m in methods {
        match m {
            Method::Salon | Method::Offline if vision.is_none() => {
                bail!("method {} needs the vision pipeline", m.name())
            }
            Method::Offline if offline.is_none() => bail!("method offline needs its trained buffer"),
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_settings_round_trip_through_toml_and_refuse_unknown_keys() {
        let text = toml::to_string(&LoopConfig::default()).unwrap();
        let back = LoopConfig::parse_toml(&text, "defaults").unwrap();
        assert_eq!(toml::to_string(&back).unwrap(), text);
        let e = LoopConfig::parse_toml("r_max = 0.2\n[mppi]\nsampels = 10\n", "nav.toml").unwrap_err().to_string();
        assert!(e.contains("sampels") && e.contains("line 3"), "{e}");
        let e = format!("{:#}", LoopConfig::parse_toml("[mppi]\nsamples = 1\n", "nav.toml").unwrap_err());
        assert!(e.contains("mppi.samples"), "{e}");
        let c = LoopConfig::parse_toml("r_max = 0.2\n[judge]\nroughness_threshold = 0.4\n", "nav.toml").unwrap();
        assert_eq!((c.r_max, c.judge.roughness_threshold, c.mppi.samples), (0.2, 0.4, 1024));
    }

    #[test]
    fn docs_configuration_shows_the_current_loop_defaults() {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/configuration.md")).unwrap();
        let start = doc.find("```toml nav\n").expect("the closed-loop block") + 12;
        let end = start + doc[start..].find("```").unwrap();
        let parsed = LoopConfig::parse_toml(&doc[start..end], "docs/configuration.md").unwrap();
        assert_eq!(
            toml::to_string(&parsed).unwrap(),
            toml::to_string(&LoopConfig::default()).unwrap(),
            "regenerate with `salon config --nav`"
        );
    }

    #[test]
    fn confusions_stay_on_the_ground_and_come_in_blobs() {
        let world = salon_sim::world::WorldConfig::offroad();
        let config = LoopConfig::default();
        let tree = world.class_index("tree").unwrap();
        let blob = config.semantic.blob_m;
        let (mut confused, mut missed, mut total) = (0, 0, 0);
        for bx in 0..100 {
            for by in 0..100 {
                let centre = [(bx as f64 + 0.5) * blob, (by as f64 + 0.5) * blob, 0.0];
                let c = confused_class(0, &world.classes, centre, &config);
                assert!(!world.classes[c].lethal, "ground was taken for an obstacle");
                // Anywhere inside the blob, the same answer.
                let inside = [centre[0] + 0.3 * blob, centre[1] - 0.4 * blob, 0.0];
                assert_eq!(c, confused_class(0, &world.classes, inside, &config));
                confused += (c != 0) as usize;
                // An obstacle is either seen or missed for ground, never turned into another obstacle.
                let t = confused_class(tree, &world.classes, centre, &config);
                assert!(t == tree || !world.classes[t].lethal);
                missed += (t != tree) as usize;
                total += 1;
            }
        }
        for rate in [confused as f64 / total as f64, missed as f64 / total as f64] {
            assert!((rate - config.semantic.confusion_rate).abs() < 0.02, "confusion rate {rate}");
        }
    }
}
