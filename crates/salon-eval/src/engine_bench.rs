//! `salon bench engine`: the map update of the GP engine, fast path against the exact one.
//!
//! The workload is the recorded state of a closed-loop run (`salon demo --save-state`, committed
//! in `crates/salon-core/tests/data/closed_loop_state`): its experience buffer (408 rows) and the
//! descriptors of its known cells, laid cyclically over a 250 × 250 map of 0.2 m (the reference
//! ATV's grid) so that every cell is known. An update predicts the cost GP at the planner's two
//! cost speeds (30 % and 80 % of the ATV's 10 m/s) and the speed GP at R_max, then CVaR, the
//! speedmap's max-pool and the OOD mask. `python3 tools/bench/gp_sklearn.py` runs the same
//! three predictions with scikit-learn.

use anyhow::{Context, Result};
use salon_core::bev::{BevMap, FusionConfig, MapConfig};
use salon_core::buffer::{BufferConfig, ExperienceBuffer};
use salon_core::gp::GpConfig;
use salon_core::maps::{descriptors_from_bytes, predict_maps_at, Maps, MapsConfig, OodConfig, TraversabilityModel};
use salon_core::rng::SeededRng;
use salon_core::SalonConfig;
use std::fmt::Write as _;
use std::time::Instant;

pub const RECORDED_BUFFER: &[u8] = include_bytes!("../../salon-core/tests/data/closed_loop_state/experience.bin");
/// A longer recording: the same demo with a 2,000-row buffer (`buffer_capacity = 2000`), which
/// ended with 1,562 data rows.
pub const RECORDED_LARGE_BUFFER: &[u8] =
    include_bytes!("../../salon-core/tests/data/closed_loop_state_1562/experience.bin");
pub const RECORDED_DESCRIPTORS: &[u8] = include_bytes!("../../salon-core/tests/data/closed_loop_state/descriptors.bin");

/// The planner's two cost speeds in the benchmark (the ATV's loop).
pub const COST_SPEEDS_MPS: [f64; 2] = [3.0, 8.0];
pub const ALPHA_S: f64 = 0.3;

/// The speedmap's R_max: the ATV's (its profile's `salon.maps.r_max`; `tools/bench/gp_sklearn.py`
/// holds the same number). Read once: the timed updates must not parse the profile.
pub fn r_max() -> f64 {
    static R_MAX: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *R_MAX.get_or_init(|| {
        salon_pipeline::robots::load("atv").map_or(SalonConfig::default().maps.r_max, |atv| atv.salon.maps.r_max)
    })
}

/// The engine's settings for the benchmark: the engine's defaults at the ATV's R_max and top speed.
fn settings(fast: bool) -> (GpConfig, GpConfig, MapsConfig, OodConfig) {
    let c = SalonConfig::default();
    let mut maps = c.maps.clone();
    maps.r_max = r_max();
    maps.max_velocity_mps = 10.0;
    let mut ood = c.ood.clone();
    ood.threshold = 1.0;
    (GpConfig { fast, ..c.cost_gp }, GpConfig { fast, ..c.speed_gp }, maps, ood)
}

/// The recorded 408-row buffer; for more rows, the recorded 1,562-row one, topped up with
/// jittered copies of its data rows (descriptors ×(1 ± 2 %), speed ± 0.3 m/s, roughness ×(1 ± 10 %)).
pub fn buffer_with_rows(rows: usize) -> Result<ExperienceBuffer> {
    let recorded = ExperienceBuffer::from_bytes(RECORDED_BUFFER, BufferConfig::default())?;
    if rows <= recorded.data_count() {
        return Ok(recorded);
    }
    let recorded = ExperienceBuffer::from_bytes(
        RECORDED_LARGE_BUFFER,
        BufferConfig { capacity: 2000, ..BufferConfig::default() },
    )?;
    if rows <= recorded.data_count() {
        return Ok(recorded);
    }
    let mut buffer = ExperienceBuffer::new(BufferConfig { capacity: rows, ..BufferConfig::default() }, 8)?;
    let data: Vec<_> = recorded.rows().iter().filter(|r| !r.is_label).cloned().collect();
    for r in recorded.rows().iter().filter(|r| r.is_label) {
        buffer.add_label(&r.descriptor, r.speed_mps as f64, r.roughness as f64)?;
    }
    let mut rng = SeededRng::new(7);
    for i in 0..rows {
        let r = &data[i % data.len()];
        let (d, s, q) = if i < data.len() {
            (r.descriptor.clone(), r.speed_mps as f64, r.roughness as f64)
        } else {
            let d = r.descriptor.iter().map(|&v| v * (1.0 + 0.02 * rng.normal() as f32)).collect();
            (
                d,
                (r.speed_mps as f64 + 0.3 * rng.normal()).max(0.3),
                (r.roughness as f64 * (1.0 + 0.1 * rng.normal())).max(0.0),
            )
        };
        buffer.insert(&d, s, q)?;
    }
    Ok(buffer)
}

