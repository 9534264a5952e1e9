//! `salon bench mppi`: one MPPI iteration on a synthetic map, at the CMU
//! off-road setting (4,096 samples × 75 steps, footprint cost) and at the
//! setting of the numpy reference run (2,048 × 50, point cost). The map and
//! rollouts are the ones `tools/bench/mppi_numpy.py` builds, so the two can be
//! run side by side.

use anyhow::{Context, Result};
use salon_nav::motion::{MotionModel, PlannerState};
use salon_nav::mppi::{Mppi, MppiConfig};
use salon_nav::nav_map::{CellValue, NavMap};
use std::time::Instant;

/// 200 × 200 cells of 0.5 m around the origin: smooth cost waves, speed limits from 2 to 8 m/s,
/// and a sparse lattice of lethal cells (the same formulas as the numpy script).
pub fn synthetic_map() -> Result<NavMap> {
    let free = CellValue { cost_low: 0.1, cost_high: 0.1, speed_limit_mps: 5.0, lethal: false };
    let mut map = NavMap::new([200, 200], 0.5, [-50.0, -50.0], [2.0, 8.0], free, free)?;
    for j in 0..200 {
        for i in 0..200 {
            let (fi, fj) = (i as f64, j as f64);
            let low = 0.25 + 0.2 * (0.21 * fi).sin() * (0.17 * fj).cos();
            map.set(
                [i, j],
                CellValue {
                    cost_low: low as f32,
                    cost_high: (1.8 * low) as f32,
                    speed_limit_mps: (2.0 + 6.0 * (0.5 + 0.5 * (0.05 * fi + 0.07 * fj).sin())) as f32,
                    lethal: (i * 7 + j * 13) % 97 == 0,
                },
            )?;
        }
    }
    Ok(map)
}

/// The ATV's planner model (its profile's), without reverse (the numpy twin clamps speed to
/// [0, top speed]).
pub fn atv_model() -> Result<MotionModel> {
    let atv = salon_pipeline::robots::load("atv")?;
    let planner = atv.planner.context("the ATV's profile has no [planner]")?;
    Ok(MotionModel { max_reverse_mps: 0.0, ..planner })
}

/// Median and minimum wall time (ms) of `iterations` planning iterations after 3 warm-up ones.
fn time_iterations(samples: usize, horizon: usize, points: [usize; 2], iterations: usize) -> Result<(f64, f64)> {
    let map = synthetic_map()?;
    // No motion-primitive samples: the numpy twin has none.
    let config = MppiConfig {
        samples,
        horizon_steps: horizon,
        footprint_points: points,
        primitive_samples: 0,
        ..MppiConfig::default()
    };
    let mut mppi = Mppi::new(config, atv_model()?)?;
    let state = PlannerState { speed: 3.0, ..PlannerState::default() };
    let mut times = vec![];
    for n in 0..iterations + 3 {
        let t = Instant::now();
        std::hint::black_box(mppi.plan(&state, &map, [30.0, 10.0]));
        if n >= 3 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], times[0]))
}

pub fn bench_mppi(iterations: usize) -> Result<()> {
    let iterations = iterations.max(1);
    println!("## salon bench mppi --iterations {iterations}\n");
    println!("threads: {}\n", rayon::current_num_threads());
    println!("| setting | footprint points | median per iteration | best |");
    println!("|---|---|---|---|");
    for (samples, horizon, points) in [(4096, 75, [3, 2]), (2048, 50, [1, 1]), (4096, 75, [1, 1])] {
        let (median, best) = time_iterations(samples, horizon, points, iterations)?;
        println!("| {samples} samples × {horizon} steps | {} | {median:.2} ms | {best:.2} ms |", points[0] * points[1]);
    }
    Ok(())
}
