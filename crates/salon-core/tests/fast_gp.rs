//! The fast GP path against the exact one, on the recorded state of a closed-loop run
//! (`salon demo --save-state`): the experience buffer and the known cells' descriptors.

use salon_core::bev::{BevMap, FusionConfig, MapConfig};
use salon_core::buffer::{BufferConfig, ExperienceBuffer};
use salon_core::config::SalonConfig;
use salon_core::gp::GpConfig;
use salon_core::maps::{descriptors_from_bytes, predict_maps_at, Maps, TraversabilityModel};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/");

fn recorded(dir: &str, capacity: usize) -> (ExperienceBuffer, Vec<f32>) {
    let buffer = std::fs::read(format!("{DIR}{dir}/experience.bin")).unwrap();
    let descriptors = std::fs::read(format!("{DIR}{dir}/descriptors.bin")).unwrap();
    let buffer = ExperienceBuffer::from_bytes(&buffer, BufferConfig { capacity, ..BufferConfig::default() }).unwrap();
    let (k, d) = descriptors_from_bytes(&descriptors).unwrap();
    assert_eq!(k, buffer.descriptor_len());
    (buffer, d)
}

fn model(buffer: &ExperienceBuffer, fast: bool) -> TraversabilityModel {
    let c = SalonConfig::default();
    TraversabilityModel::fit(
        buffer,
        &GpConfig { fast, ..c.cost_gp.clone() },
        &GpConfig { fast, ..c.speed_gp.clone() },
        &c.maps,
    )
    .unwrap()
    .unwrap()
}

/// A map with the recorded descriptors laid cyclically, every cell known.
fn map(descriptors: &[f32], side: usize) -> BevMap {
    let res = 0.2;
    let mut bev = BevMap::new(
        &MapConfig { resolution_m: res, length_m: res * side as f64 },
        &FusionConfig::default(),
        8,
        [0.0, 0.0],
    )
    .unwrap();
    let half = 0.5 * res * side as f64;
    let cells = descriptors.len() / 8;
    let mut points = vec![];
    let mut d = vec![];
    for j in 0..side {
        for i in 0..side {
            points.push([-half + res * (i as f64 + 0.5), -half + res * (j as f64 + 0.5), 0.0]);
            let c = (j * side + i) % cells;
            d.extend_from_slice(&descriptors[c * 8..c * 8 + 8]);
        }
    }
    bev.fuse(0.0, &points, &d, 0.0).unwrap();
    bev
}

fn maps(bev: &BevMap, model: &TraversabilityModel) -> Maps {
    let c = SalonConfig::default();
    let mut m = c.maps.clone();
    m.r_max = 0.3;
    m.max_velocity_mps = 10.0;
    let mut ood = c.ood.clone();
    ood.threshold = 1.0;
    predict_maps_at(bev, Some(model), &[3.0, 8.0], 0.3, &m, &ood).unwrap()
}

fn range(v: &[f32]) -> f64 {
    let (lo, hi) = v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    (hi - lo) as f64
}

fn worst(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max)
}

#[test]
fn fast_means_and_sigmas_match_the_exact_path_on_a_recorded_buffer() {
    for (dir, capacity) in [("closed_loop_state", 400), ("closed_loop_state_1562", 2000)] {
        let (buffer, descriptors) = recorded(dir, capacity);
        let (fast, exact) = (model(&buffer, true), model(&buffer, false));
        for (which, conditions) in [("cost", vec![3.0, 8.0]), ("speed", vec![0.3])] {
            for &c in &conditions {
                // α = 0 gives the mean; the spread at α > 0 gives σ (Sigma form): both in z-units
                // times the column's std, so compare the risk-adjusted values directly.
                let at = |m: &TraversabilityModel, alpha: f64| -> Vec<f64> {
                    match which {
                        "cost" => m.cost(&descriptors, c, alpha, salon_core::risk::CvarForm::Sigma).unwrap(),
                        _ => m.speed(&descriptors, c, alpha, salon_core::risk::CvarForm::Sigma).unwrap().unwrap(),
                    }
                };
                let (mf, me) = (at(&fast, 0.0), at(&exact, 0.0));
                let factor = salon_core::risk::cvar_factor(0.5);
                let (sf, se) = (at(&fast, 0.5), at(&exact, 0.5));
                let std = {
                    let t = buffer.table();
                    let col = if which == "cost" { 9 } else { 8 };
                    let v: Vec<f64> = t.chunks_exact(10).map(|r| r[col]).collect();
                    let mean = v.iter().sum::<f64>() / v.len() as f64;
                    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt() + 1e-6
                };
                let mut mean_err = 0.0f64;
                let mut sigma_err = 0.0f64;
                for i in 0..mf.len() {
                    mean_err = mean_err.max((mf[i] - me[i]).abs() / std);
                    let (sig_f, sig_e) = ((sf[i] - mf[i]) / factor / std, (se[i] - me[i]) / factor / std);
                    sigma_err = sigma_err.max((sig_f - sig_e).abs());
                }
                assert!(mean_err < 1e-3, "{dir} {which} at {c}: mean off by {mean_err:.2e} z");
                assert!(sigma_err < 1e-2, "{dir} {which} at {c}: σ off by {sigma_err:.2e} z");
            }
        }
        // The maps built from them: within 1 % of their range, the same OOD and lethal cells.
        let bev = map(&descriptors, 80);
        let (f, e) = (maps(&bev, &fast), maps(&bev, &exact));
        assert!(worst(f.cost(), e.cost()) <= 0.01 * range(e.cost()), "{dir}: costmap");
        assert!(worst(&f.costs_at[0].1, &e.costs_at[0].1) <= 0.01 * range(&e.costs_at[0].1), "{dir}: costmap at 8 m/s");
        assert!(worst(f.speed_mps(), e.speed_mps()) <= 0.01 * range(e.speed_mps()), "{dir}: speedmap");
        assert_eq!(f.ood(), e.ood());
        let lethal = |m: &Maps| m.cost().iter().map(|&c| c >= 0.95).collect::<Vec<_>>();
        assert_eq!(lethal(&f), lethal(&e), "{dir}: lethal cells");
    }
}

