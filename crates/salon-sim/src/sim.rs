//! The simulation loop: vehicle dynamics and suspension at a fixed physics
//! rate, and each sensor sampled at its own rate with its own noise. The same
//! seed and configuration give the same streams, bit for bit.

use crate::camera::{render, CameraConfig};
use crate::error::{config_error, positive, Result};
use crate::lidar::{beam_directions, depth_points, scan_directions, DepthConfig, LidarConfig};
use crate::road_profile::IsoClass;
use crate::suspension::QuarterCar;
use crate::vehicle::{Command, VehicleConfig, VehicleState};
use crate::world::World;
use salon_core::image::RgbImage;
use salon_core::rng::SeededRng;
use salon_core::transform::Rigid;
use salon_core::{ImuSample, Odometry};
use serde::{Deserialize, Serialize};

const GRAVITY: f64 = 9.81;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeSensor {
    Lidar,
    Depth,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    pub camera: CameraConfig,
    pub range_sensor: RangeSensor,
    pub lidar: LidarConfig,
    pub depth: DepthConfig,
    pub imu_rate_hz: f64,
    pub accel_noise_mps2: f64,
    pub gyro_noise_rps: f64,
    pub shock_rate_hz: f64,
    pub shock_noise_m: f64,
    pub odometry_rate_hz: f64,
    /// The odometry is dead reckoning, as a wheel-IMU odometry is: it integrates the wheels'
    /// speed, off by this fraction (tyre radius, slip) plus `odometry_speed_noise_mps` of noise
    /// per message, along a heading that integrates the gyro's yaw rate, off by this bias
    /// (rad/s) plus `odometry_yaw_rate_noise_rps` of noise. Its position and heading drift
    /// from the truth without bound, as a robot's do (docs/simulator.md: the defaults against
    /// a real Husky's wheel-IMU dead reckoning). All four 0: the odometry is the true pose.
    #[serde(default = "default_odometry_speed_scale_error")]
    pub odometry_speed_scale_error: f64,
    #[serde(default = "default_odometry_yaw_rate_bias")]
    pub odometry_yaw_rate_bias_rps: f64,
    #[serde(default = "default_odometry_speed_noise")]
    pub odometry_speed_noise_mps: f64,
    #[serde(default = "default_odometry_yaw_rate_noise")]
    pub odometry_yaw_rate_noise_rps: f64,
    /// Physics steps per IMU sample.
    pub physics_substeps: usize,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            camera: CameraConfig::default(),
            range_sensor: RangeSensor::Lidar,
            lidar: LidarConfig::default(),
            depth: DepthConfig::default(),
            imu_rate_hz: 100.0,
            accel_noise_mps2: 0.02,
            gyro_noise_rps: 0.002,
            shock_rate_hz: 50.0,
            shock_noise_m: 0.0005,
            odometry_rate_hz: 50.0,
            odometry_speed_scale_error: default_odometry_speed_scale_error(),
            odometry_yaw_rate_bias_rps: default_odometry_yaw_rate_bias(),
            odometry_speed_noise_mps: default_odometry_speed_noise(),
            odometry_yaw_rate_noise_rps: default_odometry_yaw_rate_noise(),
            physics_substeps: 5,
        }
    }
}

impl SensorConfig {
    /// These sensors with an odometry that is the true pose (debugging, `perfect_sensing`).
    pub fn with_exact_odometry(self) -> SensorConfig {
        SensorConfig {
            odometry_speed_scale_error: 0.0,
            odometry_yaw_rate_bias_rps: 0.0,
            odometry_speed_noise_mps: 0.0,
            odometry_yaw_rate_noise_rps: 0.0,
            ..self
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.camera.validate()?;
        self.lidar.validate()?;
        positive("sensors.imu_rate_hz", self.imu_rate_hz)?;
        positive("sensors.shock_rate_hz", self.shock_rate_hz)?;
        positive("sensors.odometry_rate_hz", self.odometry_rate_hz)?;
        if self.physics_substeps == 0 {
            return Err(config_error("sensors.physics_substeps", "must be at least 1"));
        }
        for (f, v) in [
            ("sensors.accel_noise_mps2", self.accel_noise_mps2),
            ("sensors.gyro_noise_rps", self.gyro_noise_rps),
            ("sensors.shock_noise_m", self.shock_noise_m),
            ("sensors.odometry_speed_noise_mps", self.odometry_speed_noise_mps),
            ("sensors.odometry_yaw_rate_noise_rps", self.odometry_yaw_rate_noise_rps),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(config_error(f, "must be ≥ 0"));
            }
        }
        for (f, v) in [
            ("sensors.odometry_speed_scale_error", self.odometry_speed_scale_error),
            ("sensors.odometry_yaw_rate_bias_rps", self.odometry_yaw_rate_bias_rps),
        ] {
            if !(v.is_finite() && v.abs() < 0.5) {
                return Err(config_error(f, "must be finite and below 0.5 in size"));
            }
        }
        Ok(())
    }
}

