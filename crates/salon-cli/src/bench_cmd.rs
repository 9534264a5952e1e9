//! `salon bench`: measured performance, printed as Markdown.

use anyhow::Result;
use clap::{Args, Subcommand};
use salon_sim::sim::{SensorEvent, Simulator};
use std::time::{Duration, Instant};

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
    /// One forward pass of random-weight ViT-S/14 at 224 × 224 and ViT-B/14 at 686 × 364 (feature `dinov2`).
    #[cfg(feature = "dinov2")]
    Dinov2 {
        #[arg(long, default_value_t = 3)]
        repeats: usize,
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
        /// Vehicle preset or TOML (default: the world's own).
        #[arg(long)]
        vehicle: Option<String>,
        /// `1..5` or `1,2,7`.
        #[arg(long, default_value = "1..5")]
        seeds: String,
        #[arg(long, default_value_t = 5)]
        laps: usize,
        /// `all` or a list of salon, geometry, semantic, offline, oracle.
        #[arg(long, default_value = "all")]
        methods: String,
        /// Training of `offline`: this many other worlds, driven this many seconds each.
        #[arg(long, default_value_t = 4)]
        offline_worlds: usize,
        #[arg(long, default_value_t = 150.0)]
        offline_seconds: f64,
        /// The tolerated roughness of the speedmaps (default: the closed-loop settings', 0.3).
        #[arg(long)]
        r_max: Option<f64>,
        /// Closed-loop settings as TOML (`salon config --nav` prints the defaults).
        #[arg(long)]
        nav_config: Option<std::path::PathBuf>,
        #[arg(long, default_value = "bench-nav")]
        out: std::path::PathBuf,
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
    /// The built-in backbone on simulated 320 × 240 frames.
    Backbone {
        #[arg(long, default_value_t = 50)]
        frames: usize,
    },
}

pub fn run(args: BenchArgs) -> Result<()> {
    match args.what {
        BenchWhat::Sim { world, seed, duration } => bench_sim(&world, seed, duration),
        BenchWhat::Backbone { frames } => bench_backbone(frames),
        BenchWhat::Replay { data, sim_seconds, out } => {
            print!("{}", crate::replay_cmd::bench_replay(&data, sim_seconds, &out)?);
            Ok(())
        }
        BenchWhat::Engine { repeats, exact_repeats, json, rows } => {
            crate::bench_engine::run(repeats, exact_repeats, json, &rows)
        }
        BenchWhat::Mppi { iterations } => crate::bench_mppi::bench_mppi(iterations),
        BenchWhat::Buffer { seconds, capacity } => {
            print!("{}", crate::bench_learning::bench_buffer(seconds, capacity)?);
            Ok(())
        }
        BenchWhat::Adapt { world, seeds, seconds, tau, hold } => {
            let seeds = crate::nav_bench::parse_seeds(&seeds)?;
            print!("{}", crate::bench_learning::bench_adapt(&world, &seeds, seconds, tau, hold)?);
            Ok(())
        }
        BenchWhat::Nav {
            world,
            vehicle,
            seeds,
            laps,
            methods,
            offline_worlds,
            offline_seconds,
            r_max,
            nav_config,
            out,
        } => {
            let text = crate::nav_bench::run(crate::nav_bench::NavBenchArgs {
                world: &world,
                vehicle: vehicle.as_deref(),
                seeds: crate::nav_bench::parse_seeds(&seeds)?,
                laps,
                methods: crate::closed_loop::Method::parse_list(&methods)?,
                offline_worlds,
                offline_seconds,
                r_max,
                nav_config: nav_config.as_deref(),
                out: &out,
            })?;
            print!("{text}");
            Ok(())
        }
        #[cfg(feature = "dinov2")]
        BenchWhat::Dinov2 { repeats } => bench_dinov2(repeats),
    }
}

