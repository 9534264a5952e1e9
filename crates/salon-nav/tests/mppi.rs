//! MPPI in closed loop with its own motion model as the plant: it must reach the target, go
//! around lethal cells, prefer cheap terrain, respect speed limits, and give the same bits on
//! any thread count.

use salon_nav::motion::{MotionKind, MotionModel, PlannerState};
use salon_nav::mppi::{Mppi, MppiConfig};
use salon_nav::nav_map::{CellValue, NavMap};

fn atv() -> MotionModel {
    MotionModel {
        kind: MotionKind::Ackermann,
        wheelbase_m: 2.0,
        max_steer_rad: 0.5,
        max_yaw_rate_rps: 1.5,
        max_speed_mps: 6.0,
        max_reverse_mps: 0.0,
        max_lateral_mps: 0.0,
        max_accel_mps2: 3.0,
        speed_lag_s: 0.5,
        steer_lag_s: 0.2,
    }
}

const FREE: CellValue = CellValue { cost_low: 0.1, cost_high: 0.1, speed_limit_mps: 10.0, lethal: false };

/// A 60 m × 40 m map of free cells around x ∈ [−10, 50], y ∈ [−20, 20], with `paint` applied.
fn map(paint: impl Fn(f64, f64) -> Option<CellValue>) -> NavMap {
    let mut m = NavMap::new([120, 80], 0.5, [-10.0, -20.0], [1.0, 5.0], FREE, FREE).unwrap();
    for j in 0..80 {
        for i in 0..120 {
            let c = m.cell_centre([i, j]);
            if let Some(v) = paint(c[0], c[1]) {
                m.set([i, j], v).unwrap();
            }
        }
    }
    m
}

fn config() -> MppiConfig {
    MppiConfig { samples: 512, horizon_steps: 30, footprint_m: [-0.5, 2.5, -0.8, 0.8], ..MppiConfig::default() }
}

/// Drives `steps` control cycles of 0.1 s; returns the states visited.
fn drive(mppi: &mut Mppi, map: &NavMap, start: PlannerState, target: [f64; 2], steps: usize) -> Vec<PlannerState> {
    let model = mppi.model().clone();
    let mut s = start;
    let mut path = vec![];
    for _ in 0..steps {
        let plan = mppi.plan(&s, map, target);
        model.step(&mut s, &plan.control, 0.1);
        path.push(s);
    }
    path
}

fn footprint_touches(map: &NavMap, config: &MppiConfig, s: &PlannerState, what: impl Fn(CellValue) -> bool) -> bool {
    let (sn, cs) = (s.yaw as f64).sin_cos();
    config.footprint_points_m().iter().any(|p| {
        let (px, py) = (p[0] as f64, p[1] as f64);
        what(map.value_at(s.x as f64 + cs * px - sn * py, s.y as f64 + sn * px + cs * py))
    })
}

fn distance(s: &PlannerState, t: [f64; 2]) -> f64 {
    (s.x as f64 - t[0]).hypot(s.y as f64 - t[1])
}

#[test]
fn reaches_a_target_on_open_ground() {
    let m = map(|_, _| None);
    let mut mppi = Mppi::new(config(), atv()).unwrap();
    let path = drive(&mut mppi, &m, PlannerState::default(), [30.0, 8.0], 120);
    let closest = path.iter().map(|s| distance(s, [30.0, 8.0])).fold(f64::INFINITY, f64::min);
    assert!(closest < 2.0, "closest approach {closest:.2} m");
    assert!(path.iter().all(|s| s.speed <= 6.0 + 1e-4));
}

#[test]
fn goes_around_a_lethal_block() {
    let block = |x: f64, y: f64| (8.0..14.0).contains(&x) && (-2.5..2.5).contains(&y);
    let m = map(|x, y| block(x, y).then_some(CellValue { lethal: true, ..FREE }));
    let cfg = config();
    let mut mppi = Mppi::new(cfg.clone(), atv()).unwrap();
    let path = drive(&mut mppi, &m, PlannerState { speed: 2.0, ..Default::default() }, [25.0, 0.0], 150);
    let hits = path.iter().filter(|s| footprint_touches(&m, &cfg, s, |c| c.lethal)).count();
    assert_eq!(hits, 0, "the footprint touched lethal cells in {hits} steps");
    assert!(path.iter().any(|s| distance(s, [25.0, 0.0]) < 2.5), "never reached the target");
}

