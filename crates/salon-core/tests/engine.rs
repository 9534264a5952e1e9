//! End-to-end behaviour of the `Salon` engine on a synthetic two-terrain world.

use salon_core::bev::MapConfig;
use salon_core::config::{RobotConfig, RoughnessSource};
use salon_core::pose::quaternion_from_yaw;
use salon_core::rng::SeededRng;
use salon_core::roughness::{RoughnessConfig, RoughnessSample};
use salon_core::{ImuSample, Label, Maps, Odometry, Salon, SalonConfig};

const SMOOTH: [f32; 3] = [5.0, 15.0, 15.0];
const ROUGH: [f32; 3] = [15.0, 5.0, 15.0];
const FOREIGN: [f32; 3] = [24.0, 24.0, 25.0]; // far from every centre: out of distribution
const TREE: [f32; 3] = [15.0, 15.0, 5.0];

/// Terrain by position: smooth for x < 10, rough beyond; a foreign object and a tree off the path.
fn terrain(x: f64, y: f64) -> [f32; 3] {
    if (3.0..7.0).contains(&x) && (5.0..9.0).contains(&y) {
        FOREIGN
    } else if (14.0..16.0).contains(&x) && (-8.0..-6.0).contains(&y) {
        TREE
    } else if x < 10.0 {
        SMOOTH
    } else {
        ROUGH
    }
}

fn config() -> SalonConfig {
    SalonConfig {
        map: MapConfig { resolution_m: 1.0, length_m: 60.0 },
        roughness: RoughnessConfig::vertical_only(2.0, 30.0, 0.5),
        robot: RobotConfig {
            tyre_points_m: vec![[0.5, 0.3, 0.0], [0.5, -0.3, 0.0], [-0.5, 0.3, 0.0], [-0.5, -0.3, 0.0]],
        },
        ..SalonConfig::default()
    }
}

fn scan(salon: &mut Salon, stamp_ns: i64) {
    let mut points = vec![];
    let mut descriptors = vec![];
    let mut x = -10.0;
    while x < 30.0 {
        let mut y = -10.0;
        while y < 10.0 {
            points.push([x, y, 0.0]);
            descriptors.extend_from_slice(&terrain(x, y));
            y += 0.25;
        }
        x += 0.25;
    }
    salon.push_points(stamp_ns, &points, &descriptors).unwrap();
}

/// Drives back and forth along y = 0 between x = −5 and x = 25 at several speeds.
/// Vibration amplitude grows with speed, and is 8× larger on rough terrain.
fn drive(salon: &mut Salon, seconds: f64) -> Vec<Maps> {
    let mut rng = SeededRng::new(1);
    let mut maps = vec![];
    let (mut x, mut dir) = (-5.0f64, 1.0f64);
    let dt = 0.01;
    let steps = (seconds / dt) as usize;
    for step in 0..steps {
        let t = step as f64 * dt;
        let stamp_ns = (t * 1e9).round() as i64;
        let speed = [1.0, 2.5, 4.0][(t / 20.0) as usize % 3];
        x += dir * speed * dt;
        if !(-5.0..=25.0).contains(&x) {
            dir = -dir;
        }
        let yaw = if dir > 0.0 { 0.0 } else { std::f64::consts::PI };
        if step % 2 == 0 {
            salon
                .push_odometry(Odometry {
                    stamp_ns,
                    position_m: [x, 0.0, 0.0],
                    orientation: quaternion_from_yaw(yaw),
                    linear_velocity_mps: [speed, 0.0, 0.0],
                    angular_velocity_rps: [0.0; 3],
                })
                .unwrap();
        }
        let amplitude = if terrain(x, 0.0) == ROUGH { 0.4 } else { 0.05 } * speed / 2.0;
        let az = 9.81 + amplitude * (std::f64::consts::TAU * 12.0 * t).sin() + 0.01 * rng.normal();
        salon.push_imu(ImuSample { stamp_ns, accel_mps2: [0.0, 0.0, az], gyro_rps: [0.0; 3] }).unwrap();
        // Maps at 2 Hz, a scan every second (the test keeps the GP work small).
        if step % 50 == 0 {
            if step % 100 == 0 {
                scan(salon, stamp_ns);
            }
            maps.push(salon.update(stamp_ns).unwrap().maps);
        }
    }
    maps
}

fn at(maps: &Maps, x: f64, y: f64) -> usize {
    maps.index(maps.cell_of([x, y]).expect("inside the map"))
}

fn run() -> (Salon, Vec<Maps>) {
    let mut salon = Salon::new(config(), 3).unwrap();
    salon.add_label(&Label { name: "tree".into(), descriptor: TREE.to_vec(), cost: 1.0 }).unwrap();
    let maps = drive(&mut salon, 60.0);
    (salon, maps)
}

