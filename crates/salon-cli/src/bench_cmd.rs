//! `salon bench`: measured performance, printed as Markdown.

use crate::backbone_args::BackboneArgs;
use anyhow::Result;
use clap::{Args, Subcommand};
use salon_eval::appearance_bench::AppearanceArgs;
use salon_eval::methods::Method;
use salon_eval::training_cache::TrainingCache;
use salon_eval::{bench_nav, learning_bench, parts_bench, soak};

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// The simulator alone (no files written): every camera frame rendered, every scan taken.
    Sim {
        #[arg(long, default_value = "offroad")]
        world: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 30.0)]
        duration: f64,
    },
    /// One forward pass of random-weight DINOv2 (ViT-S/14 and ViT-B/14, with and without 4
    /// registers, at 224 × 224 and 686 × 364) on the CPU (feature `dinov2`), against PyTorch:
    /// `tools/bench/dinov2_side_by_side.py`.
    #[cfg(feature = "dinov2")]
    Dinov2 {
        /// Timed passes per setting (after one untimed warm-up pass).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Only this model (`ViT-S/14` or `ViT-B/14`).
        #[arg(long)]
        only: Option<String>,
        /// Also time candle's graph (the previous CPU path) on each setting.
        #[arg(long)]
        candle: bool,
        /// Input sizes, `WxH` (multiples of 14), comma-separated.
        #[arg(long, default_value = "224x224,686x364", value_delimiter = ',', value_parser = salon_vision::dinov2_bench::parse_size)]
        inputs: Vec<(usize, usize)>,
        /// Registers to time: `0`, `4` or `0,4`.
        #[arg(long, default_value = "0,4", value_delimiter = ',')]
        registers: Vec<usize>,
        /// Number formats to time, `f32`, `int8` (needs AVX2, VNNI for full speed) or `f32,int8`.
        #[arg(long, default_value = "f32", value_delimiter = ',')]
        precision: Vec<salon_vision::dinov2_config::Precision>,
        /// One JSON object per line (model, registers, input, precision, cpu_features, ms_median, ...).
        #[arg(long)]
        json: bool,
    },
    /// Does the world give the answer away by colour? A colour-only per-pixel classifier trained
    /// on one world seed's class-id frames, tested on another's: the confusion matrix, and how
    /// often each look-alike pair is confused (goal ≥ 20 %).
    Appearance {
        #[arg(long, default_value = "offroad")]
        world: String,
        #[arg(long, default_value_t = 1)]
        train_seed: u64,
        #[arg(long, default_value_t = 2)]
        test_seed: u64,
        /// Frames per seed, one a second of driving the course.
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// Histogram bins per colour channel.
        #[arg(long, default_value_t = 32)]
        bins: usize,
        /// One JSON object per look-alike pair.
        #[arg(long)]
        json: bool,
    },
    /// One MPPI iteration at 4,096 × 75 with the footprint cost, and at 2,048 × 50 with a point cost
    /// (compare with `python3 tools/bench/mppi_numpy.py`).
    Mppi {
        #[arg(long, default_value_t = 20)]
        iterations: usize,
    },
    /// The paper's Table III: laps of the figure-8 per method, judged by a safety driver.
    Nav {
        #[arg(long, default_value = "offroad")]
        world: String,
        /// The robot: atv, wheelchair, quadruped, or a profile file (default: the world's own).
        #[arg(long, alias = "vehicle")]
        robot: Option<String>,
        /// `1..5` or `1,2,7`.
        #[arg(long, default_value = "1..5")]
        seeds: String,
        #[arg(long, default_value_t = 5)]
        laps: usize,
        /// `all` or a list of salon, geometry, semantic, offline, oracle.
        #[arg(long, default_value = "all")]
        methods: String,
        /// Training of the methods trained beforehand (`offline`, `semantic`, `geometry`): this
        /// many other worlds, driven this many seconds each (the default, 10,000 s, is 100 times
        /// the experience SALON has after its first lap, about 97 s on the offroad world).
        #[arg(long, default_value_t = 10)]
        offline_worlds: usize,
        #[arg(long, default_value_t = 1000.0)]
        offline_seconds: f64,
        /// The tolerated roughness of the speedmaps, one or a comma-separated list (the paper's
        /// `0.2,0.4`): salon, offline and the oracle run once per value, one row each (default: the
        /// robot's `salon.maps.r_max`).
        #[arg(long, value_delimiter = ',')]
        r_max: Vec<f64>,
        /// Closed-loop settings as TOML (`salon config --nav` prints the defaults).
        #[arg(long)]
        nav_config: Option<std::path::PathBuf>,
        #[arg(long, default_value = "bench-nav")]
        out: std::path::PathBuf,
        /// Where the trained rivals are kept between runs, keyed by everything that shapes them
        /// (default: $SALON_CACHE_DIR, else ~/.cache/salon/training).
        #[arg(long)]
        cache: Option<std::path::PathBuf>,
        /// Train the rivals afresh and keep nothing.
        #[arg(long)]
        no_cache: bool,
        /// Runs driven at once (default: the machine's cores); the laps are the same either way.
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        backbone: BackboneArgs,
    },
    /// The GP engine's map update over 250 × 250 cells, fast path and exact path, at 400 and
    /// 2,000 rows (compare with `python3 tools/bench/gp_sklearn.py`).
    Engine {
        #[arg(long, default_value_t = 15)]
        repeats: usize,
        /// Repetitions of the exact path (0 skips it; at 2,000 rows one takes about a minute).
        #[arg(long, default_value_t = 1)]
        exact_repeats: usize,
        /// One JSON object per line instead of a table.
        #[arg(long)]
        json: bool,
        /// Buffer sizes to run (the recorded 408 rows, and more from a longer recording).
        #[arg(long, default_value = "400,2000", value_delimiter = ',')]
        rows: Vec<usize>,
    },
    /// The paper's Table II: average pairwise distance in the buffer, FIFO against balanced.
    Buffer {
        #[arg(long, default_value_t = 240.0)]
        seconds: f64,
        #[arg(long, default_value_t = 400)]
        capacity: usize,
        #[command(flatten)]
        backbone: BackboneArgs,
    },
    /// Seconds of driving until the cost ranking of the terrains in view is right.
    Adapt {
        #[arg(long, default_value = "offroad")]
        world: String,
        #[arg(long, default_value = "1..5")]
        seeds: String,
        #[arg(long, default_value_t = 90.0)]
        seconds: f64,
        /// Kendall τ that counts as right.
        #[arg(long, default_value_t = 0.8)]
        tau: f64,
        /// ... and must hold this long.
        #[arg(long, default_value_t = 10.0)]
        hold: f64,
        /// A class is ranked once the robot has driven on it for this many buffer rows.
        #[arg(long, default_value_t = 10)]
        min_rows: usize,
        #[command(flatten)]
        backbone: BackboneArgs,
    },
    /// `salon replay` throughput: the real Husky MCAP and bag (IMU and odometry), and a simulated
    /// ATV recording with camera and lidar through the built-in backbone.
    Replay {
        /// The real data folder.
        #[arg(long, default_value = "../shared/data/real")]
        data: std::path::PathBuf,
        /// Seconds of the simulated recording.
        #[arg(long, default_value_t = 30.0)]
        sim_seconds: f64,
        #[arg(long, default_value = "bench-replay")]
        out: std::path::PathBuf,
    },
    /// An hour of running, watched: resident memory every `--every` seconds and the map rate
    /// of each minute, for the closed loop or a replay of a long simulated recording.
    Soak {
        /// `closed-loop` (SALON driving the figure-8) or `replay` (a simulated recording of
        /// `--duration` seconds, written under `--out`, then replayed).
        #[arg(long, default_value = "closed-loop")]
        mode: String,
        #[arg(long, default_value = "offroad")]
        world: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Simulated (closed loop) or recorded (replay) seconds.
        #[arg(long, default_value_t = 3600.0)]
        duration: f64,
        /// Run seconds per wall second: 1 holds the run to real time, as on a robot (the map
        /// rate is then the rate a planner gets maps); 0 runs as fast as the machine goes (the
        /// throughput).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Seconds of wall time between samples.
        #[arg(long, default_value_t = 10.0)]
        every: f64,
        /// Wall seconds before memory is taken as settled.
        #[arg(long, default_value_t = 300.0)]
        warmup: f64,
        #[arg(long, default_value = "soak-out")]
        out: std::path::PathBuf,
    },
    /// A backbone (the built-in one by default) on simulated 320 × 240 frames.
    Backbone {
        #[arg(long, default_value_t = 50)]
        frames: usize,
        #[command(flatten)]
        backbone: BackboneArgs,
    },
}

