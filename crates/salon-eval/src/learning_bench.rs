//! `salon bench buffer` (the paper's Table II) and `salon bench adapt` (how fast the cost
//! ranking of the terrains in view becomes right).

use crate::truth::SimTruth;
use anyhow::{Context, Result};
use salon_core::buffer::{BufferConfig, EvictionPolicy, ExperienceBuffer};
use salon_core::gp::ZScore;
use salon_core::Salon;
use salon_nav::metrics::kendall_tau;
use salon_pipeline::robots::{engine_config, for_world};
use salon_pipeline::sim_drive::{open_loop_drive, prior_clicks, prior_describer, OpenLoopDrive};
use salon_vision::spec::BackboneSpec;
use std::fmt::Write as _;

struct BufferScenario {
    name: &'static str,
    world: &'static str,
    seed: u64,
    speed: fn(f64, f64) -> f64,
}

/// Table II: the same stream of experience through a FIFO buffer and through the class × speed
/// balanced one, compared by the average pairwise distance of what each keeps.
pub fn bench_buffer(seconds: f64, capacity: usize, backbone: &BackboneSpec) -> Result<String> {
    let scenarios = [
        BufferScenario { name: "offroad, 40 % of top speed", world: "offroad", seed: 11, speed: |_, _| 0.4 },
        BufferScenario {
            name: "offroad, speed rising from 20 % to 80 %",
            world: "offroad",
            seed: 12,
            speed: |t, total| 0.2 + 0.6 * (t / total).min(1.0),
        },
        BufferScenario { name: "urban wheelchair, 60 %", world: "urban", seed: 13, speed: |_, _| 0.6 },
    ];
    let mut text = format!("## salon bench buffer --seconds {seconds} --capacity {capacity}\n\n");
    text.push_str(
        "| scenario | experience offered | FIFO | class × speed balanced | balanced / FIFO |\n|---|---|---|---|---|\n",
    );
    for s in &scenarios {
        let robot = for_world(s.world, None)?;
        let vision = prior_describer(s.world, 1000, &robot, backbone)?;
        let mut salon = Salon::new(engine_config(&robot, vision.residual_max), vision.k())?;
        let mut offered: Vec<(Vec<f32>, f64, f64)> = vec![];
        let speed = |t: f64| (s.speed)(t, seconds);
        let drive = OpenLoopDrive {
            world: s.world,
            robot: &robot,
            seed: s.seed,
            duration_s: seconds,
            speed_fraction: &speed,
            vision_every_scans: 2,
            update_every_scans: 5,
            clicks: &[],
        };
        open_loop_drive(&drive, &vision, &mut salon, &mut |_, update, _| {
            offered.extend(update.offered.iter().cloned());
            Ok(())
        })?;
        let k = vision.k();
        let rows: Vec<f64> = offered
            .iter()
            .flat_map(|(d, v, r)| d.iter().map(|&x| x as f64).chain([*v, *r]).collect::<Vec<_>>())
            .collect();
        anyhow::ensure!(!offered.is_empty(), "scenario `{}` offered no experience", s.name);
        let stats = ZScore::of_columns(&rows, k + 2, 1e-6);
        let mut distance = vec![];
        for eviction in [EvictionPolicy::Fifo, EvictionPolicy::Balanced] {
            let mut buffer = ExperienceBuffer::new(BufferConfig { capacity, eviction, ..BufferConfig::default() }, k)?;
            for (d, v, r) in &offered {
                buffer.offer(d, *v, *r)?;
            }
            distance.push(buffer.average_pairwise_distance(&stats)?);
        }
        let _ = writeln!(
            text,
            "| {} | {} windows | {:.2} | {:.2} | {:.2} |",
            s.name,
            offered.len(),
            distance[0],
            distance[1],
            distance[1] / distance[0]
        );
    }
    Ok(text)
}