/// What the simulator produced during one IMU period.
#[derive(Debug, Clone, PartialEq)]
pub enum SensorEvent {
    Imu(ImuSample),
    /// Rear-left suspension travel (m, compression positive).
    Shock {
        stamp_ns: i64,
        travel_m: f64,
    },
    Odometry(Odometry),
    /// Time of a camera frame; render it with [`Simulator::render_camera`].
    CameraDue {
        stamp_ns: i64,
    },
    /// Time of a range scan; take it with [`Simulator::range_scan`].
    RangeDue {
        stamp_ns: i64,
    },
}

pub struct Simulator {
    pub world: World,
    pub vehicle: VehicleConfig,
    pub sensors: SensorConfig,
    pub state: VehicleState,
    corners: Vec<QuarterCar>,
    arc_m: Vec<f64>,
    rng: SeededRng,
    seed: u64,
    step: u64,
    odometry_error: [f64; 3],
    /// The last odometry message's measured forward and sideways speed and yaw rate.
    measured_twist: [f64; 3],
    pitch: f64,
    roll: f64,
    previous_pitch: f64,
    previous_roll: f64,
    height: f64,
    lidar_directions: Vec<[f64; 3]>,
}

fn due(step: u64, imu_rate: f64, rate: f64) -> bool {
    let every = (imu_rate / rate).round().max(1.0) as u64;
    step.is_multiple_of(every)
}

impl Simulator {
    pub fn new(
        world: World,
        vehicle: VehicleConfig,
        sensors: SensorConfig,
        start: VehicleState,
        seed: u64,
    ) -> Result<Simulator> {
        vehicle.validate()?;
        sensors.validate()?;
        let n = vehicle.contact_points_m.len();
        let mut sim = Simulator {
            world,
            vehicle,
            sensors,
            state: start,
            corners: vec![QuarterCar::default(); n],
            arc_m: vec![0.0; n],
            rng: SeededRng::new(seed),
            seed,
            step: 0,
            odometry_error: [0.0; 3],
            measured_twist: [start.vx, start.vy, start.yaw_rate],
            pitch: 0.0,
            roll: 0.0,
            previous_pitch: 0.0,
            previous_roll: 0.0,
            height: 0.0,
            lidar_directions: vec![],
        };
        sim.lidar_directions = beam_directions(&sim.sensors.lidar);
        sim.update_attitude();
        sim.previous_pitch = sim.pitch;
        sim.previous_roll = sim.roll;
        Ok(sim)
    }

    pub fn stamp_ns(&self) -> i64 {
        (self.step as f64 * 1e9 / self.sensors.imu_rate_hz).round() as i64
    }

    /// Pitch (nose down positive) and roll from the ground under the contact points.
    fn update_attitude(&mut self) {
        let pts: Vec<([f64; 2], f64)> = self
            .vehicle
            .contact_points_m
            .iter()
            .map(|&p| {
                let w = self.state.to_world(p);
                (p, self.world.ground_height(w[0], w[1]))
            })
            .collect();
        let n = pts.len() as f64;
        let mean_x = pts.iter().map(|p| p.0[0]).sum::<f64>() / n;
        let mean_y = pts.iter().map(|p| p.0[1]).sum::<f64>() / n;
        let mean_z = pts.iter().map(|p| p.1).sum::<f64>() / n;
        // Least-squares plane z = a·x + b·y + c in the robot frame.
        let (mut sxx, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0);
        for (p, z) in &pts {
            let (dx, dy, dz) = (p[0] - mean_x, p[1] - mean_y, z - mean_z);
            sxx += dx * dx;
            syy += dy * dy;
            sxz += dx * dz;
            syz += dy * dz;
        }
        let a = if sxx > 1e-9 { sxz / sxx } else { 0.0 };
        let b = if syy > 1e-9 { syz / syy } else { 0.0 };
        self.pitch = -a.atan();
        self.roll = b.atan();
        self.height = mean_z - a * mean_x - b * mean_y + self.vehicle.base_height_m;
    }

