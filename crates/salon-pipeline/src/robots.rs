//! Robots are profile files. Three simulated ones are built in, the files in `profiles/`
//! (compiled into the binary, so that `salon demo` runs from anywhere); any other robot is
//! its own `.toml`. A simulated robot's profile holds everything a run needs: the
//! simulator's vehicle and sensor mounts (`[sim]`), the planner's motion model
//! (`[planner]`), the backbone and codebook settings (`[vision]`) and the whole engine
//! configuration (`[salon]`), r_max included.
//!
//! [`sim_profile`] is how the built-in files were written (`salon profile --sim NAME`), from
//! salon-sim's vehicle presets; a test keeps the files and the generator in step.

use crate::profile::{Calibration, Frames, Profile, Shape, SimRobot, Topics, VisionSettings};
use anyhow::{bail, Context, Result};
use salon_core::bev::MapConfig;
use salon_core::roughness::{RoughnessConfig, Signal, Term};
use salon_core::SalonConfig;
use salon_nav::motion::{MotionKind, MotionModel};
use salon_sim::sim::{RangeSensor, SensorConfig};
use salon_sim::vehicle::{VehicleConfig, VehicleKind};

/// The built-in robots: name, the world preset it drives by default, its profile.
const BUILT_IN: [(&str, &str, &str); 3] = [
    ("atv", "offroad", include_str!("../../../profiles/atv.toml")),
    ("wheelchair", "urban", include_str!("../../../profiles/wheelchair.toml")),
    ("quadruped", "park", include_str!("../../../profiles/quadruped.toml")),
];

/// The built-in robots' profile files, as compiled in: (name, TOML text).
pub fn built_in_texts() -> impl Iterator<Item = (&'static str, &'static str)> {
    BUILT_IN.iter().map(|(name, _, text)| (*name, *text))
}

/// A robot by built-in name (atv, wheelchair, quadruped) or profile file (`*.toml`).
pub fn load(name_or_file: &str) -> Result<Profile> {
    if name_or_file.ends_with(".toml") {
        return Profile::load(std::path::Path::new(name_or_file)).with_context(|| format!("robot `{name_or_file}`"));
    }
    let Some((_, _, text)) = BUILT_IN.iter().find(|(n, _, _)| *n == name_or_file) else {
        bail!("unknown robot `{name_or_file}` (built in: atv, wheelchair, quadruped; or a profile .toml)")
    };
    Ok(Profile::parse(text, &format!("profiles/{name_or_file}.toml"))?)
}

/// The robot a simulated run drives: the one named, or the world preset's own (the ATV
/// off-road, the wheelchair in `urban`, the quadruped in `park`). It must have a `[sim]`
/// section.
pub fn for_world(world: &str, robot: Option<&str>) -> Result<Profile> {
    let name = robot.unwrap_or_else(|| BUILT_IN.iter().find(|(_, w, _)| *w == world).map_or("atv", |(n, _, _)| n));
    let profile = load(name)?;
    anyhow::ensure!(profile.sim.is_some(), "robot `{name}` has no [sim] section (the simulator's vehicle and sensors)");
    Ok(profile)
}

/// A profile's simulated vehicle and sensors.
pub fn sim_of(profile: &Profile) -> Result<&SimRobot> {
    profile.sim.as_ref().with_context(|| format!("robot `{}` has no [sim] section", profile.name))
}

/// The engine's configuration for a run: the robot's, with the OOD normaliser of the
/// codebook in use where it was fitted here.
pub fn engine_config(profile: &Profile, residual_max: Option<f64>) -> SalonConfig {
    let mut config = profile.salon.clone();
    if let Some(r) = residual_max {
        config.ood.residual_max = r;
    }
    config
}

// ---- How the built-in profiles were made -------------------------------------------------

/// The frames of the simulated robots' recordings (`salon sim`'s MCAP) and profiles.
pub const BASE_FRAME: &str = "base_link";
pub const CAMERA_FRAME: &str = "camera_optical";
pub const RANGE_FRAME: &str = "range_sensor";
pub const ODOM_FRAME: &str = "odom";

/// The roughness the simulated robots tolerate, for their speedmaps (the reference's ATV
/// uses 0.25 with its own roughness scale; the simulator's band power is scaled so that
/// rough gravel at 4 m/s on the ATV is near 1).
const SIM_R_MAX: f64 = 0.3;

/// The map every method builds in the simulator: 50 m around the robot in 0.5 m cells.
const SIM_MAP: MapConfig = MapConfig { resolution_m: 0.5, length_m: 50.0 };

/// The vertical-vibration roughness of the simulated vehicles: `az` band power over 2–30 Hz.
fn sim_roughness() -> RoughnessConfig {
    RoughnessConfig {
        terms: vec![Term::band(Signal::Az, 1.0, 2.0, 30.0)],
        ..RoughnessConfig::vertical_only(2.0, 30.0, 15.0)
    }
}

/// The engine's configuration for a simulated vehicle.
fn sim_engine_config(vehicle: &VehicleConfig) -> SalonConfig {
    let mut config = SalonConfig { map: SIM_MAP, roughness: sim_roughness(), ..SalonConfig::default() };
    config.robot.tyre_points_m =
        vehicle.contact_points_m.iter().map(|p| [p[0], p[1], -vehicle.base_height_m]).collect();
    // Replaced by the codebook's own normaliser when it is fitted (the prior codebook, or
    // a replay's codebook fitted on the recording).
    config.ood.residual_max = 1.0;
    config.ood.threshold = 1.0;
    config.maps.max_velocity_mps = vehicle.max_speed_mps;
    config.maps.r_max = SIM_R_MAX;
    config.engine.refit_every_updates = 2;
    if vehicle.kind == VehicleKind::Legged {
        // Legged robots learn from how well they track the commanded velocity (reference §3.3).
        config.roughness_source = salon_core::config::RoughnessSource::VelocityTracking;
        config.velocity_tracking.max_velocity_mps = vehicle.max_speed_mps;
    }
    config
}

