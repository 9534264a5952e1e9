//! `salon bench soak`: an hour of running, watched. The closed loop (SALON learning while MPPI
//! drives) or a replay of a long simulated recording runs while a second thread samples the
//! process's resident memory (`VmRSS` in `/proc/self/status`) and how far the run has come,
//! every `every_s` seconds of wall time. From the samples: memory after the warm-up against
//! its value then, and the map rate of each minute against the first minute's, both per
//! wall-clock second and per second of the process's own CPU time (which other work on a shared
//! machine does not change).
//!
//! By default the run is held to real time, as on a robot (sensors arrive at their own rate and
//! the maps are made when they are due): the map rate is then the rate a planner receives maps,
//! and the report says how far the run ever fell behind the clock. `speed` 0 runs as fast as the
//! machine goes, which measures the throughput instead (it moves with the terrain in view).

use crate::closed_loop::{self, LoopConfig, Observer};
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One sample: wall seconds since the start, resident memory, and run seconds done (simulated
/// seconds driven, or recording seconds replayed).
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub wall_s: f64,
    pub rss_mb: f64,
    pub run_s: f64,
    /// CPU seconds this process has used (user and system, all threads).
    pub cpu_s: f64,
}

/// The CPU time this process has used (s), where the platform says (Linux: `/proc/self/stat`,
/// in clock ticks of 1/100 s).
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the command name (which is in parentheses and may hold spaces).
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let (user, system): (f64, f64) = (fields.get(11)?.parse().ok()?, fields.get(12)?.parse().ok()?);
    Some((user + system) / 100.0)
}

