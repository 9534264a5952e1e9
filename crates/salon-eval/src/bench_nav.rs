//! `salon bench nav`: the paper's Table III on the simulator. Every method drives the same
//! laps of the figure-8 with the same MPPI and is judged by the same safety driver; the table
//! gives, per lap, interventions, undesirable behaviours, average speed and average measured
//! roughness, for each seed and averaged over the seeds.

use crate::closed_loop::{self, LoopConfig, Observer, RunResult, Trained};
use crate::methods::offline::{train_offline, OfflineModel};
use crate::methods::Method;
use crate::rivals::{train_rivals, Rivals};
use crate::training_cache::{training_key, CacheOutcome, TrainingCache};
use anyhow::{Context, Result};
use salon_io::progress::Progress;
use salon_pipeline::robots::engine_config;
use salon_pipeline::robots::for_world;
use salon_pipeline::sim_source::prior_describer;
use salon_vision::spec::BackboneSpec;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

pub struct NavBenchArgs<'a> {
    pub world: &'a str,
    /// Built-in robot name or profile file (default: the world's own).
    pub robot: Option<&'a str>,
    pub seeds: Vec<u64>,
    pub laps: usize,
    pub methods: Vec<Method>,
    pub offline_worlds: usize,
    pub offline_seconds: f64,
    /// The tolerated roughness values to run every method at (one row each per value, as the
    /// paper's two SALON rows; every method's speed limits follow it); empty for the robot's
    /// own `salon.maps.r_max`.
    pub r_max: Vec<f64>,
    pub nav_config: Option<&'a Path>,
    pub backbone: &'a BackboneSpec,
    pub out: &'a Path,
    /// Where trained rivals are kept between runs (`None`: trained every run).
    pub cache_dir: Option<std::path::PathBuf>,
    /// (seed, method, R_max) runs driven at once; 1 drives them one after another. The laps
    /// are the same bits either way.
    pub jobs: usize,
}

/// `a..b` (inclusive) or a comma-separated list.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    if let Some((a, b)) = text.split_once("..") {
        let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
        anyhow::ensure!(a <= b, "seed range `{text}` is empty");
        return Ok((a..=b).collect());
    }
    text.split(',').map(|s| s.trim().parse::<u64>().with_context(|| format!("bad seed `{s}`"))).collect()
}

/// What a benchmark leaves besides its files.
pub struct NavBench {
    /// `table.md`'s text.
    pub text: String,
    /// The training cache's files the trained rivals were read from or saved to (none without a
    /// cache, or when no method is trained beforehand), sorted: what a fleet ships to its
    /// workers so that the rivals are trained once (`python -m salon.fleet bench-nav`).
    pub training_files: Vec<std::path::PathBuf>,
}