#[test]
fn the_fast_maps_are_the_same_at_any_thread_count_and_when_updated_incrementally() {
    let (buffer, descriptors) = recorded("closed_loop_state", 400);
    let fitted = model(&buffer, true);
    let bev = map(&descriptors, 100);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| maps(&bev, &fitted.clone()))
    };
    let one = run(1);
    for threads in [2, 3, 4] {
        assert_eq!(run(threads), one, "{threads} threads");
    }
    // Incremental: a warm model (cache filled), part of the map re-observed, predicted again,
    // equals a cold model on the same map.
    let warm = fitted.clone();
    let mut moving = bev.clone();
    maps(&moving, &warm);
    let points: Vec<[f64; 3]> =
        (0..400).map(|i| [0.1 + 0.2 * (i % 20) as f64, 0.1 + 0.2 * (i / 20) as f64, 0.0]).collect();
    let d: Vec<f32> =
        (0..400).flat_map(|i| descriptors[(i * 31 % 4000) * 8..(i * 31 % 4000) * 8 + 8].to_vec()).collect();
    moving.fuse(1.0, &points, &d, 0.0).unwrap();
    let incremental = maps(&moving, &warm);
    let cold = maps(&moving, &fitted.clone());
    assert_eq!(incremental, cold);
    assert_ne!(incremental.cost(), one.cost(), "the re-observed cells changed");
}

#[test]
fn a_model_that_takes_over_an_old_cache_predicts_as_a_fresh_one() {
    let (small, descriptors) = recorded("closed_loop_state", 400);
    let (large, _) = recorded("closed_loop_state_1562", 2000);
    let bev = map(&descriptors, 60);
    let old = model(&small, true);
    let before = maps(&bev, &old);
    // Another model (another buffer) on the same map: none of the old cache's values may leak.
    let new = model(&large, true);
    new.reuse_cache_of(&old);
    let reused = maps(&bev, &new);
    assert_eq!(reused, maps(&bev, &model(&large, true)));
    assert_ne!(reused.cost(), before.cost(), "the two models differ, so a stale cache would show");
}

#[test]
fn a_condition_not_asked_for_while_cells_changed_is_predicted_afresh_later() {
    let (buffer, descriptors) = recorded("closed_loop_state", 400);
    let fitted = model(&buffer, true);
    let c = SalonConfig::default();
    let mut bev = map(&descriptors, 60);
    let (alpha, form) = (c.maps.cost_alpha, c.maps.cvar_form);
    let keyed = |bev: &BevMap, warm: &TraversabilityModel, speeds: &[f64]| {
        let (cells, d) = bev.known_cells();
        let keys: Vec<usize> = cells.iter().map(|&cell| bev.grid().buffer_index(cell)).collect();
        warm.costs(&d, speeds, alpha, form, Some((&keys, bev.grid().cell_count()))).unwrap()
    };
    // Both speeds cached; then cells change while only 3 m/s is asked for; then 8 m/s again.
    let warm = fitted.clone();
    keyed(&bev, &warm, &[3.0, 8.0]);
    let points: Vec<[f64; 3]> =
        (0..100).map(|i| [0.1 + 0.2 * (i % 10) as f64, 0.1 + 0.2 * (i / 10) as f64, 0.0]).collect();
    let d: Vec<f32> =
        (0..100).flat_map(|i| descriptors[(i * 37 % 4000) * 8..(i * 37 % 4000) * 8 + 8].to_vec()).collect();
    bev.fuse(1.0, &points, &d, 0.0).unwrap();
    keyed(&bev, &warm, &[3.0]);
    let later = keyed(&bev, &warm, &[8.0]);
    let cold = keyed(&bev, &fitted.clone(), &[8.0]);
    assert_eq!(later, cold, "the 8 m/s values of the changed cells must not be the old ones");
}