/// Seconds of driving until the learned cost ranking of the terrain classes in view agrees
/// with the true ranking (Kendall τ ≥ `tau`) and keeps agreeing for `hold_s`.
pub fn bench_adapt(
    world: &str,
    seeds: &[u64],
    seconds: f64,
    tau: f64,
    hold_s: f64,
    backbone: &BackboneSpec,
) -> Result<String> {
    let robot = for_world(world, None)?;
    let vision = prior_describer(world, 1000, &robot, backbone)?;
    let clicks = prior_clicks(world, 1000, &robot, &vision)?;
    let mut text = format!(
        "## salon bench adapt --world {world} --seeds {} --seconds {seconds}\n\n",
        seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",")
    );
    let _ = writeln!(text, "Learning from scratch (one click on a tree of a prior world's frame), open loop at 40 % of top speed; the ranking of the non-lethal classes with at least 20 known cells, against their true roughness at the costmap's speed.\n");
    text.push_str(&format!(
        "| seed | first τ ≥ {tau} | τ ≥ {tau} held for {hold_s} s from | τ at the end | classes ranked at the end |\n|---|---|---|---|---|\n"
    ));
    let mut held_times = vec![];
    for &seed in seeds {
        let mut salon = Salon::new(engine_config(&robot, vision.residual_max), vision.k())?;
        let mut series: Vec<(f64, Option<f64>, usize)> = vec![];
        let mut truth: Option<SimTruth> = None;
        let drive = OpenLoopDrive {
            world,
            robot: &robot,
            seed,
            duration_s: seconds,
            speed_fraction: &|_| 0.4,
            vision_every_scans: 2,
            update_every_scans: 5,
            clicks: &clicks,
        };
        open_loop_drive(&drive, &vision, &mut salon, &mut |t, update, sim| {
            // Tabulated once: the world does not change during the drive.
            let truth = truth.get_or_insert_with(|| SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness));
            let classes = &sim.world.config.classes;
            let maps = &update.maps;
            // The maps are in the odometry's frame: each cell's truth is where it truly is.
            let world_from_odometry = sim.world_from_odometry();
            let mut sum = vec![0.0; classes.len()];
            let mut count = vec![0usize; classes.len()];
            for j in 0..maps.size[1] {
                for i in 0..maps.size[0] {
                    let idx = maps.index([i, j]);
                    if !maps.known[idx] || maps.ood[idx] {
                        continue;
                    }
                    let p = world_from_odometry.apply([
                        maps.origin_m[0] + (i as f64 + 0.5) * maps.resolution_m,
                        maps.origin_m[1] + (j as f64 + 0.5) * maps.resolution_m,
                        0.0,
                    ]);
                    let c = sim.world.class_at(p[0], p[1]);
                    sum[c] += maps.cost[idx] as f64;
                    count[c] += 1;
                }
            }
            let ranked: Vec<usize> = (0..classes.len()).filter(|&c| !classes[c].lethal && count[c] >= 20).collect();
            let learned: Vec<f64> = ranked.iter().map(|&c| sum[c] / count[c] as f64).collect();
            let true_r: Vec<f64> = ranked.iter().map(|&c| truth.class_roughness(c, maps.cost_speed_mps)).collect();
            series.push((t, kendall_tau(&learned, &true_r), ranked.len()));
            Ok(())
        })?;
        let ok = |v: Option<f64>| v.is_some_and(|x| x >= tau);
        let first = series.iter().find(|s| ok(s.1)).map(|s| s.0);
        let held = series
            .iter()
            .enumerate()
            .find(|(i, s)| {
                ok(s.1)
                    && series[*i..].iter().take_while(|q| q.0 <= s.0 + hold_s).all(|q| ok(q.1))
                    && series.last().is_some_and(|l| l.0 >= s.0 + hold_s)
            })
            .map(|(_, s)| s.0);
        if let Some(h) = held {
            held_times.push(h);
        }
        let last = series.last().context("no map update")?;
        let fmt = |v: Option<f64>| v.map_or("never".to_string(), |x| format!("{x:.1} s"));
        let _ = writeln!(
            text,
            "| {seed} | {} | {} | {} | {} |",
            fmt(first),
            fmt(held),
            last.1.map_or("–".into(), |x| format!("{x:.2}")),
            last.2
        );
    }
    if !held_times.is_empty() {
        held_times.sort_by(f64::total_cmp);
        let _ = writeln!(
            text,
            "\nMedian over the seeds that got there: **{:.1} s** of driving ({} of {}).",
            held_times[held_times.len() / 2],
            held_times.len(),
            seeds.len()
        );
    }
    Ok(text)
}