/// The benchmark; with no seeds it only trains (or reads back) the rivals and writes `rivals.md`.
pub fn run(args: NavBenchArgs) -> Result<NavBench> {
    std::fs::create_dir_all(args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    // The rivals train on the same drives as `semantic`, whose segmenter uses the backbone.
    let needs_vision = args.methods.iter().any(|m| m.needs().describer || m.needs().rival_training);
    let base = LoopConfig::load(args.nav_config)?.for_run(args.world, 0, args.laps);
    let robot = for_world(args.world, args.robot)?;
    let r_maxes = if args.r_max.is_empty() { vec![robot.salon.maps.r_max] } else { args.r_max.clone() };
    anyhow::ensure!(r_maxes.iter().all(|r| *r > 0.0 && r.is_finite()), "--r-max values must be positive");
    let vision =
        if needs_vision { Some(prior_describer(args.world, base.prior_seed, &robot, args.backbone)?) } else { None };
    let cache = TrainingCache::new(args.cache_dir.clone());
    let training_files = std::sync::Mutex::new(vec![]);
    let note_file = |kind: &str, key: &str| {
        if let (Some(path), Ok(mut files)) = (cache.path_of(kind, key), training_files.lock()) {
            files.push(path);
        }
    };
    let (worlds, seconds) = (args.offline_worlds, args.offline_seconds);
    // `offline`'s buffer and the rivals' training drive the same worlds independently: both at
    // once, each read back from the cache when its key matches.
    let train_offline_cached = || -> Result<Option<OfflineModel>> {
        if !args.methods.iter().any(|m| m.needs().offline_training) {
            return Ok(None);
        }
        let t = Instant::now();
        let vision = vision.as_ref().context("vision")?;
        let key = training_key("offline", &base, &robot, vision, worlds, seconds)?;
        let buffer_config = engine_config(&robot, vision.residual_max).buffer;
        let (model, outcome) = cache.get_or_train(
            "offline",
            &key,
            || train_offline(&base, &robot, vision, worlds, seconds),
            |m, e| m.encode(e),
            |d| OfflineModel::decode(d, &buffer_config),
        )?;
        note_file("offline", &key);
        tracing::info!(
            "offline: {} rows from {:.0} s of driving on {worlds} other worlds ({}, {:.0} s)",
            model.buffer.data_count(),
            model.driving_s,
            outcome_text(outcome),
            t.elapsed().as_secs_f64()
        );
        Ok(Some(model))
    };
    let train_rivals_cached = || -> Result<Option<Rivals>> {
        if !args.methods.iter().any(|m| m.needs().rival_training) {
            return Ok(None);
        }
        let t = Instant::now();
        let vision = vision.as_ref().context("vision")?;
        let key = training_key("rivals", &base, &robot, vision, worlds, seconds)?;
        let (rivals, outcome) = cache.get_or_train(
            "rivals",
            &key,
            || train_rivals(&base, &robot, vision, worlds, seconds),
            |r, e| r.encode(e),
            |d| Rivals::decode(d, &robot.salon.roughness),
        )?;
        note_file("rivals", &key);
        tracing::info!(
            "semantic and geometry: trained on {:.0} s of driving on the same {worlds} worlds ({} segmenter pixels, {} geometry cells; {}, {:.0} s)",
            rivals.driving_s,
            rivals.semantic.pixels,
            rivals.geometry.samples.len(),
            outcome_text(outcome),
            t.elapsed().as_secs_f64()
        );
        Ok(Some(rivals))
    };
    let (offline, rivals) = rayon::join(train_offline_cached, train_rivals_cached);
    let mut trained = Trained { offline: offline?, rivals: None };
    if let Some(rivals) = rivals? {
        let vision = vision.as_ref().context("vision")?;
        let top_speed = salon_pipeline::robots::sim_of(&robot)?.vehicle.max_speed_mps;
        // The segmenter's recall on a world seed after the training worlds (never a test seed).
        let held_out_seed = base.training.first_seed + args.offline_worlds as u64;
        let recall = crate::rivals::segmenter_recall(&rivals.semantic, vision, args.world, held_out_seed, 20)?;
        let report = rivals.report(&base, &r_maxes, top_speed, &recall)?;
        salon_io::atomic::write(args.out.join("rivals.md"), &report).context("cannot write rivals.md")?;
        tracing::info!("{}", report.trim_end());
        trained.rivals = Some(rivals);
    }
    closed_loop::check_inputs(&args.methods, vision.as_ref(), &trained)?;
    let rows = table_rows(&args.methods, &r_maxes);
    // Every (seed, row) run is independent: they are driven on a pool of `jobs` threads and
    // written in this order as soon as every run before them is done, so `laps.csv` is the same
    // bytes whatever the number of jobs (and an interrupted benchmark keeps what it measured).
    let jobs: Vec<(u64, Row)> = args.seeds.iter().flat_map(|&seed| rows.iter().map(move |&row| (seed, row))).collect();
    let mut csv = String::from(LAPS_HEADER);
    let mut interventions_csv = String::from(INTERVENTIONS_HEADER);
    let mut bar = Progress::new("bench nav", jobs.len() as f64, "runs");
    let drive = |(seed, row): (u64, Row)| -> Result<(RunResult, f64)> {
        let t = Instant::now();
        let config = LoopConfig { seed, ..base.clone() };
        let mut robot = robot.clone();
        if let Some(r) = row.r_max {
            robot.salon.maps.r_max = r;
        }
        let r = closed_loop::run(
            closed_loop::Scene::new(&config, &robot)?,
            &config,
            &robot,
            row.method,
            vision.as_ref(),
            &trained,
            &mut Observer::default(),
        )?;
        Ok((r, t.elapsed().as_secs_f64()))
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.max(1))
        .build()
        .context("cannot start the benchmark's threads")?;
    let (sender, receiver) = std::sync::mpsc::channel::<(usize, Result<(RunResult, f64)>)>();
    let mut results: Vec<(Row, RunResult)> = vec![];
    // Once the writer has stopped (a run failed), the runs not yet started are skipped.
    let stopped = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| -> Result<()> {
        let jobs_ref = &jobs;
        let drive = &drive;
        let pool = &pool;
        let stopped = &stopped;
        scope.spawn(move || {
            pool.install(|| {
                use rayon::prelude::*;
                use std::sync::atomic::Ordering;
                jobs_ref.par_iter().enumerate().for_each_with(sender, |sender, (i, &job)| {
                    if !stopped.load(Ordering::Relaxed) && sender.send((i, drive(job))).is_err() {
                        stopped.store(true, Ordering::Relaxed);
                    }
                });
            })
        });
        let mut done: Vec<Option<(RunResult, f64)>> = (0..jobs.len()).map(|_| None).collect();
        let mut next = 0;
        let mut world_of_seed: Option<(u64, salon_sim::world::World, f64)> = None;
        for (i, result) in receiver {
            done[i] = Some(result?);
            while next < jobs.len() && done[next].is_some() {
                let (seed, row) = jobs[next];
                let (r, wall_s) = done[next].take().context("a finished run")?;
                // For the path pictures: the same world every method of this seed drives in.
                if world_of_seed.as_ref().is_none_or(|w| w.0 != seed) {
                    let (world, vehicle, _) = salon_pipeline::scenario::scenario(args.world, &robot, seed)?;
                    world_of_seed = Some((seed, world, vehicle.max_speed_mps));
                }
                let (_, world, top_speed) = world_of_seed.as_ref().context("the seed's world")?;
                let class_names: Vec<String> = world.config.classes.iter().map(|c| c.name.clone()).collect();
                bar.say(&format!(
                    "seed {seed} {:>16}: {} laps in {:.0} s simulated, {wall_s:.0} s wall{}",
                    row.label(),
                    r.laps.len(),
                    r.sim_s,
                    if r.finished { "" } else { " (stopped: a lap took too long)" }
                ));
                next += 1;
                bar.update(next as f64, &format!("seed {seed}"));
                let r_max = row.r_max.map_or(String::new(), |r| r.to_string());
                csv.push_str(&lap_rows(&r, &r_max));
                interventions_csv.push_str(&intervention_rows(&class_names, &r, &r_max));
                salon_io::atomic::write(args.out.join("laps.csv"), &csv).context("cannot write laps.csv")?;
                salon_io::atomic::write(args.out.join("interventions.csv"), &interventions_csv)
                    .context("cannot write interventions.csv")?;
                let suffix = match row.r_max {
                    Some(r) if r_maxes.len() > 1 => format!("_rmax{r}"),
                    _ => String::new(),
                };
                path_picture(world, &r, *top_speed)?
                    .save(&args.out.join(format!("path_seed{seed}_{}{suffix}.png", row.method.name())))?;
                results.push((row, r));
            }
        }
        Ok(())
    })?;
    let runs_done = results.len();
    bar.finish(runs_done as f64, "");
    let mut text = String::new();
    let seeds: Vec<String> = args.seeds.iter().map(|s| s.to_string()).collect();
    let _ = writeln!(
        text,
        "# salon bench nav --world {} --seeds {} --laps {} (R_max {})\n",
        args.world,
        seeds.join(","),
        args.laps,
        r_maxes.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", ")
    );
    let _ = writeln!(text, "{}\n", instruments_line(&base));
    if let Some(o) = &trained.offline {
        let _ = writeln!(
            text,
            "`offline` was trained on {:.0} s of driving on {} other worlds ({} buffer rows), then frozen.\n",
            o.driving_s,
            args.offline_worlds,
            o.buffer.data_count()
        );
    }
    let _ = writeln!(text, "## Mean over {} seed(s)\n", args.seeds.len());
    text.push_str(&table(&results, &rows, args.laps, None));
    let _ = writeln!(text, "\n## Laps 2–{}: mean per lap over the seeds [lowest – highest seed]\n", args.laps);
    text.push_str(&spread(&results, &rows));
    for &seed in &args.seeds {
        let _ = writeln!(text, "\n## Seed {seed}\n");
        text.push_str(&table(&results, &rows, args.laps, Some(seed)));
    }
    salon_io::atomic::write(args.out.join("table.md"), &text).context("cannot write table.md")?;
    let mut training_files = training_files.into_inner().unwrap_or_default();
    training_files.sort();
    Ok(NavBench { text, training_files })
}