#[test]
fn prefers_cheap_terrain_to_the_straight_line() {
    // A costly band across the direct route, with a cheap gap on one side.
    let rough = CellValue { cost_low: 1.0, cost_high: 1.0, ..FREE };
    let m = map(|x, y| ((8.0..16.0).contains(&x) && (-6.0..3.0).contains(&y)).then_some(rough));
    let cfg = config();
    let mut mppi = Mppi::new(cfg.clone(), atv()).unwrap();
    let path = drive(&mut mppi, &m, PlannerState { speed: 2.0, ..Default::default() }, [25.0, 0.0], 150);
    let in_band = path.iter().filter(|s| footprint_touches(&m, &cfg, s, |c| c.cost_low > 0.5)).count();
    // Straight through, about 16 steps at 4 m/s would have the footprint on the band; going round,
    // a corner of the footprint may clip its edge for a few steps.
    assert!(in_band <= 5, "{in_band} steps with the footprint on the costly band");
    assert!(path.iter().any(|s| distance(s, [25.0, 0.0]) < 2.5));
}

#[test]
fn keeps_under_the_speed_limit() {
    let m = map(|_, _| Some(CellValue { speed_limit_mps: 2.0, ..FREE }));
    let mut mppi = Mppi::new(config(), atv()).unwrap();
    let path = drive(&mut mppi, &m, PlannerState::default(), [45.0, 0.0], 100);
    let late: Vec<f32> = path[40..].iter().map(|s| s.speed).collect();
    let mean = late.iter().sum::<f32>() / late.len() as f32;
    assert!((1.2..=2.3).contains(&mean), "mean speed {mean:.2} m/s under a 2 m/s limit");
}

#[test]
fn an_omnidirectional_base_steps_sideways() {
    let model = MotionModel {
        kind: MotionKind::Omnidirectional,
        wheelbase_m: 0.6,
        max_steer_rad: 0.0,
        max_yaw_rate_rps: 1.0,
        max_speed_mps: 1.5,
        max_reverse_mps: 0.0,
        max_lateral_mps: 1.0,
        max_accel_mps2: 1.5,
        speed_lag_s: 0.25,
        steer_lag_s: 0.2,
    };
    let m = map(|_, _| None);
    let cfg = MppiConfig { footprint_m: [-0.45, 0.45, -0.3, 0.3], weights: smoothness_free(), ..config() };
    let mut mppi = Mppi::new(cfg, model).unwrap();
    let path = drive(&mut mppi, &m, PlannerState::default(), [0.0, 3.0], 60);
    let end = path.last().unwrap();
    assert!(distance(end, [0.0, 3.0]) < 0.6, "ended at ({:.2}, {:.2})", end.x, end.y);
    assert!(path.iter().any(|s| s.lateral > 0.3), "never used the sideways channel");
}

fn smoothness_free() -> salon_nav::mppi::CostWeights {
    salon_nav::mppi::CostWeights { smoothness: [0.1, 0.1, 0.1], ..Default::default() }
}

#[test]
fn same_bits_on_any_thread_count() {
    let m = map(|x, y| ((x * 0.7).sin() * (y * 0.3).cos() > 0.5).then_some(CellValue { cost_low: 0.8, ..FREE }));
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut mppi = Mppi::new(config(), atv()).unwrap();
            let path = drive(&mut mppi, &m, PlannerState::default(), [30.0, 5.0], 20);
            (path.iter().map(|s| [s.x.to_bits(), s.y.to_bits()]).collect::<Vec<_>>(), mppi.nominal().to_vec())
        })
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    // A different seed gives a different plan.
    let mut other = Mppi::new(MppiConfig { seed: 7, ..config() }, atv()).unwrap();
    let path = drive(&mut other, &m, PlannerState::default(), [30.0, 5.0], 20);
    assert_ne!(path.iter().map(|s| [s.x.to_bits(), s.y.to_bits()]).collect::<Vec<_>>(), a.0);
}

#[test]
fn bad_configuration_names_the_field() {
    let bad = MppiConfig { samples: 1, ..config() };
    assert!(Mppi::new(bad, atv()).err().unwrap().to_string().contains("mppi.samples"));
    let bad = MppiConfig { noise: [1.0, -0.1, 0.0], ..config() };
    assert!(Mppi::new(bad, atv()).err().unwrap().to_string().contains("mppi.noise[1]"));
    let bad = MppiConfig { footprint_points: [0, 2], ..config() };
    assert!(Mppi::new(bad, atv()).err().unwrap().to_string().contains("mppi.footprint_points"));
}
