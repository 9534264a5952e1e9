//! The simulator's sensors against what physics and geometry say they must read.

use salon_core::roughness::spectral::{Detrend, Integration, Welch};
use salon_core::transform::Rigid;
use salon_sim::camera::CameraConfig;
use salon_sim::lidar::{scan, LidarConfig};
use salon_sim::sim::{expected_band_power, SensorConfig, SensorEvent, Simulator};
use salon_sim::vehicle::{Command, VehicleConfig, VehicleState};
use salon_sim::world::{Object, ObjectShape, World, WorldConfig};

/// A flat world made of one class, without objects.
fn uniform(class: &str, seed: u64) -> World {
    let mut c = WorldConfig::offroad();
    c.size_m = 100.0;
    c.course_radius_m = 20.0;
    c.texture_resolution_m = 0.2;
    c.hill_amplitude_m = 0.0;
    c.ground = vec![salon_sim::world::GroundPatch { class: class.into(), weight: 1.0 }];
    c.trail_class = class.into();
    c.objects.clear();
    // One roughness everywhere: the physics tests compare with the class's expected response.
    c.roughness_field.variation = 0.0;
    World::generate(c, seed).unwrap()
}

fn sensors_without_noise() -> SensorConfig {
    SensorConfig { accel_noise_mps2: 0.0, gyro_noise_rps: 0.0, shock_noise_m: 0.0, ..SensorConfig::default() }
}

#[test]
fn a_known_object_appears_where_the_pinhole_model_projects_it() {
    let mut world = uniform("short_grass", 1);
    let tarp = world.config.class_index("tarp").unwrap();
    world.add_object(Object {
        class: tarp,
        shape: ObjectShape::Box,
        centre_m: [60.0, 52.0],
        size_m: [2.0, 2.0],
        height_m: 1.5,
    });
    // Fixed exposure and clear air, so that a pixel is its surface's albedo times its shade.
    let cam = CameraConfig { noise: 0.0, exposure_strength: 0.0, haze_distance_m: 0.0, ..CameraConfig::default() };
    let robot = Rigid::from_ypr(0.0, 0.0, 0.0, [50.0, 50.0, 0.6]);
    let world_from_camera = robot.compose(&cam.robot_from_camera());
    let image = salon_sim::camera::render(&world, &cam, &world_from_camera, 0);
    let k = cam.intrinsics();
    // The centre of the box's front face, in the optical frame, projected by hand.
    let p = world_from_camera.inverse().apply([59.0, 52.0, 0.75]);
    let (u, v) = (k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy);
    assert_eq!(k.project(p), Some([u, v]));
    assert!(u > 0.0 && u < 320.0 && v > 0.0 && v < 240.0, "projection ({u}, {v}) outside the image");
    // Pixel centres at integers: the pixel a point lands on is the nearest one.
    let px = |u: f64, v: f64| {
        let i = (v.round() as usize * image.width + u.round() as usize) * 3;
        [image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]]
    };
    // The face towards the camera is a wall facing −x, drawn at 0.75 of its column's albedo.
    let c = px(u, v);
    let albedo = world.albedo_at(59.1, 52.0);
    for k in 0..3 {
        let expected = 0.75 * albedo[k] as f64;
        assert!((c[k] as f64 - expected).abs() <= 6.0, "pixel at the projected tarp is {c:?}, its albedo {albedo:?}");
    }
    // The object is to the left of the image centre (positive y is left), and grass is green below it.
    assert!(u < k.cx);
    let below = px(u, (v + 60.0).min(239.0));
    assert!(below[1] > below[0], "ground below the object is {below:?}");
    // Sky at the top.
    let sky = px(160.0, 2.0);
    assert!(sky[2] > 200 && sky[2] > sky[0], "sky is {sky:?}");
}