/// What every method is held to, for the table's header: the speed floor, the safety driver's
/// rule, and what "over budget" means.
pub fn instruments_line(config: &LoopConfig) -> String {
    let floor = if config.speed_floor_mps > 0.0 {
        format!(
            "every method's planner map is raised to a speed floor of {} m/s on non-lethal cells",
            config.speed_floor_mps
        )
    } else {
        "no method has a speed floor".to_string()
    };
    let rule = match config.judge.rule {
        salon_nav::metrics::TakeOverRule::Imminent => format!(
            "the safety driver takes over when no steering or braking after a {} s reaction would avoid a lethal point",
            config.judge.reaction_s
        ),
        salon_nav::metrics::TakeOverRule::Sweep => format!(
            "the safety driver takes over when the footprint swept {} s along the current arc touches a lethal point",
            config.judge.time_to_collision_s
        ),
    };
    format!(
        "For all: {floor}; {rule}; over budget is the share of driving time whose true roughness exceeds the run's R_max; \
         old-rule alarms count the times the first benchmark's take-over (its {} s arc sweep) would have fired on the same drive.",
        config.judge.time_to_collision_s
    )
}

const LAPS_HEADER: &str =
    "seed,method,r_max,lap,interventions,undesirable,mean_speed_mps,mean_roughness,over_budget_share,duration_s,sweep_alarms\n";