#[test]
fn an_empty_buffer_gives_the_unknown_cell_defaults() {
    let mut salon = Salon::new(config(), 3).unwrap();
    scan(&mut salon, 0);
    let m = salon.update(0).unwrap().maps;
    let c = &salon.config().maps;
    assert!(m.cost().iter().all(|&v| v == c.unknown_cost as f32 || v == c.lethal_cost as f32));
    assert!(m.known().iter().any(|&k| k));
    assert!(m.speed_mps().iter().all(|&v| v == c.unknown_speed_mps as f32));
}

#[test]
fn the_engine_learns_that_rough_terrain_costs_more_and_must_be_driven_slower() {
    let (salon, maps) = run();
    let last = maps.last().unwrap();
    let buffer = salon.buffer();
    assert!(buffer.data_count() > 50, "only {} rows learned", buffer.data_count());
    assert_eq!(buffer.label_count(), 8);
    let smooth = last.cost()[at(last, 2.0, -3.0)];
    let rough = last.cost()[at(last, 20.0, -3.0)];
    assert!(rough > smooth + 0.2, "rough {rough} vs smooth {smooth}");
    let v_smooth = last.speed_mps()[at(last, 2.0, -3.0)];
    let v_rough = last.speed_mps()[at(last, 20.0, -3.0)];
    assert!(v_smooth > v_rough + 0.5, "speed limits: smooth {v_smooth}, rough {v_rough}");
    // The clicked tree is expensive although the robot never drove over one.
    let tree = last.cost()[at(last, 15.0, -7.0)];
    assert!(tree > rough, "tree {tree} vs rough {rough}");
    // Foreign object: out of distribution, lethal, flagged.
    let foreign = at(last, 5.0, 7.0);
    assert!(last.ood()[foreign] && last.cost()[foreign] == salon.config().maps.lethal_cost as f32);
    assert!(!last.ood()[at(last, 2.0, -3.0)]);
    // Never observed: the defaults.
    let outside = at(last, 40.0, 20.0);
    assert!(!last.known()[outside] && last.cost()[outside] == salon.config().maps.unknown_cost as f32);
    assert!(last.alpha_s < 1.0);
}

#[test]
fn same_inputs_give_the_same_maps_bit_for_bit_at_any_thread_count() {
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(run).1;
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(run).1;
    assert_eq!(one.len(), three.len());
    for (a, b) in one.iter().zip(&three) {
        let bits = |m: &Maps| m.cost().iter().chain(m.speed_mps()).map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a), bits(b));
        assert_eq!(a.ood(), b.ood());
    }
}

#[test]
fn roughness_windows_pair_with_the_cells_under_the_tyres_during_the_window() {
    let mut cfg = config();
    cfg.roughness_source = RoughnessSource::External;
    cfg.robot.tyre_points_m = vec![[0.0, 0.0, 0.0]];
    cfg.engine.tyre_samples_per_window = 2;
    cfg.map = MapConfig { resolution_m: 0.5, length_m: 60.0 };
    cfg.buffer.admit_every = 1;
    let mut salon = Salon::new(cfg, 3).unwrap();
    // Each x cell gets its own descriptor.
    let points: Vec<[f64; 3]> = (0..40).map(|i| [i as f64 * 0.5 + 0.25, 0.25, 0.0]).collect();
    let descriptors: Vec<f32> = (0..40).flat_map(|i| [i as f32, 1.0, 2.0]).collect();
    salon.push_points(0, &points, &descriptors).unwrap();
    // 10 m/s along x for one second.
    for i in 0..=10 {
        let t = i as f64 * 0.1;
        salon
            .push_odometry(Odometry {
                stamp_ns: (t * 1e9) as i64,
                position_m: [10.0 * t, 0.25, 0.0],
                orientation: [1.0, 0.0, 0.0, 0.0],
                linear_velocity_mps: [10.0, 0.0, 0.0],
                angular_velocity_rps: [0.0; 3],
            })
            .unwrap();
    }
    salon.push_roughness(RoughnessSample { start_ns: 0, end_ns: 1_000_000_000, roughness: 0.7 }).unwrap();
    let update = salon.update(1_000_000_000).unwrap();
    assert_eq!(update.stats.windows_admitted, 1);
    let row = &salon.buffer().rows()[0];
    // Poses at t = 0.25 s (x = 2.5 m, cell 5) and t = 0.75 s (x = 7.5 m, cell 15): mean descriptor 10.
    assert_eq!(row.descriptor, vec![10.0, 1.0, 2.0]);
    assert_eq!(row.roughness, 0.7);
    assert_eq!(row.speed_mps, 10.0);
}