    /// `world_from_robot`, with the suspension's mean heave.
    pub fn world_from_robot(&self) -> Rigid {
        let heave = self.corners.iter().map(|c| c.sprung).sum::<f64>() / self.corners.len() as f64;
        Rigid::from_ypr(self.state.yaw, self.pitch, self.roll, [self.state.x, self.state.y, self.height + heave])
    }

    fn iso_step_at(&self, x: f64, y: f64) -> usize {
        let c = &self.world.config.classes[self.world.class_at(x, y)];
        IsoClass::from_letter(&c.iso_class).map_or(0, |k| k as usize)
    }

    /// Advances one IMU period under `command`, returning the sensor events due.
    pub fn advance(&mut self, command: &Command) -> Vec<SensorEvent> {
        let dt_imu = 1.0 / self.sensors.imu_rate_hz;
        let substeps = self.sensors.physics_substeps;
        let dt = dt_imu / substeps as f64;
        let mut heave_accel = 0.0;
        let track = self.vehicle.track_m;
        let (mut pitch_rate_susp, mut roll_rate_susp) = (0.0, 0.0);
        for _ in 0..substeps {
            let iso = self.iso_step_at(self.state.x, self.state.y);
            self.state.step(&self.vehicle, command, iso, dt);
            for (i, &p) in self.vehicle.contact_points_m.iter().enumerate() {
                let w = self.state.to_world(p);
                let class = self.world.class_at(w[0], w[1]);
                // The class's profile, scaled by the roughness field where the wheel is.
                let factor = self.world.roughness_factor(w[0], w[1]);
                let road_before = factor * self.world.profile_height(class, i, self.arc_m[i]);
                // Each contact rolls forward at the body speed plus the yaw contribution.
                let v = (self.state.vx - self.state.yaw_rate * p[1]).hypot(self.state.vy + self.state.yaw_rate * p[0]);
                self.arc_m[i] += v * dt;
                let road_after = factor * self.world.profile_height(class, i, self.arc_m[i]);
                self.corners[i].step(&self.vehicle.suspension, road_before, road_after, dt);
            }
            let n = self.corners.len() as f64;
            heave_accel += self.corners.iter().map(|c| c.sprung_acceleration).sum::<f64>() / n / substeps as f64;
            // Body rates from the corners' sprung velocities (front/back, left/right differences).
            let (mut front, mut back, mut left, mut right) = (vec![], vec![], vec![], vec![]);
            for (c, p) in self.corners.iter().zip(&self.vehicle.contact_points_m) {
                if p[0] > 0.5 * self.vehicle.wheelbase_m {
                    front.push(c.sprung_velocity)
                } else {
                    back.push(c.sprung_velocity)
                }
                if p[1] > 0.0 {
                    left.push(c.sprung_velocity)
                } else {
                    right.push(c.sprung_velocity)
                }
            }
            let mean = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
            pitch_rate_susp += (mean(&back) - mean(&front)) / self.vehicle.wheelbase_m / substeps as f64;
            roll_rate_susp += (mean(&left) - mean(&right)) / track / substeps as f64;
        }
        self.step += 1;
        self.previous_pitch = self.pitch;
        self.previous_roll = self.roll;
        self.update_attitude();
        let stamp_ns = self.stamp_ns();
        let mut events = vec![];
        // IMU: specific force in the body frame (gravity tilted by the terrain), heave, turning, throttle.
        let pitch_rate = (self.pitch - self.previous_pitch) / dt_imu + pitch_rate_susp;
        let roll_rate = (self.roll - self.previous_roll) / dt_imu + roll_rate_susp;
        let an = self.sensors.accel_noise_mps2;
        let gn = self.sensors.gyro_noise_rps;
        let rng = &mut self.rng;
        let accel = [
            self.state.accel - GRAVITY * self.pitch.sin() + an * rng.normal(),
            self.state.vx * self.state.yaw_rate + GRAVITY * self.roll.sin() * self.pitch.cos() + an * rng.normal(),
            GRAVITY * self.pitch.cos() * self.roll.cos() + heave_accel + an * rng.normal(),
        ];
        let gyro =
            [roll_rate + gn * rng.normal(), pitch_rate + gn * rng.normal(), self.state.yaw_rate + gn * rng.normal()];
        events.push(SensorEvent::Imu(ImuSample { stamp_ns, accel_mps2: accel, gyro_rps: gyro }));
        let rate = self.sensors.imu_rate_hz;
        if due(self.step, rate, self.sensors.shock_rate_hz) {
            let rear_left = self
                .vehicle
                .contact_points_m
                .iter()
                .enumerate()
                .filter(|(_, p)| p[1] > 0.0)
                .min_by(|a, b| a.1[0].total_cmp(&b.1[0]))
                .map_or(0, |(i, _)| i);
            let travel_m = self.corners[rear_left].travel_m() + self.sensors.shock_noise_m * self.rng.normal();
            events.push(SensorEvent::Shock { stamp_ns, travel_m });
        }
        if due(self.step, rate, self.sensors.odometry_rate_hz) {
            events.push(SensorEvent::Odometry(self.odometry(stamp_ns, 1.0 / self.sensors.odometry_rate_hz)));
        }
        if due(self.step, rate, self.sensors.camera.rate_hz) {
            events.push(SensorEvent::CameraDue { stamp_ns });
        }
        let range_rate = match self.sensors.range_sensor {
            RangeSensor::Lidar => self.sensors.lidar.rate_hz,
            RangeSensor::Depth => self.sensors.camera.rate_hz,
        };
        if due(self.step, rate, range_rate) {
            events.push(SensorEvent::RangeDue { stamp_ns });
        }
        events
    }