/// `laps.csv`'s rows for one run, a lap each.
pub fn lap_rows(r: &RunResult, r_max: &str) -> String {
    let mut text = String::new();
    for (i, lap) in r.laps.iter().enumerate() {
        let _ = writeln!(
            text,
            "{},{},{r_max},{},{},{},{:.3},{:.4},{:.4},{:.1},{}",
            r.seed,
            r.method.name(),
            i + 1,
            lap.interventions,
            lap.undesirable,
            lap.mean_speed_mps,
            lap.mean_roughness,
            lap.over_budget_share(),
            lap.duration_s,
            lap.sweep_alarms
        );
    }
    text
}

fn outcome_text(outcome: CacheOutcome) -> &'static str {
    match outcome {
        CacheOutcome::Reused => "read from the training cache",
        CacheOutcome::Trained => "trained",
    }
}

const INTERVENTIONS_HEADER: &str =
    "seed,method,r_max,lap,time_s,x_m,y_m,speed_mps,cause,hit_x_m,hit_y_m,map_lethal,map_cost_low,map_cost_high,map_speed_limit_mps\n";

/// `interventions.csv`'s rows for one run: for each take-over, the class that was about to be hit
/// (`stuck` when the vehicle made no headway) and what the method's map held at that point, so
/// that a failure can be told apart: an object the map did not mark (a miss), or one it marked
/// that the planner still drove at.
pub fn intervention_rows(class_names: &[String], r: &RunResult, r_max: &str) -> String {
    let mut text = String::new();
    for i in &r.interventions {
        let _ = write!(
            text,
            "{},{},{r_max},{},{:.2},{:.2},{:.2},{:.2},",
            r.seed,
            r.method.name(),
            i.lap,
            i.time_s,
            i.position[0],
            i.position[1],
            i.speed_mps
        );
        match &i.hit {
            None => text.push_str("stuck,,,,,,\n"),
            Some(h) => {
                let class = class_names.get(h.class).map_or("?", |c| c.as_str());
                let _ = write!(text, "{class},{:.2},{:.2},", h.point[0], h.point[1]);
                match h.map {
                    Some(m) => {
                        let _ = writeln!(
                            text,
                            "{},{:.3},{:.3},{:.2}",
                            m.lethal as u8, m.cost_low, m.cost_high, m.speed_limit_mps
                        );
                    }
                    None => text.push_str(",,,\n"),
                }
            }
        }
    }
    text
}