#[test]
fn a_tall_object_shades_the_ground_away_from_the_sun_as_far_as_its_shadow_reaches() {
    let mut world = uniform("trail", 2);
    world.add_object(Object {
        class: world.config.class_index("tree").unwrap(),
        shape: ObjectShape::Cylinder,
        centre_m: [50.0, 50.0],
        size_m: [1.0, 1.0],
        height_m: 6.0,
    });
    let light = world.config.light.clone();
    let (elevation, azimuth) = (light.sun_elevation_deg.to_radians(), light.sun_azimuth_deg.to_radians());
    // On flat ground the shadow of a 6 m pole reaches 6 / tan(elevation) from it, away from the sun.
    let reach = 6.0 / elevation.tan();
    let (n, res) = (world.cells, world.config.resolution_m);
    let light_at = |d: f64| {
        let (x, y) = (50.0 - d * azimuth.cos(), 50.0 - d * azimuth.sin());
        world.light[(y / res) as usize * n + (x / res) as usize] as f64
    };
    let shadow = light.ambient / (light.ambient + (1.0 - light.ambient) * elevation.sin());
    for d in [1.5, 0.5 * reach, reach - 1.0] {
        assert!((light_at(d) - shadow).abs() < 1e-6, "{d} m behind the pole: light {}, shadow {shadow}", light_at(d));
    }
    for d in [reach + 1.5, -3.0] {
        assert!((light_at(d) - 1.0).abs() < 1e-6, "{d} m from the pole (beyond its shadow): light {}", light_at(d));
    }
    // The baked albedo is darker in the shadow by the same ratio, give or take the texture.
    let mean_albedo = |d0: f64, d1: f64| {
        let mut sum = 0.0;
        for k in 0..20 {
            let d = d0 + (d1 - d0) * k as f64 / 19.0;
            let a = world.albedo_at(50.0 - d * azimuth.cos(), 50.0 - d * azimuth.sin());
            sum += a.iter().map(|&v| v as f64).sum::<f64>();
        }
        sum
    };
    let ratio = mean_albedo(1.5, reach - 1.0) / mean_albedo(reach + 1.5, reach + 5.0);
    assert!((ratio - shadow).abs() < 0.2, "shadowed / lit albedo {ratio}, light ratio {shadow}");
}

#[test]
fn the_roughness_field_scales_the_band_power_by_its_square() {
    // A field so wide that it is one factor over the drive, and strong enough to matter.
    let mut c = uniform("rough_gravel", 3).config.clone();
    c.roughness_field = salon_sim::world::RoughnessFieldConfig { variation: 1.2, scale_m: 2000.0 };
    let world = World::generate(c, 3).unwrap();
    let factors: Vec<f64> = (0..=12).map(|k| world.roughness_factor(20.0 + 4.0 * k as f64, 50.0)).collect();
    let f2 = factors.iter().map(|f| f * f).sum::<f64>() / factors.len() as f64;
    assert!((f2 - 1.0).abs() > 0.3, "this seed's factor² {f2} is too near 1 to test the field");
    let ci = world.config.class_index("rough_gravel").unwrap();
    let expected = f2 * expected_band_power(&world, &VehicleConfig::atv(), ci, 4.0, 2.0, 30.0);
    let a = az(&drive_straight(world, 4.0, 12.0, 4));
    let s = Welch::new(100, 50, Detrend::Constant).unwrap().psd(&a[100..], 100.0).unwrap();
    let measured = s.band_power(2.0, 30.0, Integration::Trapezoid);
    assert!((0.6..1.5).contains(&(measured / expected)), "measured {measured}, expected {expected} (factor² {f2})");
}

#[test]
fn lidar_ranges_on_flat_ground_follow_the_beam_geometry() {
    let world = uniform("trail", 2);
    let cfg = LidarConfig {
        beams: 4,
        min_elevation_deg: -30.0,
        max_elevation_deg: -15.0,
        azimuth_steps: 8,
        range_noise_m: 0.0,
        ..LidarConfig::default()
    };
    let ground = world.ground_height(50.0, 50.0);
    let height = 1.8;
    let pose = Rigid::from_ypr(0.3, 0.0, 0.0, [50.0, 50.0, ground + height]);
    let points = scan(&world, &cfg, &pose, 0);
    assert_eq!(points.len(), 32);
    for p in points {
        let r = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) as f64).sqrt();
        let el = (p[2] as f64 / r).asin();
        let expected = height / (-el).sin();
        assert!((r - expected).abs() < 0.02, "range {r} at elevation {}° vs {expected}", el.to_degrees());
    }
}