    fn odometry(&mut self, stamp_ns: i64, dt: f64) -> Odometry {
        // The error of the dead reckoning, integrated as the difference between the measured
        // motion along the estimated heading and the true motion: exactly zero when the
        // sensors are perfect, and kept across a safety driver's reset of the true pose.
        let s = &self.sensors;
        let (vx, vy, yaw_rate) = (self.state.vx, self.state.vy, self.state.yaw_rate);
        let scale = 1.0 + s.odometry_speed_scale_error;
        let measured = [
            vx * scale + s.odometry_speed_noise_mps * self.rng.normal(),
            vy * scale + s.odometry_speed_noise_mps * self.rng.normal(),
        ];
        let measured_yaw_rate =
            yaw_rate + s.odometry_yaw_rate_bias_rps + s.odometry_yaw_rate_noise_rps * self.rng.normal();
        self.measured_twist = [measured[0], measured[1], measured_yaw_rate];
        self.odometry_error[2] += (measured_yaw_rate - yaw_rate) * dt;
        let (yaw, estimated_yaw) = (self.state.yaw, self.state.yaw + self.odometry_error[2]);
        let (c, sn, ct, st) = (estimated_yaw.cos(), estimated_yaw.sin(), yaw.cos(), yaw.sin());
        self.odometry_error[0] += (c * measured[0] - sn * measured[1] - (ct * vx - st * vy)) * dt;
        self.odometry_error[1] += (sn * measured[0] + c * measured[1] - (st * vx + ct * vy)) * dt;
        let pose = self.odometry_pose();
        Odometry {
            stamp_ns,
            position_m: pose.translation,
            orientation: pose.quaternion(),
            linear_velocity_mps: [measured[0], measured[1], 0.0],
            angular_velocity_rps: [0.0, 0.0, measured_yaw_rate],
        }
    }

    /// The twist the odometry last measured: forward and sideways speed (m/s) and yaw rate (rad/s).
    pub fn measured_twist(&self) -> [f64; 3] {
        self.measured_twist
    }