/// A 250 × 250 map of 0.2 m with every cell known, descriptors laid cyclically from the
/// recording, starting at `offset`.
pub fn full_map(offset: usize) -> Result<BevMap> {
    let (k, recorded) = descriptors_from_bytes(RECORDED_DESCRIPTORS)?;
    let map = MapConfig { resolution_m: 0.2, length_m: 50.0 };
    let mut bev = BevMap::new(&map, &FusionConfig::default(), k, [0.0, 0.0])?;
    let n = map.cells_per_side()?;
    let cells = recorded.len() / k;
    let mut points = Vec::with_capacity(n * n);
    let mut descriptors = Vec::with_capacity(n * n * k);
    for j in 0..n {
        for i in 0..n {
            points.push([-25.0 + 0.2 * (i as f64 + 0.5), -25.0 + 0.2 * (j as f64 + 0.5), 0.0]);
            let c = (offset + j * n + i) % cells;
            descriptors.extend_from_slice(&recorded[c * k..(c + 1) * k]);
        }
    }
    bev.fuse(0.0, &points, &descriptors, 0.0)?;
    Ok(bev)
}

/// One camera frame's worth of new observations: a wedge of about 5,000 cells ahead of the
/// robot, fused with other descriptors (so their values change).
pub fn fuse_frame(bev: &mut BevMap, frame: usize) -> Result<usize> {
    let (k, recorded) = descriptors_from_bytes(RECORDED_DESCRIPTORS)?;
    let cells = recorded.len() / k;
    let mut points = vec![];
    let mut descriptors = vec![];
    for j in 0..100 {
        for i in 0..50 {
            points.push([1.0 + 0.2 * (i as f64 + 0.5), -10.0 + 0.2 * (j as f64 + 0.5), 0.0]);
            let c = (frame * 7919 + j * 50 + i) % cells;
            descriptors.extend_from_slice(&recorded[c * k..(c + 1) * k]);
        }
    }
    bev.fuse(0.1 * (frame + 1) as f64, &points, &descriptors, 0.0)?;
    Ok(points.len())
}

/// Fits both GPs and makes the fast path's projections at the benchmark's conditions (the
/// refit's work, timed as the refit).
pub fn fit(buffer: &ExperienceBuffer, fast: bool) -> Result<TraversabilityModel> {
    let (cost, speed, maps, _) = settings(fast);
    let model =
        TraversabilityModel::fit(buffer, &cost, &speed, &maps)?.context("the benchmark buffer is too small to fit")?;
    model.prepare(&COST_SPEEDS_MPS, maps.r_max)?;
    Ok(model)
}

pub fn update(bev: &BevMap, model: &TraversabilityModel) -> Result<Maps> {
    let (_, _, maps, ood) = settings(true);
    Ok(predict_maps_at(bev, Some(model), &COST_SPEEDS_MPS, ALPHA_S, &maps, &ood)?)
}

struct Timing {
    setting: String,
    cells: usize,
    rows: usize,
    ms: Vec<f64>,
}