/// The sensor mounting of each simulated robot.
fn sim_sensors(name: &str) -> SensorConfig {
    let mut sensors = SensorConfig::default();
    match name {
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

/// The planner's model of a simulated vehicle: its kind, steering and speed limits and lags;
/// reversing at up to 20 % of the top speed, and (legged) sideways at up to half of it.
/// The planner's belief about the simulated vehicle's actuator lags, against the truth: a
/// model identified on a robot is never exact (the speed loop taken as 20 % quicker, the steering
/// as 25 % slower than they are). `LoopConfig::perfect_sensing` gives the planner the plant's.
pub const PLANNER_SPEED_LAG_BELIEF: f64 = 0.8;
pub const PLANNER_STEER_LAG_BELIEF: f64 = 1.25;

fn sim_planner(v: &VehicleConfig) -> MotionModel {
    let plant = plant_motion_model(v);
    MotionModel {
        speed_lag_s: PLANNER_SPEED_LAG_BELIEF * v.speed_lag_s,
        steer_lag_s: PLANNER_STEER_LAG_BELIEF * v.steer_lag_s,
        ..plant
    }
}

/// The simulated vehicle as it truly is, in the planner's terms: its kind, limits and its own
/// actuator lags (what the safety driver and the oracle know; the planner of a learned method
/// believes the lags of [`PLANNER_SPEED_LAG_BELIEF`] and [`PLANNER_STEER_LAG_BELIEF`]).
pub fn plant_motion_model(v: &VehicleConfig) -> MotionModel {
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

/// The profile of a simulated robot from salon-sim's presets: the simulator's topics and
/// camera, its vehicle, sensors and planner model, and the engine configuration.
pub fn sim_profile(name: &str) -> Result<Profile> {
    let Some((_, world, _)) = BUILT_IN.iter().find(|(n, _, _)| *n == name) else {
        bail!("unknown simulated robot `{name}` (atv, wheelchair, quadruped)")
    };
    let vehicle = VehicleConfig::preset(name)?;
    let sensors = sim_sensors(name);
    let legged = vehicle.kind == VehicleKind::Legged;
    Ok(Profile {
        name: format!("{name} (simulated, `salon sim --world {world}`)"),
        topics: Topics {
            shock: "/shock".into(),
            shock_field: "rear_left".into(),
            commanded_twist: if legged { "/cmd_vel".into() } else { String::new() },
            camera_info: "/camera/camera_info".into(),
            ..Topics::default()
        },
        frames: Frames { base: BASE_FRAME.into(), ..Frames::default() },
        calibration: Calibration { camera: Some(sensors.camera.intrinsics()), ..Calibration::default() },
        robot: Shape { footprint_m: vehicle.footprint_m },
        vision: VisionSettings {
            kmeans: salon_core::codebook::KMeansConfig { k: 8, seed: 1000, ..Default::default() },
            // Where its camera looks at flat ground, for the builtin's windows in metres (off
            // unless `scales_m` is set).
            builtin: salon_vision::builtin::BuiltinConfig {
                ground: salon_vision::builtin::GroundView {
                    camera_height_m: vehicle.base_height_m + sensors.camera.position_m[2],
                    pitch_down_deg: sensors.camera.pitch_down_deg,
                    hfov_deg: sensors.camera.hfov_deg,
                    ..Default::default()
                },
                ..Default::default()
            },
            ..Default::default()
        },
        replay: Default::default(),
        node: Default::default(),
        salon: sim_engine_config(&vehicle),
        planner: Some(sim_planner(&vehicle)),
        sim: Some(SimRobot { vehicle, sensors, click_classes: paper_clicks(name) }),
    })
}

/// What the paper clicks for each robot before driving: trees for the ATV, cars for the
/// wheelchair, trees and walls for the quadruped.
fn paper_clicks(name: &str) -> Vec<String> {
    let classes: &[&str] = match name {
        "wheelchair" => &["car"],
        "quadruped" => &["tree", "wall"],
        _ => &["tree"],
    };
    classes.iter().map(|c| c.to_string()).collect()
}

/// The text of `profiles/NAME.toml`.
pub fn sim_profile_toml(name: &str) -> Result<String> {
    let profile = sim_profile(name)?;
    Ok(format!(
        "# Robot profile: {}.\n# Generated by `salon profile --sim {name}`; every key is documented in docs/replay.md.\n\
         # A new robot is a new file: copy this one, change what differs. A real robot needs the topics,\n\
         # frames and calibration, and no [sim] section; check [salon.*] and [planner].\n\
         # Extrinsics absent here are looked up in the recording's /tf_static.\n\n{}",
        profile.name,
        toml::to_string(&profile)?
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_come_by_name_or_file_and_the_world_picks_its_own() {
        assert_eq!(for_world("urban", None).unwrap().sim.unwrap().vehicle, VehicleConfig::wheelchair());
        assert_eq!(for_world("offroad", Some("quadruped")).unwrap().sim.unwrap().vehicle, VehicleConfig::quadruped());
        let e = load("tank").unwrap_err().to_string();
        assert!(e.contains("tank") && e.contains("atv, wheelchair, quadruped"), "{e}");
        let husky = concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles/husky.toml");
        assert!(load(husky).unwrap().sim.is_none());
        let e = format!("{:#}", for_world("offroad", Some(husky)).unwrap_err());
        assert!(e.contains("[sim]"), "{e}");
    }
}
