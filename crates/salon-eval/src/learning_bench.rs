//! `salon bench buffer` (the paper's Table II) and `salon bench adapt` (how fast the cost
//! ranking of the terrains in view becomes right).

use crate::truth::SimTruth;
use anyhow::{Context, Result};
use salon_core::buffer::{BufferConfig, EvictionPolicy, ExperienceBuffer};
use salon_core::gp::ZScore;
use salon_core::Salon;
use salon_nav::metrics::kendall_tau;
use salon_pipeline::robots::{engine_config, for_world};
use salon_pipeline::sim_source::{open_loop_drive, prior_clicks, prior_describer, OpenLoopDrive};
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
        let mut offered: Vec<salon_core::OfferedExperience> = vec![];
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
            .flat_map(|o| o.descriptor.iter().map(|&x| x as f64).chain([o.speed_mps, o.roughness]).collect::<Vec<_>>())
            .collect();
        anyhow::ensure!(!offered.is_empty(), "scenario `{}` offered no experience", s.name);
        let stats = ZScore::of_columns(&rows, k + 2, 1e-6);
        let mut distance = vec![];
        for eviction in [EvictionPolicy::Fifo, EvictionPolicy::Balanced] {
            let mut buffer = ExperienceBuffer::new(BufferConfig { capacity, eviction, ..BufferConfig::default() }, k)?;
            for o in &offered {
                buffer.offer(&o.descriptor, o.speed_mps, o.roughness)?;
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

/// When a score first held, and for how long: from the first update at which it held, the
/// seconds until it first failed again (to the end of the drive if it never did), and the first
/// time from which it held for `hold_s` without a break.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    pub first_s: Option<f64>,
    pub held_s: f64,
    pub held_long_from_s: Option<f64>,
}

/// [`Held`] of a series of (time, whether the score held then); `None` scores are not met.
pub fn held(series: &[(f64, bool)], hold_s: f64) -> Held {
    let end = series.last().map_or(0.0, |s| s.0);
    let first = series.iter().position(|s| s.1);
    let held_s = first.map_or(0.0, |i| {
        let fails = series[i..].iter().find(|s| !s.1).map_or(end, |s| s.0);
        fails - series[i].0
    });
    let held_long_from_s = series
        .iter()
        .enumerate()
        .find(|(i, s)| {
            s.1 && end >= s.0 + hold_s && series[*i..].iter().take_while(|q| q.0 <= s.0 + hold_s).all(|q| q.1)
        })
        .map(|(_, s)| s.0);
    Held { first_s: first.map(|i| series[i].0), held_s, held_long_from_s }
}

/// The adaptation score at one map update: Kendall τ-b between the learned and the true cost of
/// the classes driven on, the classes whose truths tie merged into one group (their learned costs
/// averaged), so that a perfect ranking scores 1; and, per look-alike pair of different truths,
/// whether the rougher one is costed higher, once both were driven on.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptScore {
    pub tau: Option<f64>,
    /// Truth groups ranked.
    pub groups: usize,
    /// Per look-alike pair: None until both were driven on (or when their truths tie).
    pub pairs: Vec<Option<bool>>,
}

/// The score of `learned` (per class: the mean learned cost over its known cells, None with too
/// few) against `truth` (per class), over the classes in `driven` (driven on long enough), for
/// the `pairs` given as class indices.
pub fn adapt_score(learned: &[Option<f64>], truth: &[f64], driven: &[bool], pairs: &[[usize; 2]]) -> AdaptScore {
    let ranked: Vec<usize> = (0..truth.len()).filter(|&c| driven[c] && learned[c].is_some()).collect();
    // Groups of equal truth, in order of first appearance.
    let mut groups: Vec<(f64, Vec<f64>)> = vec![];
    for &c in &ranked {
        let value = learned[c].unwrap_or(f64::NAN);
        match groups.iter_mut().find(|g| (g.0 - truth[c]).abs() <= 1e-9 * truth[c].abs().max(1e-12)) {
            Some(g) => g.1.push(value),
            None => groups.push((truth[c], vec![value])),
        }
    }
    let true_values: Vec<f64> = groups.iter().map(|g| g.0).collect();
    let learned_values: Vec<f64> = groups.iter().map(|g| g.1.iter().sum::<f64>() / g.1.len() as f64).collect();
    let pairs = pairs
        .iter()
        .map(|&[a, b]| {
            let known = |c: usize| driven[c] && learned[c].is_some();
            if !known(a) || !known(b) || truth[a] == truth[b] {
                return None;
            }
            let (smooth, rough) = if truth[a] < truth[b] { (a, b) } else { (b, a) };
            Some(learned[rough] > learned[smooth])
        })
        .collect();
    AdaptScore { tau: kendall_tau(&learned_values, &true_values), groups: groups.len(), pairs }
}

