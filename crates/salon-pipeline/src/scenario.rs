//! Simulated robots and worlds by name or file: the world, vehicle and sensor mounts a run
//! uses, the figure-8 start, and the simulator's camera as the shared pinhole.

use anyhow::{Context, Result};
use salon_core::transform::Rigid;
use salon_sim::sim::{RangeSensor, SensorConfig, WaypointFollower};
use salon_sim::vehicle::{VehicleConfig, VehicleState};
use salon_sim::world::{World, WorldConfig};

pub fn is_file(name: &str) -> bool {
    name.ends_with(".toml")
}

pub fn load_toml<T: serde::de::DeserializeOwned>(path: &str) -> Result<T> {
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
pub fn configs(world: &str, vehicle: Option<&str>) -> Result<(WorldConfig, VehicleConfig, String)> {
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