fn drive_straight(world: World, speed: f64, seconds: f64, seed: u64) -> Vec<SensorEvent> {
    let start = VehicleState { speed_actuator: speed, vx: speed, ..VehicleState::at(20.0, 50.0, 0.0) };
    let mut sim = Simulator::new(world, VehicleConfig::atv(), sensors_without_noise(), start, seed).unwrap();
    let cmd = Command { speed_mps: speed, steer: 0.0, lateral_mps: 0.0 };
    (0..(seconds * 100.0) as usize).flat_map(|_| sim.advance(&cmd)).collect()
}

fn az(events: &[SensorEvent]) -> Vec<f64> {
    events.iter().filter_map(|e| if let SensorEvent::Imu(i) = e { Some(i.accel_mps2[2]) } else { None }).collect()
}

#[test]
fn vertical_vibration_matches_the_suspension_response_to_the_iso_profile() {
    for (class, speed) in [("rough_gravel", 3.0), ("rough_gravel", 6.0), ("mud", 5.0)] {
        let world = uniform(class, 3);
        let ci = world.config.class_index(class).unwrap();
        let expected = expected_band_power(&world, &VehicleConfig::atv(), ci, speed, 2.0, 30.0);
        let a = az(&drive_straight(world, speed, 12.0, 4));
        let w = Welch::new(100, 50, Detrend::Constant).unwrap();
        let s = w.psd(&a[100..], 100.0).unwrap();
        let measured = s.band_power(2.0, 30.0, Integration::Trapezoid);
        let ratio = measured / expected;
        assert!((0.6..1.5).contains(&ratio), "{class} at {speed} m/s: measured {measured}, expected {expected}");
    }
}

#[test]
fn rough_terrain_and_speed_shake_more() {
    let bp = |class: &str, speed: f64| {
        let a = az(&drive_straight(uniform(class, 5), speed, 6.0, 6));
        Welch::new(100, 50, Detrend::Constant).unwrap().psd(&a[100..], 100.0).unwrap().band_power(
            2.0,
            30.0,
            Integration::Trapezoid,
        )
    };
    let (trail, gravel_slow, gravel_fast) = (bp("trail", 4.0), bp("rough_gravel", 2.0), bp("rough_gravel", 6.0));
    assert!(gravel_slow > 5.0 * trail, "gravel {gravel_slow} vs trail {trail}");
    assert!(gravel_fast > 2.0 * gravel_slow, "gravel fast {gravel_fast} vs slow {gravel_slow}");
}

#[test]
fn the_same_seed_gives_the_same_streams_bit_for_bit() {
    let run = || {
        let mut world_cfg = WorldConfig::offroad();
        world_cfg.size_m = 120.0;
        world_cfg.course_radius_m = 20.0;
        world_cfg.texture_resolution_m = 0.2;
        let world = World::generate(world_cfg, 9).unwrap();
        let c = world.course[0];
        let mut sim =
            Simulator::new(world, VehicleConfig::atv(), SensorConfig::default(), VehicleState::at(c[0], c[1], 0.0), 9)
                .unwrap();
        let mut log = vec![];
        let mut images = vec![];
        let mut scans = vec![];
        for _ in 0..150 {
            for e in sim.advance(&Command { speed_mps: 3.0, steer: 0.1, lateral_mps: 0.0 }) {
                match e {
                    SensorEvent::CameraDue { .. } => images.push(sim.render_camera().rgb),
                    SensorEvent::RangeDue { .. } => {
                        scans.push(sim.range_scan().0.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>())
                    }
                    other => log.push(format!("{other:?}")),
                }
            }
        }
        (log, images, scans)
    };
    let (a, b) = (run(), run());
    assert!(!a.0.is_empty() && !a.1.is_empty() && !a.2.is_empty());
    assert_eq!(a, b);
}