/// How fast the learned costs rank the terrains right: driving from scratch (one click on a tree
/// of a prior world's frame), open loop at 40 % of top speed, the score of [`adapt_score`] at
/// every map update over the non-lethal classes driven on for at least `min_rows` buffer rows
/// (rows offered while the robot was on the class) that have at least 20 known cells, against
/// their true roughness at the costmap's speed; when τ ≥ `tau` and each look-alike pair's order
/// are first met, how long they hold, and from when they hold `hold_s` without a break.
pub fn bench_adapt(
    world: &str,
    seeds: &[u64],
    seconds: f64,
    tau: f64,
    hold_s: f64,
    min_rows: usize,
    backbone: &BackboneSpec,
) -> Result<String> {
    let robot = for_world(world, None)?;
    let vision = prior_describer(world, 1000, &robot, backbone)?;
    let clicks = prior_clicks(world, 1000, &robot, &vision)?;
    let world_config = salon_pipeline::scenario::world_config(world)?;
    let class_index = |name: &str| world_config.classes.iter().position(|c| c.name == name);
    let pairs: Vec<[usize; 2]> =
        world_config.look_alikes.iter().filter_map(|[a, b]| Some([class_index(a)?, class_index(b)?])).collect();
    let pair_names: Vec<String> = world_config.look_alikes.iter().map(|[a, b]| format!("{b} > {a}")).collect();
    let mut text = format!(
        "## salon bench adapt --world {world} --seeds {} --seconds {seconds} --min-rows {min_rows}\n\n",
        seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",")
    );
    let _ = writeln!(text, "Learning from scratch (one click on a tree of a prior world's frame), open loop at 40 % of top speed. Ranked: the non-lethal classes driven on for at least {min_rows} buffer rows with at least 20 known cells, classes of equal truth as one group, by Kendall τ-b against their true roughness at the costmap's speed; each look-alike pair once both were driven on. Each score: when first met (how long it then held), and from when it held {hold_s} s unbroken.\n");
    let pair_columns: String = pair_names.iter().map(|p| format!(" {p} |")).collect();
    let _ = writeln!(
        text,
        "| seed | first τ ≥ {tau} (held) | τ ≥ {tau} held {hold_s} s from | τ at the end | groups ranked at the end |{pair_columns}"
    );
    let _ = writeln!(text, "|---|---|---|---|---|{}", "---|".repeat(pairs.len()));
    let mut held_times = vec![];
    for &seed in seeds {
        let mut salon = Salon::new(engine_config(&robot, vision.residual_max), vision.k())?;
        let mut series: Vec<(f64, AdaptScore)> = vec![];
        let mut truth: Option<SimTruth> = None;
        let mut rows_driven = vec![0usize; world_config.classes.len()];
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
            // The rows offered now were felt under the tyres, on the class the robot is on.
            rows_driven[sim.world.class_at(sim.state.x, sim.state.y)] += update.offered.len();
            let maps = &update.maps;
            // The maps are in the odometry's frame: each cell's truth is where it truly is.
            let world_from_odometry = sim.world_from_odometry();
            let mut sum = vec![0.0; classes.len()];
            let mut count = vec![0usize; classes.len()];
            for j in 0..maps.size[1] {
                for i in 0..maps.size[0] {
                    let idx = maps.index([i, j]);
                    if !maps.known()[idx] || maps.ood()[idx] {
                        continue;
                    }
                    let [cx, cy] = maps.cell_centre_m([i, j]);
                    let p = world_from_odometry.apply([cx, cy, 0.0]);
                    let c = sim.world.class_at(p[0], p[1]);
                    sum[c] += maps.cost()[idx] as f64;
                    count[c] += 1;
                }
            }
            let learned: Vec<Option<f64>> = (0..classes.len())
                .map(|c| (!classes[c].lethal && count[c] >= 20).then(|| sum[c] / count[c] as f64))
                .collect();
            let true_r: Vec<f64> = (0..classes.len()).map(|c| truth.class_roughness(c, maps.cost_speed_mps)).collect();
            let driven: Vec<bool> = rows_driven.iter().map(|&n| n >= min_rows).collect();
            series.push((t, adapt_score(&learned, &true_r, &driven, &pairs)));
            Ok(())
        })?;
        let last = series.last().context("no map update")?;
        let fmt = |v: Option<f64>| v.map_or("never".to_string(), |x| format!("{x:.1} s"));
        let with_hold = |h: Held| match h.first_s {
            Some(first) => format!("{first:.1} s ({:.1} s)", h.held_s),
            None => "never".to_string(),
        };
        let tau_held =
            held(&series.iter().map(|(t, s)| (*t, s.tau.is_some_and(|x| x >= tau))).collect::<Vec<_>>(), hold_s);
        if let Some(h) = tau_held.held_long_from_s {
            held_times.push(h);
        }
        let mut pair_cells = String::new();
        for p in 0..pairs.len() {
            let h = held(&series.iter().map(|(t, s)| (*t, s.pairs[p] == Some(true))).collect::<Vec<_>>(), hold_s);
            let _ = write!(pair_cells, " {}, {hold_s} s from {} |", with_hold(h), fmt(h.held_long_from_s));
        }
        let _ = writeln!(
            text,
            "| {seed} | {} | {} | {} | {} |{pair_cells}",
            with_hold(tau_held),
            fmt(tau_held.held_long_from_s),
            last.1.tau.map_or("–".into(), |x| format!("{x:.2}")),
            last.1.groups
        );
    }
    if !held_times.is_empty() {
        held_times.sort_by(f64::total_cmp);
        let _ = writeln!(
            text,
            "\nτ held: median over the seeds that got there **{:.1} s** of driving ({} of {}).",
            held_times[held_times.len() / 2],
            held_times.len(),
            seeds.len()
        );
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tied_truths_are_grouped_so_a_right_ranking_scores_one() {
        // Classes 0–2 tie in truth (ISO C, say), 3 and 4 tie above them, 5 is roughest; 6 is
        // not driven on, 7 has too few known cells.
        let truth = [0.1, 0.1, 0.1, 0.3, 0.3, 0.9, 0.5, 0.7];
        let learned = [Some(0.12), Some(0.2), Some(0.15), Some(0.35), Some(0.3), Some(0.8), Some(0.0), None];
        let driven = [true, true, true, true, true, true, false, true];
        let s = adapt_score(&learned, &truth, &driven, &[[0, 3], [2, 4], [0, 6]]);
        // Group means 0.157, 0.325, 0.8 against 0.1, 0.3, 0.9: all three pairs concordant. The
        // same classes ranked one by one score 0.73 (scipy.stats.kendalltau: two ties in the
        // truth and one inversion within a tie group cannot reach 1).
        assert_eq!(s.tau, Some(1.0));
        assert_eq!(s.groups, 3);
        let plain = kendall_tau(&[0.12, 0.2, 0.15, 0.35, 0.3, 0.8], &[0.1, 0.1, 0.1, 0.3, 0.3, 0.9]).unwrap();
        assert!(plain < 0.9, "{plain}");
        // Pairs: 3 above 0 (right), 4 above 2 (right), 6 never driven (None).
        assert_eq!(s.pairs, [Some(true), Some(true), None]);
        // One group inverted: the rough class costed below the middle group.
        let mut inverted = learned;
        inverted[5] = Some(0.2);
        let s = adapt_score(&inverted, &truth, &driven, &[[5, 3]]);
        assert!((s.tau.unwrap() - 1.0 / 3.0).abs() < 1e-12, "{:?}", s.tau);
        assert_eq!(s.pairs, [Some(false)]);
    }

    #[test]
    fn a_score_is_first_met_held_and_held_long_enough() {
        let series = [(0.0, false), (1.0, true), (2.0, true), (3.0, false), (4.0, true), (5.0, true), (9.0, true)];
        let h = held(&series, 4.0);
        assert_eq!(h.first_s, Some(1.0));
        assert_eq!(h.held_s, 2.0);
        // From 4 s it holds to 9 s (the end): 4 s of hold fit from 4 and from 5.
        assert_eq!(h.held_long_from_s, Some(4.0));
        assert_eq!(held(&series, 6.0).held_long_from_s, None);
        assert_eq!(held(&[(0.0, false)], 1.0), Held { first_s: None, held_s: 0.0, held_long_from_s: None });
    }
}