/// The run's path over the world, blue (slow) to red (fast); interventions ringed in white,
/// take-overs of a stuck vehicle in yellow.
pub fn path_picture(
    world: &salon_sim::world::World,
    r: &RunResult,
    max_speed: f64,
) -> Result<salon_pipeline::picture::Canvas> {
    let path: Vec<(f64, f64, f64)> = r.path.iter().map(|p| (p[0], p[1], p[2])).collect();
    let mut picture = salon_pipeline::sim_recording::world_picture(world, &path, max_speed)?;
    let scale = picture.width as f64 / world.config.size_m;
    for i in &r.interventions {
        let c = if i.hit.is_none() { [255, 220, 0] } else { [255, 255, 255] };
        picture.ring(i.position[0] * scale, (world.config.size_m - i.position[1]) * scale, 6.0, c);
    }
    Ok(picture)
}

/// One row group of Table III: a method, and the R_max it ran at when its maps depend on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub method: Method,
    pub r_max: Option<f64>,
}

impl Row {
    pub fn label(&self) -> String {
        match self.r_max {
            Some(r) => format!("{} (R_max {r})", self.method.name()),
            None => self.method.name().to_string(),
        }
    }
}

/// The rows to run: the methods in order, each once per R_max (every method's speed limits
/// follow the robot's R_max: the learned ones' speedmaps, the oracle's truth, the rivals'
/// trained lines and searched speed scale).
pub fn table_rows(methods: &[Method], r_maxes: &[f64]) -> Vec<Row> {
    methods.iter().flat_map(|&method| r_maxes.iter().map(move |&r| Row { method, r_max: Some(r) })).collect()
}

type Metric = fn(&salon_nav::metrics::LapStats) -> f64;

/// Table III's four metrics, the share of driving time over the roughness budget, and how often
/// the old take-over rule would have fired on the same drive: name, value of a lap, decimals shown.
const METRICS: [(&str, Metric, usize); 6] = [
    ("interventions", |l| l.interventions as f64, 1),
    ("undesirable", |l| l.undesirable as f64, 1),
    ("avg speed (m/s)", |l| l.mean_speed_mps, 2),
    ("avg roughness", |l| l.mean_roughness, 3),
    ("over budget (%)", |l| 100.0 * l.over_budget_share(), 1),
    ("old-rule alarms", |l| l.sweep_alarms as f64, 1),
];