fn bench_sim(world_name: &str, seed: u64, duration: f64) -> Result<()> {
    let t = Instant::now();
    let (world, vehicle, sensors) = crate::sim_cmd::scenario(world_name, None, seed)?;
    let generation = t.elapsed();
    let speed = 0.4 * vehicle.max_speed_mps;
    let (start, mut follower) = crate::sim_cmd::figure_eight_follower(&world, 3.0 * speed, speed)?;
    let mut sim = Simulator::new(world, vehicle, sensors, start, seed)?;
    let steps = (duration * sim.sensors.imu_rate_hz).round() as usize;
    let (mut physics, mut camera, mut range) = (Duration::ZERO, Duration::ZERO, Duration::ZERO);
    let (mut frames, mut scans, mut points) = (0, 0, 0);
    let total = Instant::now();
    for _ in 0..steps {
        let t = Instant::now();
        let command = follower.command(&sim.state, &sim.vehicle);
        let events = sim.advance(&command);
        physics += t.elapsed();
        for e in events {
            match e {
                SensorEvent::CameraDue { .. } => {
                    let t = Instant::now();
                    std::hint::black_box(sim.render_camera());
                    camera += t.elapsed();
                    frames += 1;
                }
                SensorEvent::RangeDue { .. } => {
                    let t = Instant::now();
                    points += std::hint::black_box(sim.range_scan()).0.len();
                    range += t.elapsed();
                    scans += 1;
                }
                _ => {}
            }
        }
    }
    let wall = total.elapsed().as_secs_f64();
    let c = &sim.sensors.camera;
    println!("## salon bench sim --world {world_name} --seed {seed} --duration {duration}\n");
    println!("threads: {}; world generation {:.2} s\n", rayon::current_num_threads(), generation.as_secs_f64());
    println!("| part | wall time | per call |");
    println!("|---|---|---|");
    println!(
        "| physics + IMU + odometry ({} steps at {} Hz) | {:.2} s | {:.1} µs |",
        steps,
        sim.sensors.imu_rate_hz,
        physics.as_secs_f64(),
        physics.as_secs_f64() * 1e6 / steps as f64
    );
    println!(
        "| camera {}×{} ({frames} frames) | {:.2} s | {:.2} ms |",
        c.width,
        c.height,
        camera.as_secs_f64(),
        camera.as_secs_f64() * 1e3 / frames.max(1) as f64
    );
    println!(
        "| range sensor ({scans} scans, {:.0} points each) | {:.2} s | {:.2} ms |",
        points as f64 / scans.max(1) as f64,
        range.as_secs_f64(),
        range.as_secs_f64() * 1e3 / scans.max(1) as f64
    );
    println!("| **total** | **{wall:.2} s** | **{:.1}× real time** |", duration / wall);
    Ok(())
}

fn bench_backbone(frames: usize) -> Result<()> {
    use salon_vision::backbone::Backbone;
    let (world, vehicle, sensors) = crate::sim_cmd::scenario("offroad", None, 0)?;
    let course = world.course.clone();
    let sim = Simulator::new(
        world,
        vehicle,
        sensors,
        salon_sim::vehicle::VehicleState::at(course[0][0], course[0][1], 0.5),
        0,
    )?;
    let image = sim.render_camera();
    let rgb = salon_vision::image::RgbImage::new(image.width, image.height, image.rgb)?;
    let backbone = salon_vision::backbone::BuiltinBackbone::new(Default::default())?;
    let t = Instant::now();
    let mut size = (0, 0, 0);
    for _ in 0..frames.max(1) {
        let f = std::hint::black_box(backbone.features(&rgb)?);
        size = (f.channels, f.width, f.height);
    }
    let per = t.elapsed().as_secs_f64() / frames.max(1) as f64;
    println!("## salon bench backbone --frames {frames}\n");
    println!("| backbone | input | features | per frame | frames/s |");
    println!("|---|---|---|---|---|");
    println!(
        "| `{}` | {}×{} | {}×{}×{} | {:.2} ms | {:.0} |",
        backbone.id(),
        rgb.width,
        rgb.height,
        size.0,
        size.2,
        size.1,
        per * 1e3,
        1.0 / per
    );
    Ok(())
}

#[cfg(feature = "dinov2")]
fn bench_dinov2(repeats: usize) -> Result<()> {
    use salon_vision::dinov2::{Dinov2, Dinov2Config};
    println!("## salon bench dinov2 --repeats {repeats}\n");
    println!("threads: {}\n", rayon::current_num_threads());
    println!("| model | input | tokens | first pass | best of {repeats} |");
    println!("|---|---|---|---|---|");
    for (name, dim, heads, w, h) in [("ViT-S/14", 384, 6, 224, 224), ("ViT-B/14", 768, 12, 686, 364)] {
        let config = Dinov2Config { input_width: w, input_height: h, ..Dinov2Config::default() };
        let model = Dinov2::random(dim, 12, heads, 0, config, 0)?;
        let pixels = salon_vision::dinov2::candle_core::Tensor::zeros(
            (3, h, w),
            salon_vision::dinov2::candle_core::DType::F32,
            &salon_vision::dinov2::candle_core::Device::Cpu,
        )?;
        let t = Instant::now();
        let (tokens, gh, gw) = model.patch_tokens(&pixels)?;
        let first = t.elapsed().as_secs_f64();
        let mut best = f64::INFINITY;
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            std::hint::black_box(model.patch_tokens(&pixels)?);
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!(
            "| {name} (random weights) | {w}×{h} | {gw}×{gh} (+1 CLS), {} dims | {:.0} ms | {:.0} ms |",
            tokens.dims()[1],
            first * 1e3,
            best * 1e3
        );
    }
    Ok(())
}