pub fn run(args: BenchArgs) -> Result<()> {
    match args.what {
        BenchWhat::Sim { world, seed, duration } => print!("{}", parts_bench::bench_sim(&world, seed, duration)?),
        BenchWhat::Backbone { frames, backbone } => {
            print!("{}", parts_bench::bench_backbone(frames, &backbone.spec()?)?)
        }
        BenchWhat::Replay { data, sim_seconds, out } => {
            print!("{}", salon_eval::replay_bench::bench_replay(&data, sim_seconds, &out)?)
        }
        BenchWhat::Engine { repeats, exact_repeats, json, rows } => {
            salon_eval::engine_bench::run(repeats, exact_repeats, json, &rows)?
        }
        BenchWhat::Soak { mode, world, seed, duration, speed, every, warmup, out } => {
            let settings =
                soak::SoakSettings { world, seed, duration_s: duration, speed, every_s: every, warmup_s: warmup };
            print!("{}", soak::run(&mode, &settings, &out)?);
        }
        BenchWhat::Appearance { world, train_seed, test_seed, frames, bins, json } => {
            let args = AppearanceArgs { world, train_seed, test_seed, frames, bins, ..Default::default() };
            print!("{}", salon_eval::appearance_bench::run(&args)?.report(&args, json));
        }
        BenchWhat::Mppi { iterations } => salon_eval::mppi_bench::bench_mppi(iterations)?,
        BenchWhat::Buffer { seconds, capacity, backbone } => {
            print!("{}", learning_bench::bench_buffer(seconds, capacity, &backbone.spec()?)?)
        }
        BenchWhat::Adapt { world, seeds, seconds, tau, hold, min_rows, backbone } => {
            let seeds = bench_nav::parse_seeds(&seeds)?;
            print!("{}", learning_bench::bench_adapt(&world, &seeds, seconds, tau, hold, min_rows, &backbone.spec()?)?)
        }
        BenchWhat::Nav {
            world,
            robot,
            seeds,
            laps,
            methods,
            offline_worlds,
            offline_seconds,
            r_max,
            nav_config,
            out,
            cache,
            no_cache,
            jobs,
            backbone,
        } => {
            // With the robot profile's `[vision.builtin]` and `[vision.dinov2]` settings.
            let vision = salon_pipeline::robots::for_world(&world, robot.as_deref())?.vision;
            let backbone = backbone.spec_in(&vision)?;
            let bench = bench_nav::run(bench_nav::NavBenchArgs {
                world: &world,
                robot: robot.as_deref(),
                seeds: bench_nav::parse_seeds(&seeds)?,
                laps,
                methods: Method::parse_list(&methods)?,
                offline_worlds,
                offline_seconds,
                r_max,
                nav_config: nav_config.as_deref(),
                out: &out,
                backbone: &backbone,
                cache_dir: if no_cache { None } else { cache.or_else(TrainingCache::default_dir) },
                jobs: jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
            })?;
            print!("{}", bench.text);
        }
        #[cfg(feature = "dinov2")]
        BenchWhat::Dinov2 { repeats, only, candle, inputs, registers, precision, json } => {
            let (only, precisions) = (only.as_deref(), &precision);
            let text = salon_vision::dinov2_bench::bench(repeats, only, candle, &inputs, &registers, precisions, json);
            print!("{}", text.map_err(|e| anyhow::anyhow!("{e}"))?)
        }
    }
    Ok(())
}