/// The spread across seeds: for each row and metric, laps 2 to the last, the mean per lap over
/// the seeds and the lowest and highest seed's own mean per lap.
pub fn spread(results: &[(Row, RunResult)], rows: &[Row]) -> String {
    let mut t = String::new();
    let names: Vec<&str> = METRICS.iter().map(|m| m.0).collect();
    let _ = writeln!(t, "| method | seeds | {} |", names.join(" | "));
    let _ = writeln!(t, "|---|---|{}", "---|".repeat(METRICS.len()));
    for row in rows {
        let per_seed: Vec<&RunResult> =
            results.iter().filter(|(r, run)| r == row && run.laps.len() >= 2).map(|(_, run)| run).collect();
        if per_seed.is_empty() {
            continue;
        }
        let mut line = format!("| {} | {} |", row.label(), per_seed.len());
        for (_, f, digits) in METRICS {
            let means: Vec<f64> =
                per_seed.iter().map(|r| r.laps[1..].iter().map(f).sum::<f64>() / (r.laps.len() - 1) as f64).collect();
            let mean = means.iter().sum::<f64>() / means.len() as f64;
            let (lo, hi) = means.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            let digits = digits + 1;
            let _ = write!(line, " {mean:.digits$} [{lo:.digits$} – {hi:.digits$}] |");
        }
        let _ = writeln!(t, "{line}");
    }
    t
}