#[test]
fn bad_input_is_refused_and_nothing_stored_is_lost() {
    let (mut salon, _) = run();
    let rows_before: Vec<_> = salon.buffer().rows().to_vec();
    assert!(
        salon.push_imu(ImuSample { stamp_ns: 0, accel_mps2: [0.0; 3], gyro_rps: [0.0; 3] }).is_err(),
        "time went backwards"
    );
    assert!(salon
        .push_imu(ImuSample { stamp_ns: i64::MAX / 2, accel_mps2: [f64::NAN, 0.0, 0.0], gyro_rps: [0.0; 3] })
        .is_err());
    assert!(salon.push_points(0, &[[0.0, 0.0, 0.0]], &[1.0, 2.0]).is_err(), "descriptor of the wrong length");
    assert!(salon.add_label(&Label { name: "x".into(), descriptor: vec![1.0], cost: 1.0 }).is_err());
    assert!(salon
        .push_odometry(Odometry {
            stamp_ns: 0,
            position_m: [0.0; 3],
            orientation: [1.0, 0.0, 0.0, 0.0],
            linear_velocity_mps: [0.0; 3],
            angular_velocity_rps: [0.0; 3]
        })
        .is_err());
    assert_eq!(salon.buffer().rows(), &rows_before[..]);
    assert!(Salon::new(SalonConfig { map: MapConfig { resolution_m: -1.0, length_m: 10.0 }, ..config() }, 3).is_err());
}

#[test]
fn a_legged_robot_learns_from_its_velocity_tracking_error() {
    // Stalls (measured speed far below the command) on "rough" cells, good tracking on "smooth" ones.
    let mut cfg = config();
    cfg.roughness_source = RoughnessSource::VelocityTracking;
    cfg.buffer.min_speed_mps = 0.0;
    let mut salon = Salon::new(cfg, 3).unwrap();
    assert!(salon.push_imu(ImuSample { stamp_ns: 0, accel_mps2: [0.0; 3], gyro_rps: [0.0; 3] }).is_ok());
    scan(&mut salon, 0);
    let mut x = -5.0;
    let mut last = None;
    for step in 0..3000 {
        let t = step as f64 * 0.02;
        let stamp_ns = (t * 1e9) as i64;
        x += 0.02 * 1.0;
        if x > 25.0 {
            x = -5.0;
        }
        let measured = if terrain(x, 0.0) == ROUGH { 0.2 } else { 0.95 };
        salon
            .push_odometry(Odometry {
                stamp_ns,
                position_m: [x, 0.0, 0.0],
                orientation: [1.0, 0.0, 0.0, 0.0],
                linear_velocity_mps: [1.0, 0.0, 0.0],
                angular_velocity_rps: [0.0; 3],
            })
            .unwrap();
        salon
            .push_velocity_tracking(stamp_ns, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[measured, 0.0, 0.0, 0.0, 0.0, 0.0])
            .unwrap();
        if step % 25 == 0 {
            last = Some(salon.update(stamp_ns).unwrap().maps);
        }
    }
    let m = last.unwrap();
    let (smooth, rough) = (m.cost()[at(&m, 2.0, -3.0)], m.cost()[at(&m, 20.0, -3.0)]);
    assert!(rough > smooth + 0.3, "rough {rough} vs smooth {smooth}");
    let mut imu_engine = Salon::new(config(), 3).unwrap();
    assert!(imu_engine.push_velocity_tracking(0, &[0.0; 6], &[0.0; 6]).is_err());
}

#[test]
fn the_costmap_at_another_speed_agrees_with_the_update_at_its_own_speed() {
    let (salon, maps) = run();
    let last = maps.last().unwrap();
    let again = salon.cost_at_speed(last, last.cost_speed_mps).unwrap();
    assert!(again == last.cost(), "the same speed must give the same costmap, bit for bit");
    // Rough terrain costs more at a higher speed (the buffer holds speeds 0.5–3 m/s).
    let slow = salon.cost_at_speed(last, 0.5).unwrap();
    let fast = salon.cost_at_speed(last, 3.0).unwrap();
    let rough = at(last, 20.0, -3.0);
    assert!(fast[rough] > slow[rough], "rough cell: {} at 3 m/s vs {} at 0.5 m/s", fast[rough], slow[rough]);
    assert!(salon.cost_at_speed(last, f64::NAN).is_err());
    // The speedmap at the update's own R_max is the update's; a larger tolerance allows more speed.
    let r_max = salon.config().maps.r_max;
    let same = salon.speed_at_r_max(last, r_max).unwrap().unwrap();
    assert!(same == last.speed_mps(), "the update's own R_max must give its speedmap, bit for bit");
    let strict = salon.speed_at_r_max(last, 0.5 * r_max).unwrap().unwrap();
    let lenient = salon.speed_at_r_max(last, 2.0 * r_max).unwrap().unwrap();
    assert!(lenient[rough] > strict[rough], "rough cell: {} vs {}", lenient[rough], strict[rough]);
    // A frozen copy of the learned model: the buffer no longer changes while driving.
    let rows = salon.buffer().len();
    let mut cfg = salon.config().clone();
    cfg.engine.learn = false;
    let mut frozen = Salon::new(cfg, 3).unwrap();
    frozen.replace_buffer(salon.buffer().clone()).unwrap();
    drive(&mut frozen, 10.0);
    assert_eq!(frozen.buffer().len(), rows);
    assert_eq!(frozen.alpha_s(), frozen.config().alpha.initial);
}