/// The resident memory of this process (MB), where the platform says (Linux).
pub fn resident_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Holds a run to `speed` run seconds per wall second from its first call on; `speed` 0 (or
/// less) lets it run free. Keeps the largest lag behind that clock.
pub struct Pacer {
    speed: f64,
    start: Option<(Instant, f64)>,
    pub largest_lag_s: f64,
}

impl Pacer {
    pub fn new(speed: f64) -> Self {
        Pacer { speed, start: None, largest_lag_s: 0.0 }
    }

    /// The run has reached `run_s`: waits until the wall clock has too.
    pub fn wait(&mut self, run_s: f64) {
        if self.speed <= 0.0 {
            return;
        }
        let (t0, r0) = *self.start.get_or_insert((Instant::now(), run_s));
        let due_s = (run_s - r0) / self.speed;
        let elapsed_s = t0.elapsed().as_secs_f64();
        if due_s > elapsed_s {
            std::thread::sleep(Duration::from_secs_f64(due_s - elapsed_s));
        } else {
            self.largest_lag_s = self.largest_lag_s.max(elapsed_s - due_s);
        }
    }
}

/// What the run reports while it runs: run seconds done, and the wall time (since the
/// sampler's start) of its first report, both as f64 bits.
struct Progress {
    start: Instant,
    run_s: AtomicU64,
    started_wall_s: AtomicU64,
}

impl Progress {
    fn store(&self, run_s: f64) {
        if f64::from_bits(self.started_wall_s.load(Ordering::Relaxed)).is_nan() {
            self.started_wall_s.store(self.start.elapsed().as_secs_f64().to_bits(), Ordering::Relaxed);
        }
        self.run_s.store(run_s.to_bits(), Ordering::Relaxed);
    }
}

/// Samples memory and progress every `every` until `stop`.
fn sampler(progress: Arc<Progress>, every: Duration, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<Sample>> {
    std::thread::spawn(move || {
        let sample = || Sample {
            wall_s: progress.start.elapsed().as_secs_f64(),
            rss_mb: resident_mb().unwrap_or(f64::NAN),
            run_s: f64::from_bits(progress.run_s.load(Ordering::Relaxed)),
            cpu_s: cpu_seconds().unwrap_or(f64::NAN),
        };
        let mut samples = vec![];
        let mut next = Duration::ZERO;
        while !stop.load(Ordering::Relaxed) {
            if progress.start.elapsed() >= next {
                samples.push(sample());
                next += every;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        samples.push(sample());
        samples
    })
}

/// What `watched` hands back: the run's result, the samples, and when the run began.
struct Watched<T> {
    result: T,
    samples: Vec<Sample>,
    started_wall_s: f64,
}

/// Runs `run` while the sampler watches; `run` reports its progress (run seconds) through the
/// closure it is given.
fn watched<T>(every_s: f64, run: impl FnOnce(&dyn Fn(f64)) -> Result<T>) -> Result<Watched<T>> {
    let progress = Arc::new(Progress {
        start: Instant::now(),
        run_s: AtomicU64::new(0f64.to_bits()),
        started_wall_s: AtomicU64::new(f64::NAN.to_bits()),
    });
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = sampler(progress.clone(), Duration::from_secs_f64(every_s), stop.clone());
    let result = run(&|run_s| progress.store(run_s));
    stop.store(true, Ordering::Relaxed);
    let samples = watcher.join().map_err(|_| anyhow::anyhow!("the sampler panicked"))?;
    let started_wall_s = f64::from_bits(progress.started_wall_s.load(Ordering::Relaxed));
    Ok(Watched { result: result?, samples, started_wall_s: if started_wall_s.is_nan() { 0.0 } else { started_wall_s } })
}

/// What a soak measured.
pub struct SoakReport {
    pub what: String,
    pub samples: Vec<Sample>,
    pub warmup_s: f64,
    /// Seconds of run time per map update (to turn run seconds into map updates).
    pub map_period_s: f64,
    /// Wall seconds (since the sampler's start) at which the run first reported progress: the
    /// minutes of the map rate count from here, after the setup (a replay's codebook).
    pub started_wall_s: f64,
    /// Run seconds per wall second the run was held to (0: as fast as it went).
    pub speed: f64,
    /// The largest lag behind that clock (s), when held to it.
    pub largest_lag_s: f64,
}

impl SoakReport {
    /// Memory at the end of the warm-up, and the largest relative deviation from it after.
    pub fn memory(&self) -> Option<(f64, f64)> {
        let base = self.samples.iter().find(|s| s.wall_s >= self.warmup_s)?.rss_mb;
        let worst = self
            .samples
            .iter()
            .filter(|s| s.wall_s >= self.warmup_s)
            .map(|s| (s.rss_mb - base).abs() / base)
            .fold(0.0, f64::max);
        Some((base, worst))
    }

    /// Map updates per wall-clock second and per CPU second in each minute of wall time from
    /// the run's start: between samples 59 s or more apart (a sample a little late would
    /// otherwise stretch a minute to the next one, 10 s on).
    pub fn rate_per_minute(&self) -> Vec<(f64, f64)> {
        let mut out = vec![];
        let mut running = self.samples.iter().filter(|s| s.wall_s >= self.started_wall_s);
        let Some(mut from) = running.next().copied() else { return out };
        for s in running {
            if s.wall_s - from.wall_s >= 59.0 {
                let updates = (s.run_s - from.run_s) / self.map_period_s;
                out.push((updates / (s.wall_s - from.wall_s), updates / (s.cpu_s - from.cpu_s).max(1e-9)));
                from = *s;
            }
        }
        out
    }

    pub fn text(&self) -> String {
        let mut t = format!("# salon bench soak: {}\n\n", self.what);
        let last = self.samples.last().copied().unwrap_or(Sample { wall_s: 0.0, rss_mb: 0.0, run_s: 0.0, cpu_s: 0.0 });
        let _ = writeln!(
            t,
            "{:.0} s of run time in {:.0} s of wall time; {} samples.\n",
            last.run_s,
            last.wall_s,
            self.samples.len()
        );
        if self.speed > 0.0 {
            let _ = writeln!(
                t,
                "Held to {} × real time, as on a robot, from {:.0} s of wall time (after the setup); the largest lag \
                 behind that clock: {:.3} s.\n",
                self.speed, self.started_wall_s, self.largest_lag_s
            );
        } else {
            let _ = writeln!(
                t,
                "Run as fast as the machine went (not held to real time), from {:.0} s of wall time.\n",
                self.started_wall_s
            );
        }
        if let Some((base, worst)) = self.memory() {
            let _ = writeln!(
                t,
                "Resident memory after the {:.0} s warm-up: {base:.1} MB; largest deviation after it: {:.2} % (goal: within 5 %).",
                self.warmup_s,
                100.0 * worst
            );
        }
        let rates = self.rate_per_minute();
        let wall: Vec<f64> = rates.iter().map(|r| r.0).collect();
        let cpu: Vec<f64> = rates.iter().map(|r| r.1).collect();
        // Held to real time, the wall-clock rate is the one the goal is about (the rate a
        // planner gets maps); run free, both rates measure throughput.
        let cpu_is_a_goal = self.speed <= 0.0;
        for (name, unit, series, goal) in [
            ("wall-clock", "updates per wall second", &wall, true),
            ("CPU", "updates per CPU second of this process", &cpu, cpu_is_a_goal),
        ] {
            let Some(&first) = series.first() else { continue };
            let worst = series.iter().map(|r| (r - first).abs() / first).fold(0.0, f64::max);
            let last = series.last().copied().unwrap_or(first);
            let half = series.len() / 2;
            let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len().max(1) as f64;
            let (early, late) = (mean(&series[..half]), mean(&series[half..]));
            let _ = writeln!(
                t,
                "Map rate ({name}): first minute {first:.3} {unit}, last minute {last:.3}; largest deviation from the \
                 first: {:.1} % over {} minutes{}; mean of the first half of the minutes {early:.3}, of the second \
                 {late:.3} ({:+.1} %).",
                100.0 * worst,
                series.len(),
                if goal { " (goal: within 10 %)" } else { " (the work per update: it moves with the terrain in view)" },
                100.0 * (late - early) / early.max(1e-12)
            );
        }
        t += "\n| minute | updates per wall second | updates per CPU second |\n|---:|---:|---:|\n";
        for (m, (w, c)) in rates.iter().enumerate() {
            let _ = writeln!(t, "| {} | {w:.3} | {c:.3} |", m + 1);
        }
        t += "\n| wall (s) | run (s) | CPU (s) | resident (MB) |\n|---:|---:|---:|---:|\n";
        for s in &self.samples {
            let _ = writeln!(t, "| {:.0} | {:.0} | {:.0} | {:.1} |", s.wall_s, s.run_s, s.cpu_s, s.rss_mb);
        }
        t
    }
}

/// What `salon bench soak` runs: the world and seed, simulated seconds, the pace (0: as fast
/// as it goes), and the sampling period and warm-up in wall seconds.
#[derive(Debug, Clone)]
pub struct SoakSettings {
    pub world: String,
    pub seed: u64,
    pub duration_s: f64,
    pub speed: f64,
    pub every_s: f64,
    pub warmup_s: f64,
}

/// `salon bench soak --mode MODE`: `closed-loop` or `replay` (its recording under `out`), the
/// report written to `out/soak-MODE.md` and returned.
pub fn run(mode: &str, s: &SoakSettings, out: &Path) -> Result<String> {
    anyhow::ensure!(s.speed.is_finite() && s.speed >= 0.0, "--speed must be 0 or more, not {}", s.speed);
    std::fs::create_dir_all(out)?;
    let report = match mode {
        "closed-loop" => closed_loop(&s.world, s.seed, s.duration_s, s.speed, s.every_s, s.warmup_s)?,
        "replay" => replay(&s.world, s.seed, s.duration_s, out, s.speed, s.every_s, s.warmup_s)?,
        other => anyhow::bail!("--mode must be closed-loop or replay, not `{other}`"),
    };
    let text = report.text();
    salon_io::atomic::write(out.join(format!("soak-{mode}.md")), &text)?;
    Ok(text)
}

/// The closed loop on `world`, SALON driving, for `duration_s` simulated seconds.
/// Held to `speed` simulated seconds per wall second (0: as fast as it goes).
pub fn closed_loop(
    world: &str,
    seed: u64,
    duration_s: f64,
    speed: f64,
    every_s: f64,
    warmup_s: f64,
) -> Result<SoakReport> {
    let mut config = LoopConfig::new(world, seed, usize::MAX);
    config.max_total_s = duration_s;
    config.max_lap_s = f64::INFINITY;
    let robot = salon_pipeline::robots::for_world(world, None)?;
    let spec = robot.vision.backbone_spec()?;
    let describer = salon_pipeline::sim_source::prior_describer(world, config.prior_seed, &robot, &spec)?;
    let mut pacer = Pacer::new(speed);
    let watched = watched(every_s, |progress| {
        let mut clock = |t: f64| {
            pacer.wait(t);
            progress(t);
        };
        let mut observer = Observer { clock: Some(&mut clock), ..Default::default() };
        closed_loop::run_salon(&config, &robot, &describer, &mut observer)
    })?;
    let result = watched.result;
    Ok(SoakReport {
        what: format!(
            "closed loop, {world}, seed {seed}: {:.0} s driven, {} laps, buffer {} rows",
            result.sim_s,
            result.laps.len(),
            result.buffer_rows
        ),
        samples: watched.samples,
        warmup_s,
        map_period_s: config.map_period_s,
        started_wall_s: watched.started_wall_s,
        speed,
        largest_lag_s: pacer.largest_lag_s,
    })
}

/// A `duration_s` simulated recording of `world`, written to `dir`, then replayed with the
/// world's robot profile, held to `speed` recording seconds per wall second (0: as fast as it
/// goes; the setup before the first message, the codebook, is not held).
pub fn replay(
    world: &str,
    seed: u64,
    duration_s: f64,
    dir: &Path,
    speed: f64,
    every_s: f64,
    warmup_s: f64,
) -> Result<SoakReport> {
    use salon_pipeline::sim_recording::{simulate, SimRun};
    let recording_dir = dir.join("recording");
    let run = SimRun { camera_every: usize::MAX, ..SimRun::recording(world, seed, duration_s, &recording_dir) };
    simulate(&run).context("the soak's recording")?;
    let profile = salon_pipeline::robots::for_world(world, None)?;
    let bag = recording_dir.join("recording.mcap");
    let mut pacer = Pacer::new(speed);
    let watched = watched(every_s, |progress| {
        let mut first: Option<i64> = None;
        let mut hook = |newest_ns: i64, _: Option<(i64, i64)>| {
            let start = *first.get_or_insert(newest_ns);
            let run_s = (newest_ns - start) as f64 * 1e-9;
            pacer.wait(run_s);
            progress(run_s);
        };
        salon_pipeline::replay::replay(&bag, &profile, &dir.join("replay"), &mut hook)
    })?;
    let result = watched.result;
    Ok(SoakReport {
        what: format!(
            "replay of a {duration_s:.0} s simulated {world} recording: {} map updates, buffer {} rows",
            result.map_updates, result.buffer_rows
        ),
        samples: watched.samples,
        warmup_s,
        map_period_s: profile.replay.map_period_s,
        started_wall_s: watched.started_wall_s,
        speed,
        largest_lag_s: pacer.largest_lag_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_and_rates_come_from_the_samples() {
        // 3 minutes sampled every 10 s: 2 run seconds per wall second at 1.5 CPU seconds per
        // wall second for two minutes, then half as fast; memory flat at 100 MB, one 104 MB.
        let samples: Vec<Sample> = (0..=18)
            .map(|i| {
                let w = 10.0 * i as f64;
                let slow = (w - 120.0).max(0.0);
                Sample { wall_s: w, rss_mb: if i == 15 { 104.0 } else { 100.0 }, run_s: 2.0 * w - slow, cpu_s: 1.5 * w }
            })
            .collect();
        let report = SoakReport {
            what: "test".into(),
            samples,
            warmup_s: 30.0,
            map_period_s: 0.5,
            started_wall_s: 0.0,
            speed: 0.0,
            largest_lag_s: 0.0,
        };
        let (base, worst) = report.memory().unwrap();
        assert_eq!(base, 100.0);
        assert!((worst - 0.04).abs() < 1e-12);
        let rates = report.rate_per_minute();
        assert_eq!(rates.len(), 3);
        // 2 run s per wall s at 0.5 s a map: 4 maps per wall second, 4 / 1.5 per CPU second.
        assert!((rates[0].0 - 4.0).abs() < 1e-12 && (rates[0].1 - 4.0 / 1.5).abs() < 1e-12);
        assert!((rates[2].0 - 2.0).abs() < 1e-12);
        assert!(report.text().contains("largest deviation from the first: 50.0 %"));
    }

    #[test]
    fn the_minutes_count_from_the_runs_start() {
        // 25 s of setup (no progress), then 1 run second per wall second, sampled every 10 s:
        // counted from the start, every minute holds 60 run seconds (60 maps at 1 s a map),
        // where minutes from the sampler's start would put the setup in the first.
        let samples: Vec<Sample> = (0..=20)
            .map(|i| {
                let w = 10.0 * i as f64;
                Sample { wall_s: w, rss_mb: 50.0, run_s: (w - 25.0).max(0.0), cpu_s: w }
            })
            .collect();
        let report = SoakReport {
            what: "test".into(),
            samples,
            warmup_s: 0.0,
            map_period_s: 1.0,
            started_wall_s: 25.0,
            speed: 1.0,
            largest_lag_s: 0.0,
        };
        let rates = report.rate_per_minute();
        // Windows from 30 s: 30-90, 90-150; 150-200 is not a whole minute.
        assert_eq!(rates.len(), 2);
        assert!(rates.iter().all(|r| (r.0 - 1.0).abs() < 1e-12), "{rates:?}");
    }

    #[test]
    fn the_pacer_holds_a_run_to_its_speed() {
        // At 20 run seconds per wall second, reaching run second 4 takes at least 0.2 s of
        // wall time from the first call; a free pacer never sleeps, and a late call is a lag.
        let mut pacer = Pacer::new(20.0);
        let start = Instant::now();
        pacer.wait(0.0);
        pacer.wait(4.0);
        assert!(start.elapsed() >= Duration::from_millis(200));
        std::thread::sleep(Duration::from_millis(300));
        pacer.wait(4.0);
        assert!(pacer.largest_lag_s >= 0.29, "lag {}", pacer.largest_lag_s);
        let mut free = Pacer::new(0.0);
        free.wait(0.0);
        free.wait(1e6);
        assert_eq!(free.largest_lag_s, 0.0);
    }

    #[test]
    fn this_process_reports_its_memory_and_cpu_time() {
        if cfg!(target_os = "linux") {
            assert!(resident_mb().unwrap() > 1.0);
            let before = cpu_seconds().unwrap();
            let mut x = 0u64;
            for i in 0..50_000_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
            std::hint::black_box(x);
            assert!(cpu_seconds().unwrap() >= before);
        }
    }
}
