//! Simulated worlds by name or file, with a robot's simulated vehicle and sensors: what a
//! run drives in, and the figure-8 start.

use crate::profile::Profile;
use anyhow::{Context, Result};
use salon_core::transform::Rigid;
use salon_nav::motion::MotionModel;
use salon_sim::sim::{RangeSensor, SensorConfig, Simulator, WaypointFollower};
use salon_sim::vehicle::{VehicleConfig, VehicleState};
use salon_sim::world::{World, WorldConfig};

pub fn is_file(name: &str) -> bool {
    name.ends_with(".toml")
}

pub fn load_toml<T: serde::de::DeserializeOwned>(path: &str) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{path}: {e}"))
}

/// A world by preset name (offroad, urban, park) or TOML file, checked.
pub fn world_config(world: &str) -> Result<WorldConfig> {
    let config: WorldConfig = if is_file(world) { load_toml(world)? } else { WorldConfig::preset(world)? };
    config.validate().with_context(|| format!("world `{world}`"))?;
    Ok(config)
}

/// The world (generated from `seed`), and the robot's simulated vehicle and sensors.
pub fn scenario(world: &str, robot: &Profile, seed: u64) -> Result<(World, VehicleConfig, SensorConfig)> {
    let sim = crate::robots::sim_of(robot)?;
    let world = World::generate(world_config(world)?, seed)?;
    Ok((world, sim.vehicle.clone(), sim.sensors.clone()))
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

/// A closed-loop run's scene: the robot's simulator in the world, started on the figure-8, the
/// course it laps (1 m between points) and the vehicle's true motion model.
pub struct LapScene {
    pub sim: Simulator,
    pub start: VehicleState,
    pub course_points: Vec<[f64; 2]>,
    /// The vehicle's true motion model, as the safety driver and the oracle know it.
    pub plant: MotionModel,
}

/// The scene of `world` at `seed` with `robot`'s vehicle and sensors (its odometry exact with
/// `exact_odometry`).
pub fn lap_scene(world: &str, robot: &Profile, seed: u64, exact_odometry: bool) -> Result<LapScene> {
    let (world, vehicle, mut sensors) = scenario(world, robot, seed)?;
    if exact_odometry {
        sensors = sensors.with_exact_odometry();
    }
    let plant = crate::robots::plant_motion_model(&vehicle);
    let (start, _) = figure_eight_follower(&world, 5.0, 1.0)?;
    let course_points =
        salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 1.0);
    let sim = Simulator::new(world, vehicle, sensors, start, seed)?;
    Ok(LapScene { sim, start, course_points, plant })
}

pub fn start_state(world: &World) -> VehicleState {
    let (a, b) = (world.course[0], world.course[1]);
    VehicleState::at(a[0], a[1], (b[1] - a[1]).atan2(b[0] - a[0]))
}

/// `robot_from_range_sensor`: the lidar's mount, or the depth camera's (the camera's own frame).
pub fn range_frame(sensors: &SensorConfig) -> Rigid {
    match sensors.range_sensor {
        RangeSensor::Lidar => Rigid::from_translation(sensors.lidar.position_m),
        RangeSensor::Depth => sensors.camera.robot_from_camera(),
    }
}