    /// The odometry's error now: its position minus the true one (m), and its heading minus
    /// the true one (rad).
    pub fn odometry_error(&self) -> [f64; 3] {
        self.odometry_error
    }

    /// Where the robot's odometry puts it now (its last message's error on the current pose):
    /// the frame a robot maps and plans in.
    pub fn odometry_pose(&self) -> Rigid {
        let [x, y, yaw] = self.odometry_planar();
        Rigid::from_ypr(yaw, self.pitch, self.roll, [x, y, self.world_from_robot().translation[2]])
    }

    /// [`odometry_pose`](Self::odometry_pose) in the plane: x, y (m) and heading (rad).
    pub fn odometry_planar(&self) -> [f64; 3] {
        let e = self.odometry_error;
        [self.state.x + e[0], self.state.y + e[1], self.state.yaw + e[2]]
    }

    /// The world point at an odometry-frame point now (the two frames differ by the odometry's
    /// heading error about the robot and its position error): how the judge, the oracle and the
    /// benches look up the truth of a mapped cell.
    pub fn world_from_odometry(&self) -> Rigid {
        self.world_from_robot().compose(&self.odometry_pose().inverse())
    }

    /// `world_from_camera` now.
    pub fn world_from_camera(&self) -> Rigid {
        self.world_from_robot().compose(&self.sensors.camera.robot_from_camera())
    }

    pub fn render_camera(&self) -> RgbImage {
        render(&self.world, &self.sensors.camera, &self.world_from_camera(), self.seed ^ self.step)
    }

    /// [`render_camera`](Self::render_camera) (the same image) and the class seen at each pixel
    /// ([`crate::camera::SKY_CLASS`] for the sky).
    pub fn render_camera_with_classes(&self) -> (RgbImage, Vec<u8>) {
        crate::camera::render_with_classes(
            &self.world,
            &self.sensors.camera,
            &self.world_from_camera(),
            self.seed ^ self.step,
        )
    }

    /// Points of the range sensor now, in its own frame (lidar: x forward, z up;
    /// depth: the camera's optical frame), and the sensor's `robot_from_sensor`.
    pub fn range_scan(&self) -> (Vec<[f32; 3]>, Rigid) {
        match self.sensors.range_sensor {
            RangeSensor::Lidar => {
                let robot_from_lidar = Rigid::from_translation(self.sensors.lidar.position_m);
                (
                    scan_directions(
                        &self.world,
                        &self.sensors.lidar,
                        &self.lidar_directions,
                        &self.world_from_robot().compose(&robot_from_lidar),
                        self.seed ^ self.step.rotate_left(17),
                    ),
                    robot_from_lidar,
                )
            }
            RangeSensor::Depth => (
                depth_points(
                    &self.world,
                    &self.sensors.camera,
                    &self.sensors.depth,
                    &self.world_from_camera(),
                    self.seed ^ self.step.rotate_left(17),
                ),
                self.sensors.camera.robot_from_camera(),
            ),
        }
    }
}

/// A pure-pursuit waypoint follower at a fixed speed.
#[derive(Debug, Clone)]
pub struct WaypointFollower {
    pub waypoints: Vec<[f64; 2]>,
    pub lookahead_m: f64,
    pub speed_mps: f64,
    next: usize,
}

impl WaypointFollower {
    pub fn new(waypoints: Vec<[f64; 2]>, lookahead_m: f64, speed_mps: f64) -> Result<WaypointFollower> {
        if waypoints.len() < 2 {
            return Err(config_error("course", "need at least two waypoints"));
        }
        positive("follower.lookahead_m", lookahead_m)?;
        Ok(WaypointFollower { waypoints, lookahead_m, speed_mps, next: 0 })
    }

    /// Index of the waypoint being steered to.
    pub fn target_index(&self) -> usize {
        self.next
    }