#[test]
fn descriptors_off_the_map_get_the_cost_and_ood_their_cells_get() {
    let (salon, maps) = run();
    let last = maps.last().unwrap();
    // The known cells' own descriptors, described off the map, at the update's speed: every cell
    // not OOD gets the costmap's value, bit for bit; the OOD rule is the cells' before the opening.
    let (cells, descriptors) = salon.bev().known_cells();
    let described = salon.describe_descriptors(&descriptors, last.cost_speed_mps).unwrap();
    let cost = described.cost.expect("a model after 60 s");
    let mut compared = 0;
    for (i, cell) in cells.iter().enumerate() {
        let idx = last.index(*cell);
        if !last.ood()[idx] && !described.ood[i] {
            assert_eq!(cost[i], last.cost()[idx], "cell {cell:?}");
            compared += 1;
        }
        if last.ood()[idx] {
            assert!(described.ood[i], "cell {cell:?} is OOD on the map (after the opening) but not alone");
        }
    }
    assert!(compared > 100, "{compared} cells compared");
    // The tree's label makes its look lethal-costly, smooth ground cheap; the foreign look is OOD.
    let d = salon.describe_descriptors(&[TREE, SMOOTH, FOREIGN].concat(), 1.0).unwrap();
    let c = d.cost.unwrap();
    assert!(c[0] > 0.8 && c[1] < 0.3, "tree {}, smooth {}", c[0], c[1]);
    assert_eq!(d.ood, vec![false, false, true]);
    assert!(salon.describe_descriptors(&[1.0, 2.0], 1.0).is_err(), "not a whole descriptor");
    assert!(salon.describe_descriptors(&[f32::NAN, 2.0, 3.0], 1.0).is_err());
    // No model yet: no cost, OOD still known.
    let fresh = Salon::new(config(), 3).unwrap();
    let d = fresh.describe_descriptors(&FOREIGN, 1.0).unwrap();
    assert_eq!((d.cost, d.ood), (None, vec![true]));
}

#[test]
fn the_gp_mean_is_the_costmap_without_its_risk_term() {
    let (salon, maps) = run();
    let speed = maps.last().unwrap().cost_speed_mps;
    let looks = [SMOOTH, ROUGH].concat();
    let mean = salon.mean_roughness(&looks, speed).unwrap().expect("a model after 60 s");
    let cvar = salon.describe_descriptors(&looks, speed).unwrap().cost.unwrap();
    // Rough ground's 8× vibration: its mean is higher; the CVaR (α_C > 0, σ > 0) lies above the
    // mean, by less than the distance between the two looks.
    assert!(mean[1] > mean[0] + 0.2, "means {mean:?}");
    for (c, m) in cvar.iter().zip(&mean) {
        assert!(*c as f64 >= *m - 1e-6 && (*c as f64) < m + 0.2, "cvar {c} vs mean {m}");
    }
    // With α_C = 0 the costmap's CVaR is the mean itself (scale 1, neither clamped nor lethal).
    let mut config = config();
    config.maps.cost_alpha = 0.0;
    let mut zero = Salon::new(config, 3).unwrap();
    zero.add_label(&Label { name: "tree".into(), descriptor: TREE.to_vec(), cost: 1.0 }).unwrap();
    drive(&mut zero, 60.0);
    let mean = zero.mean_roughness(&looks, speed).unwrap().unwrap();
    let cost = zero.describe_descriptors(&looks, speed).unwrap().cost.unwrap();
    for (c, m) in cost.iter().zip(&mean) {
        assert!((*c as f64 - m.max(0.0)).abs() < 1e-6, "cost {c} vs mean {m}");
    }
    assert!(salon.mean_roughness(&[1.0, 2.0], speed).is_err(), "not a whole descriptor");
    assert!(Salon::new(self::config(), 3).unwrap().mean_roughness(&SMOOTH, 1.0).unwrap().is_none());
}