impl Timing {
    fn median(&self) -> f64 {
        let mut v = self.ms.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
    fn min(&self) -> f64 {
        self.ms.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

fn time<T>(
    repeats: usize,
    mut setup: impl FnMut() -> Result<T>,
    mut run: impl FnMut(T) -> Result<()>,
) -> Result<Vec<f64>> {
    let mut out = vec![];
    for _ in 0..repeats.max(1) {
        let input = setup()?;
        let t = Instant::now();
        run(input)?;
        out.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(out)
}

/// Largest and 99th-percentile absolute differences.
fn spread(a: &[f32], b: &[f32]) -> (f64, f64) {
    let mut d: Vec<f64> = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).collect();
    d.sort_by(f64::total_cmp);
    let p99 = d.get((d.len() as f64 * 0.99) as usize).copied().unwrap_or(0.0);
    (d.last().copied().unwrap_or(0.0), p99)
}

pub fn run(repeats: usize, exact_repeats: usize, json: bool, row_counts: &[usize]) -> Result<()> {
    let cells = 250 * 250;
    let bev = full_map(0)?;
    let mut timings = vec![];
    for &rows in row_counts {
        let buffer = buffer_with_rows(rows)?;
        let n = buffer.data_count();
        let fast = fit(&buffer, true)?;
        // Each repeat is the first update of a freshly fitted model (every cell predicted),
        // which takes over the cache memory of the model before it, as the engine's refit does.
        let mut previous = fast.clone();
        let mut ms = vec![];
        for _ in 0..repeats.max(1) {
            let model = fast.clone();
            model.reuse_cache_of(&previous);
            let t = Instant::now();
            update(&bev, &model)?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            previous = model;
        }
        timings.push(Timing { setting: "full update, fast".into(), cells, rows: n, ms });
        if rows == 400 {
            let ms = time(repeats, || Ok(()), |_| fit(&buffer, true).map(drop))?;
            timings.push(Timing {
                setting: "refit (both GPs and the fast path's projections)".into(),
                cells: 0,
                rows: n,
                ms,
            });
            // Incremental: the same model, one camera frame of changed cells.
            let warm = fast.clone();
            let mut moving = bev.clone();
            update(&moving, &warm)?;
            let mut changed = 0;
            let mut ms = vec![];
            for frame in 1..=repeats.max(1) {
                changed = fuse_frame(&mut moving, frame)?;
                let t = Instant::now();
                update(&moving, &warm)?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            timings.push(Timing {
                setting: format!("incremental update ({changed} changed cells)"),
                cells,
                rows: n,
                ms,
            });
        }
        if exact_repeats > 0 {
            let exact = fit(&buffer, false)?;
            let ms = time(exact_repeats, || Ok(exact.clone()), |m| update(&bev, &m).map(drop))?;
            timings.push(Timing { setting: "full update, exact".into(), cells, rows: n, ms });
        }
    }
    // Accuracy of the fast path against the exact one, on the benchmark's map.
    let buffer = buffer_with_rows(400)?;
    let (f, e) = (update(&bev, &fit(&buffer, true)?)?, update(&bev, &fit(&buffer, false)?)?);
    let range =
        |v: &[f32]| v.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) - v.iter().fold(f32::INFINITY, |a, &b| a.min(b));
    let (cost_max, cost_p99) = spread(f.cost(), e.cost());
    let (speed_max, speed_p99) = spread(f.speed_mps(), e.speed_mps());
    if json {
        for t in &timings {
            println!(
                "{{\"setting\":\"{}\",\"cells\":{},\"rows\":{},\"ms_median\":{:.3},\"ms_min\":{:.3},\"threads\":{}}}",
                t.setting,
                t.cells,
                t.rows,
                t.median(),
                t.min(),
                rayon::current_num_threads()
            );
        }
        println!(
            "{{\"setting\":\"accuracy\",\"cost_max\":{cost_max:.3e},\"cost_p99\":{cost_p99:.3e},\"cost_range\":{:.3},\"speed_max\":{speed_max:.3e},\"speed_p99\":{speed_p99:.3e},\"speed_range\":{:.3},\"ood_identical\":{}}}",
            range(e.cost()),
            range(e.speed_mps()),
            f.ood() == e.ood()
        );
        return Ok(());
    }
    let mut text = String::new();
    let (cost_rank, speed_rank) = fit(&buffer, true)?.fast_ranks();
    let _ = writeln!(
        text,
        "SIMD: {}, threads: {}; fast-path pivots at 400 rows: cost GP {}, speed GP {}\n",
        salon_core::simd::isa().name(),
        rayon::current_num_threads(),
        cost_rank.unwrap_or(0),
        speed_rank.unwrap_or(0)
    );
    let _ = writeln!(text, "| setting | cells | rows | median | best |\n|---|---|---|---|---|");
    for t in &timings {
        let _ =
            writeln!(text, "| {} | {} | {} | {:.1} ms | {:.1} ms |", t.setting, t.cells, t.rows, t.median(), t.min());
    }
    let _ = writeln!(
        text,
        "\nFast against exact (400 rows): costmap max {cost_max:.2e} (p99 {cost_p99:.2e}) of a range {:.3}; speedmap max {speed_max:.2e} m/s (p99 {speed_p99:.2e}) of a range {:.2}; OOD masks identical: {}",
        range(e.cost()),
        range(e.speed_mps()),
        f.ood() == e.ood()
    );
    print!("{text}");
    Ok(())
}