/// Table III: for each row, per lap, interventions | undesirable | speed | roughness.
pub fn table(results: &[(Row, RunResult)], rows: &[Row], laps: usize, seed: Option<u64>) -> String {
    let mut t = String::new();
    let lap_cols: String = (1..=laps).map(|l| format!(" {l} |")).collect();
    let _ = writeln!(t, "| method | metric |{lap_cols} laps 2–{laps} |");
    let _ = writeln!(t, "|---|---|{}---|", "---|".repeat(laps));
    for row in rows {
        let runs: Vec<&RunResult> = results
            .iter()
            .filter(|(r, run)| r == row && seed.is_none_or(|s| run.seed == s))
            .map(|(_, run)| run)
            .collect();
        if runs.is_empty() {
            continue;
        }
        for (name, f, digits) in METRICS {
            let mut line = format!("| {} | {name} |", row.label());
            let mut later = vec![];
            for lap in 0..laps {
                let values: Vec<f64> = runs.iter().filter_map(|r| r.laps.get(lap)).map(f).collect();
                if values.is_empty() {
                    line.push_str(" – |");
                    continue;
                }
                let mean = values.iter().sum::<f64>() / values.len() as f64;
                if lap >= 1 {
                    later.push(mean);
                }
                let _ = write!(line, " {mean:.digits$} |");
            }
            if later.is_empty() {
                line.push_str(" – |");
            } else {
                let _ = write!(line, " {:.digits$} |", later.iter().sum::<f64>() / later.len() as f64);
            }
            let _ = writeln!(t, "{line}");
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use salon_nav::metrics::LapStats;

    fn run(method: Method, seed: u64, speeds: &[f64]) -> RunResult {
        let lap = |v: f64| LapStats {
            interventions: 1,
            undesirable: 0,
            duration_s: 100.0,
            distance_m: 100.0 * v,
            mean_speed_mps: v,
            mean_roughness: 0.1,
            roughness_samples: 1000,
            over_budget_s: 10.0,
            sweep_alarms: 2,
        };
        RunResult {
            method,
            seed,
            laps: speeds.iter().map(|&v| lap(v)).collect(),
            path: vec![],
            sim_s: 100.0 * speeds.len() as f64,
            finished: true,
            snapshots: vec![],
            buffer_rows: 0,
            vision: Default::default(),
            interventions: vec![],
        }
    }

    #[test]
    fn each_intervention_names_what_was_hit_and_what_the_map_held_there() {
        use crate::closed_loop::{Hit, Intervention};
        use salon_nav::nav_map::CellValue;
        let mut r = run(Method::Salon, 3, &[4.0]);
        let map = CellValue { cost_low: 0.25, cost_high: 0.5, speed_limit_mps: 4.0, lethal: false };
        r.interventions = vec![
            Intervention {
                lap: 1,
                time_s: 12.5,
                position: [10.0, 20.0],
                speed_mps: 3.0,
                hit: Some(Hit { point: [11.0, 23.0], class: 1, map: Some(map) }),
            },
            Intervention { lap: 2, time_s: 99.0, position: [1.0, 2.0], speed_mps: 0.0, hit: None },
        ];
        let names = vec!["trail".to_string(), "tree".to_string()];
        let text = format!("{INTERVENTIONS_HEADER}{}", intervention_rows(&names, &r, "0.2"));
        let lines: Vec<&str> = text.lines().collect();
        let columns = lines[0].split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == columns), "{text}");
        assert_eq!(lines[1], "3,salon,0.2,1,12.50,10.00,20.00,3.00,tree,11.00,23.00,0,0.250,0.500,4.00");
        assert_eq!(lines[2], "3,salon,0.2,2,99.00,1.00,2.00,0.00,stuck,,,,,,");
    }

    #[test]
    fn a_lap_row_holds_every_header_column_with_the_budget_share_and_the_old_rule_alarms() {
        let text = format!("{LAPS_HEADER}{}", lap_rows(&run(Method::Salon, 4, &[2.5]), "0.3"));
        let lines: Vec<&str> = text.lines().collect();
        let header: Vec<&str> = lines[0].split(',').collect();
        let row: Vec<&str> = lines[1].split(',').collect();
        assert_eq!(header.len(), row.len(), "{text}");
        let field = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        // 10 s of 100 s over budget; 2 alarms of the old rule.
        assert_eq!(field("over_budget_share"), "0.1000");
        assert_eq!(field("sweep_alarms"), "2");
        assert_eq!(field("mean_speed_mps"), "2.500");
        assert_eq!((field("seed"), field("method"), field("r_max"), field("lap")), ("4", "salon", "0.3", "1"));
    }

    #[test]
    fn every_method_gets_a_row_per_r_max_and_the_table_keeps_them_apart() {
        let rows = table_rows(&[Method::Geometry, Method::Salon, Method::Oracle], &[0.2, 0.4]);
        let labels: Vec<String> = rows.iter().map(Row::label).collect();
        assert_eq!(
            labels,
            [
                "geometry (R_max 0.2)",
                "geometry (R_max 0.4)",
                "salon (R_max 0.2)",
                "salon (R_max 0.4)",
                "oracle (R_max 0.2)",
                "oracle (R_max 0.4)"
            ]
        );
        let results = vec![
            (rows[0], run(Method::Geometry, 1, &[1.0, 2.0])),
            (rows[2], run(Method::Salon, 1, &[3.0, 4.0])),
            (rows[3], run(Method::Salon, 1, &[5.0, 7.0])),
            (rows[2], run(Method::Salon, 2, &[3.0, 6.0])),
        ];
        let text = table(&results, &rows, 2, None);
        let speed = |label: &str| -> Vec<f64> {
            let line = text.lines().find(|l| l.starts_with(&format!("| {label} | avg speed"))).unwrap();
            line.trim_end_matches('|').split('|').skip(3).map(|v| v.trim().parse().unwrap()).collect()
        };
        // Lap 1, lap 2 and laps 2–2, each the mean over the seeds of that row only.
        assert_eq!(speed("salon (R_max 0.2)"), [3.0, 5.0, 5.0]);
        assert_eq!(speed("salon (R_max 0.4)"), [5.0, 7.0, 7.0]);
        assert_eq!(speed("geometry (R_max 0.2)"), [1.0, 2.0, 2.0]);
        assert!(!text.contains("oracle"), "a row without runs is left out:\n{text}");
        // Laps 2–2 per seed: salon 0.2 has seeds at 4 and 6 m/s.
        let s = spread(&results, &rows);
        assert!(
            s.contains("| salon (R_max 0.2) | 2 | 1.00 [1.00 – 1.00] | 0.00 [0.00 – 0.00] | 5.000 [4.000 – 6.000] |"),
            "{s}"
        );
        let seed_two = table(&results, &rows, 2, Some(2));
        assert!(seed_two.contains("| salon (R_max 0.2) | avg speed (m/s) | 3.00 | 6.00 | 6.00 |"), "{seed_two}");
    }
}