    pub fn command(&mut self, state: &VehicleState, vehicle: &VehicleConfig) -> Command {
        let n = self.waypoints.len();
        for _ in 0..n {
            let w = self.waypoints[self.next];
            if (w[0] - state.x).hypot(w[1] - state.y) > self.lookahead_m {
                break;
            }
            self.next = (self.next + 1) % n;
        }
        let w = self.waypoints[self.next];
        let alpha = ((w[1] - state.y).atan2(w[0] - state.x) - state.yaw + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        let ld = (w[0] - state.x).hypot(w[1] - state.y).max(1e-3);
        match vehicle.kind {
            crate::vehicle::VehicleKind::Ackermann => Command {
                speed_mps: self.speed_mps,
                steer: (2.0 * vehicle.wheelbase_m * alpha.sin() / ld).atan(),
                lateral_mps: 0.0,
            },
            _ => {
                Command { speed_mps: self.speed_mps, steer: 2.0 * self.speed_mps * alpha.sin() / ld, lateral_mps: 0.0 }
            }
        }
    }
}

fn default_odometry_speed_noise() -> f64 {
    0.05
}

fn default_odometry_speed_scale_error() -> f64 {
    0.04
}

fn default_odometry_yaw_rate_bias() -> f64 {
    0.003
}

fn default_odometry_yaw_rate_noise() -> f64 {
    0.002
}

/// Expected vertical-vibration band power of a class at a speed, from the
/// suspension's frequency response: `∫ |H(2πf)|² · G_d(f/v) / v df / n_tracks`
/// over `[f_min, f_max]` (the IMU heave is the mean of independent corners).
pub fn expected_band_power(
    world: &World,
    vehicle: &VehicleConfig,
    class: usize,
    speed_mps: f64,
    f_min: f64,
    f_max: f64,
) -> f64 {
    if speed_mps <= 0.0 {
        return 0.0;
    }
    let gd = IsoClass::from_letter(&world.config.classes[class].iso_class).map_or(0.0, |k| k.gd_n0());
    let steps = 2000;
    let df = (f_max - f_min) / steps as f64;
    let corners = vehicle.contact_points_m.len() as f64;
    let mut sum = 0.0;
    for i in 0..steps {
        let f = f_min + (i as f64 + 0.5) * df;
        let n = f / speed_mps;
        // The world's profiles hold spatial frequencies in [0.05, 10] cycles/m.
        if !(0.05..=10.0).contains(&n) || f <= 0.0 {
            continue;
        }
        let gain = vehicle.suspension.acceleration_gain(std::f64::consts::TAU * f);
        sum += gain * gain * crate::road_profile::displacement_psd(gd, n) / speed_mps * df;
    }
    sum / corners
}

/// The weighted vertical band power a roughness configuration's `az` band-power terms see on a
/// class at a speed, where the roughness field's factor is 1 (elsewhere it scales by the factor's
/// square: the profile's amplitude scales by the factor). Other terms are ignored.
pub fn expected_weighted_band_power(
    world: &World,
    vehicle: &VehicleConfig,
    class: usize,
    speed_mps: f64,
    roughness: &salon_core::roughness::RoughnessConfig,
) -> f64 {
    let mut sum = 0.0;
    for t in &roughness.terms {
        if t.signal == salon_core::roughness::Signal::Az && t.kind == salon_core::roughness::TermKind::BandPower {
            let nyquist = roughness.imu_rate_hz / 2.0;
            sum += t.weight
                * expected_band_power(world, vehicle, class, speed_mps, t.f_min_hz.max(0.0), t.f_max_hz.min(nyquist));
        }
    }
    sum
}

/// The roughness a weighted band power reads as: `clip((Σ w·BP − offset) / scale)`.
pub fn roughness_of_band_power(weighted: f64, roughness: &salon_core::roughness::RoughnessConfig) -> f64 {
    ((weighted - roughness.offset) / roughness.scale).clamp(roughness.clip_min, roughness.clip_max)
}

/// Ground-truth roughness of a class at a speed where the roughness field's factor is 1, through
/// a vertical-only roughness configuration (see [`expected_weighted_band_power`]).
pub fn expected_roughness(
    world: &World,
    vehicle: &VehicleConfig,
    class: usize,
    speed_mps: f64,
    roughness: &salon_core::roughness::RoughnessConfig,
) -> f64 {
    roughness_of_band_power(expected_weighted_band_power(world, vehicle, class, speed_mps, roughness), roughness)
}