/// The lidar's ray cast, single and through a scan's horizon, against a brute-force march in 2 mm
/// steps over the same columns: rays of scans from the course hit the same surface at the same
/// range, or miss in all three. (Rays that leave the world are left out: outside it the ground
/// continues smoothly, and a hit on the very border depends on the side the march lands.) The
/// single cast's block skips may overshoot a wall by a micrometre; the horizon's walk does not.
#[test]
fn ray_casts_agree_with_a_fine_march() {
    let world = World::generate(WorldConfig::preset("offroad").unwrap(), 4).unwrap();
    let cfg = LidarConfig { azimuth_steps: 16, ..LidarConfig::default() };
    let ceiling = world.max_surface_height() + 0.5;
    let size = world.config.size_m;
    let inside = |p: [f64; 3]| p[0] > 0.01 && p[1] > 0.01 && p[0] < size - 0.01 && p[1] < size - 0.01;
    let (mut hits, mut misses) = (0, 0);
    for (k, w) in world.course.iter().enumerate().step_by(5) {
        let origin = [w[0], w[1], world.ground_height(w[0], w[1]) + 1.8];
        let horizon = salon_sim::lidar::Horizon::new(&world, origin, cfg.max_range_m);
        for (b, d) in salon_sim::lidar::beam_directions(&cfg).iter().enumerate() {
            // Tilt the scan a little per waypoint and beam, as a pitching vehicle would.
            let tilt = 0.05 * ((k + b) % 5) as f64 - 0.1;
            let n = (d[0] * d[0] + d[1] * d[1] + (d[2] + tilt).powi(2)).sqrt();
            let dir = [d[0] / n, d[1] / n, (d[2] + tilt) / n];
            let at = |t: f64| [origin[0] + t * dir[0], origin[1] + t * dir[1], origin[2] + t * dir[2]];
            let mut slow = None;
            let mut t = 0.0;
            while t < cfg.max_range_m {
                let p = at(t);
                if !inside(p) {
                    break;
                }
                if p[2] <= world.surface_height(p[0], p[1]) {
                    slow = Some(t);
                    break;
                }
                t += 0.002;
            }
            if slow.is_none() && t < cfg.max_range_m {
                continue; // left the world
            }
            let single = salon_sim::lidar::ray_cast(&world, origin, dir, cfg.max_range_m, ceiling);
            let scanned = horizon.cast(&world, dir);
            match (single, scanned, slow) {
                (Some(a), Some(h), Some(b)) => {
                    // A grazing ray over bumpy ground can clip a column's corner for less than the
                    // march's step; then the cast's earlier hit must be inside that column.
                    let clipped = a < b && {
                        let p = at(a + 1e-6);
                        p[2] <= world.surface_height(p[0], p[1]) + 1e-9
                    };
                    assert!((a - b).abs() < 0.003 || clipped, "ray from {origin:?} along {dir:?}: {a} against {b}");
                    assert!((h - a).abs() < 1e-5, "ray from {origin:?} along {dir:?}: horizon {h} against {a}");
                    hits += 1;
                }
                (None, None, None) => misses += 1,
                other => panic!("ray from {origin:?} along {dir:?}: {other:?}"),
            }
        }
    }
    assert!(hits > 500 && misses > 150, "{hits} hits, {misses} misses");
}

/// Scans from beside, on and near the world's border: where the ground outside (the border's height
/// carried on) is stepped a cell at a time, the horizon and the single cast may land a step apart
/// (and so, within a step of the range's end, one may hit where the other runs out of range), but
/// otherwise they hit and miss alike, and rays that stay inside the world agree exactly.
#[test]
fn horizon_and_single_cast_agree_at_the_world_border() {
    let mut c = WorldConfig::offroad();
    (c.size_m, c.course_radius_m) = (60.0, 10.0);
    let world = World::generate(c, 7).unwrap();
    let cfg = LidarConfig { azimuth_steps: 90, ..LidarConfig::default() };
    let ceiling = world.max_surface_height() + 0.5;
    let size = world.config.size_m;
    let (mut inside, mut outside) = (0, 0);
    for origin in [[-6.0, 30.0], [0.0, 0.0], [30.0, 56.0], [4.0, 30.0], [65.0, 20.0]] {
        let origin = [origin[0], origin[1], world.ground_height(origin[0], origin[1]) + 1.8];
        let horizon = salon_sim::lidar::Horizon::new(&world, origin, cfg.max_range_m);
        for d in salon_sim::lidar::beam_directions(&cfg) {
            let single = salon_sim::lidar::ray_cast(&world, origin, d, cfg.max_range_m, ceiling);
            let scanned = horizon.cast(&world, d);
            match (single, scanned) {
                (Some(a), Some(h)) => {
                    let at = |t: f64| [origin[0] + t * d[0], origin[1] + t * d[1]];
                    let within = |p: [f64; 2]| p.iter().all(|&c| (0.5..size - 0.5).contains(&c));
                    let stays_inside = (0..=100).all(|k| within(at(a * k as f64 / 100.0)));
                    if stays_inside {
                        assert!((a - h).abs() < 1e-5, "ray from {origin:?} along {d:?}: {h} against {a}");
                        inside += 1;
                    } else {
                        assert!((a - h).abs() < 0.3, "ray from {origin:?} along {d:?}: {h} against {a}");
                        outside += 1;
                    }
                }
                (None, None) => {}
                (Some(t), None) | (None, Some(t)) if t > cfg.max_range_m - 0.3 => outside += 1,
                other => panic!("ray from {origin:?} along {d:?}: {other:?}"),
            }
        }
    }
    assert!(inside > 100 && outside > 100, "{inside} hits inside the world, {outside} outside");
}

