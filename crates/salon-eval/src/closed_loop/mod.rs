//! The closed loop: a method turns the simulated sensors into a map for the planner,
//! MPPI drives the vehicle on it, and a judge with the ground truth counts laps,
//! safety-driver interventions and undesirable behaviours. The methods are in
//! [`crate::methods`], one file each; all drive with the same MPPI and the same judge.

mod stages;

pub use crate::config::{LoopConfig, SemanticConfig};
pub use crate::methods::{check_inputs, Trained};
use crate::methods::{Method, MethodContext, VisionStats};
use anyhow::Result;
use salon_core::{Maps, Salon};
use salon_nav::metrics::LapStats;
use salon_pipeline::describe::Describer;
use salon_pipeline::picture::figure::RobotMark;
use salon_pipeline::profile::Profile;
pub use stages::Scene;
use stages::{Drive, Remap};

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

/// Hooks for `salon demo` and the soak: maps to keep, a progress report, the clock, a live
/// viewer shown every map update (`salon demo --rerun`) and finished after the last lap.
#[derive(Default)]
pub struct Observer<'a> {
    pub snapshot_times_s: Vec<f64>,
    pub progress: Option<ProgressHook<'a>>,
    pub at_end: Option<AtEndHook<'a>>,
    pub clock: Option<ClockHook<'a>>,
    pub viewer: Option<&'a mut dyn salon_pipeline::view::MapViewer>,
}

/// SALON learning from scratch (nothing trained beforehand) with `describer`'s vision, in the
/// scene `config` and `robot` make: the demo's, the labeler's and the soak's run.
pub fn run_salon(
    config: &LoopConfig,
    robot: &Profile,
    describer: &Describer,
    observer: &mut Observer,
) -> Result<RunResult> {
    let scene = Scene::new(config, robot)?;
    run(scene, config, robot, Method::Salon, Some(describer), &Trained::default(), observer)
}

/// Runs one method for `config.laps` laps of the figure-8 in `scene` (made by [`Scene::new`]
/// from the same `config` and `robot`, a profile with `[sim]` and `[planner]` sections): the
/// stages of [`stages`], strung together.
pub fn run(
    mut scene: Scene,
    config: &LoopConfig,
    robot: &Profile,
    method: Method,
    describer: Option<&Describer>,
    trained: &Trained,
    observer: &mut Observer,
) -> Result<RunResult> {
    let top_speed_mps = scene.sim.vehicle.max_speed_mps;
    let context = MethodContext {
        config,
        robot,
        describer,
        trained,
        sim: &scene.sim,
        truth: &scene.truth,
        start: [scene.start.x, scene.start.y],
        grid: crate::sensing::grid(&robot.salon.map)?,
        top_speed_mps,
    };
    let mut maker = method.build(&context)?;
    let mut planner = stages::planner(config, robot, &scene, maker.true_planner())?;
    let mut judge = stages::judge(config, robot, &scene)?;
    let fractions = config.cost_speed_fractions;
    let remap = Remap {
        cost_speeds: [fractions[0] * top_speed_mps, fractions[1] * top_speed_mps],
        inflation_m: planner.inflation_m,
        speed_floor_mps: config.speed_floor_mps.min(top_speed_mps),
    };
    let mut drive = Drive::new(config, robot, &scene.sim, observer)?;
    let finished = loop {
        let t = drive.step as f64 / drive.rate_hz;
        if judge.laps().len() >= config.laps {
            break true;
        }
        if t - drive.lap_started_s > config.max_lap_s || t >= config.max_total_s {
            break false;
        }
        drive.sense(&mut scene.sim, maker.as_mut(), &mut judge)?;
        drive.remap(&scene.sim, maker.as_mut(), &remap)?;
        if !drive.step.is_multiple_of(drive.control_every) {
            continue;
        }
        let t = scene.sim.stamp_ns() as f64 * 1e-9;
        if let Some(clock) = observer.clock.as_mut() {
            clock(t);
        }
        if drive.judge(&mut scene.sim, &scene.truth, &mut judge, &mut planner.mppi) {
            continue;
        }
        drive.plan(&scene.sim, &mut planner)?;
        drive.observe(observer, &judge, t, top_speed_mps)?;
    };
    if let Some(viewer) = observer.viewer.as_mut() {
        viewer.finish()?;
    }
    // The learned methods' engine: its last maps to the observer, its experience counted.
    let engine = maker.engine();
    if let (Some(engine), Some(hook), Some(maps)) = (engine, observer.at_end.as_mut(), drive.last_maps.as_ref()) {
        hook(engine, maps)?;
    }
    let buffer_rows = engine.map_or(0, |e| e.buffer().data_count());
    Ok(RunResult {
        method,
        seed: config.seed,
        laps: judge.laps().to_vec(),
        path: drive.path,
        sim_s: drive.step as f64 / drive.rate_hz,
        finished,
        snapshots: drive.snapshots,
        buffer_rows,
        vision: maker.vision_stats(),
        interventions: drive.interventions,
    })
}