/// Drives the ATV for `seconds` at `speed` with a fixed steering, on flat short grass; returns
/// the simulator and the odometry messages' count.
fn drive_with_odometry(sensors: SensorConfig, speed: f64, steer: f64, seconds: f64) -> (Simulator, usize) {
    let start = VehicleState { speed_actuator: speed, vx: speed, ..VehicleState::at(20.0, 50.0, 0.0) };
    let mut sim = Simulator::new(uniform("short_grass", 7), VehicleConfig::atv(), sensors, start, 8).unwrap();
    let cmd = Command { speed_mps: speed, steer, lateral_mps: 0.0 };
    let mut messages = 0;
    for _ in 0..(seconds * 100.0) as usize {
        messages += sim.advance(&cmd).iter().filter(|e| matches!(e, SensorEvent::Odometry(_))).count();
    }
    (sim, messages)
}

#[test]
fn the_odometry_drifts_by_its_scale_error_and_gyro_bias_and_is_the_truth_without_them() {
    let exact = SensorConfig::default().with_exact_odometry();
    // A wheel-speed scale error alone, driving straight: the odometry runs ahead by that
    // fraction of the distance, along the track.
    let (sim, _) =
        drive_with_odometry(SensorConfig { odometry_speed_scale_error: 0.02, ..exact.clone() }, 6.0, 0.0, 20.0);
    let distance = sim.state.x - 20.0;
    let e = sim.odometry_error();
    assert!(distance > 100.0, "drove {distance} m");
    assert!((e[0] - 0.02 * distance).abs() < 0.02 * 0.02 * distance, "error {e:?} after {distance} m");
    assert!(e[1].abs() < 1e-3 * distance && e[2] == 0.0, "error {e:?}");
    // A gyro bias alone: the heading is off by bias · time (exactly, summed per message), and
    // on a straight drive the position by ½ · bias · v · T² to the side.
    let bias = 0.001;
    let (sim, messages) =
        drive_with_odometry(SensorConfig { odometry_yaw_rate_bias_rps: bias, ..exact.clone() }, 6.0, 0.0, 30.0);
    let e = sim.odometry_error();
    let t = messages as f64 / sim.sensors.odometry_rate_hz;
    assert!((e[2] - bias * t).abs() < 1e-9, "heading error {} vs {}", e[2], bias * t);
    let speed = (sim.state.x - 20.0) / 30.0;
    let sideways = 0.5 * bias * speed * t * t;
    assert!((e[1] - sideways).abs() < 0.05 * sideways, "sideways error {} vs {sideways}", e[1]);
    // The odometry frame maps back onto the world: the odometry's pose lands on the true one.
    let back = sim.world_from_odometry().apply(sim.odometry_pose().translation);
    let truth = sim.world_from_robot().translation;
    assert!((0..3).all(|k| (back[k] - truth[k]).abs() < 1e-9), "{back:?} vs {truth:?}");
    // No errors: the odometry is the true pose, bit for bit, while turning.
    let (sim, _) = drive_with_odometry(exact, 5.0, 0.2, 15.0);
    assert_eq!(sim.odometry_error(), [0.0; 3]);
    assert_eq!(sim.odometry_pose().translation, sim.world_from_robot().translation);
}
