//! `salon demo`: the README's main command. A few laps of the figure-8 with SALON learning
//! online from an empty buffer and one click on a tree (of a prior run's frame), MPPI driving on its maps, and a safety
//! driver keeping score. At the end, a folder of pictures that tell the story:
//!
//! * `camera_*.png`, `costmap_*.png`, `speedmap_*.png` at 5, 10 and 60 s (adaptation);
//! * `cost_at_*mps.png`: the final costmap at increasing speeds, and `speed_at_rmax_*.png`:
//!   the final speedmap at increasing tolerated roughness (risk);
//! * `path.png`: the path over the world, blue (slow) to red (fast), interventions ringed;
//! * `laps.md`: the lap table; `summary.md`: all of it in one page.

use crate::backbone_args::BackboneArgs;
use anyhow::{Context, Result};
use clap::Args;
use salon_core::{Maps, Salon};
use salon_eval::closed_loop::{self, LoopConfig, Observer};
use salon_eval::demo;
use salon_io::progress::Progress;
use salon_pipeline::robots::{for_world, sim_of};
use salon_pipeline::sim_source::prior_describer;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct DemoArgs {
    /// World preset (offroad, urban, park) or TOML file.
    #[arg(long, default_value = "offroad")]
    world: String,
    /// The robot: atv, wheelchair, quadruped, or a profile file (`profiles/*.toml`; default: the
    /// world's own).
    #[arg(long, alias = "vehicle")]
    robot: Option<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 3)]
    laps: usize,
    /// The tolerated roughness of the speedmap (default: the robot's `salon.maps.r_max`).
    #[arg(long)]
    r_max: Option<f64>,
    /// Closed-loop settings (MPPI, judge, map rates, …) as TOML; `salon config --nav` prints the defaults.
    #[arg(long)]
    nav_config: Option<PathBuf>,
    /// Stop after this much driving (s), laps done or not: for a quick look.
    #[arg(long)]
    max_seconds: Option<f64>,
    #[arg(long, default_value = "demo-out")]
    out: PathBuf,
    /// `first_minute.gif`: the camera with the costmap on it, the costmap and the speedmap,
    /// one frame every `--animation-every` seconds of driving up to this many (0: none).
    #[arg(long, default_value_t = 60.0)]
    animation_seconds: f64,
    #[arg(long, default_value_t = 3.0)]
    animation_every: f64,
    /// Also write the engine's final state into `--out`: `experience.bin` (the buffer, as
    /// `salon drive` would load it) and `descriptors.bin` (the known cells' descriptors), the
    /// inputs of the map update, for benchmarks and tests of the GP engine (`docs/formats.md`).
    #[arg(long)]
    save_state: bool,
    /// Click a lethal terrain yourself instead of the automatic click: a frame of a prior run
    /// (a PNG, say from `salon sim --seed 7 --out prior`), with `--pixel X,Y`.
    #[arg(long, requires = "pixel")]
    click_image: Option<PathBuf>,
    /// The pixel (x, y) to click on `--click-image`.
    #[arg(long, value_parser = parse_pixel, requires = "click_image")]
    pixel: Option<[usize; 2]>,
    /// The clicked label's name.
    #[arg(long, default_value = "tree")]
    click_name: String,
    /// Also write every map update to a rerun recording (FILE.rrd: camera with the costmap,
    /// costmap, speedmap, lidar points, robot and planned path; open it with `rerun FILE.rrd`).
    /// Cargo feature `rerun`.
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    #[command(flatten)]
    backbone: BackboneArgs,
}

pub fn parse_pixel(text: &str) -> std::result::Result<[usize; 2], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let number = |s: &str| s.trim().parse::<usize>().map_err(|_| format!("`{text}` is not X,Y in pixels"));
    match parts.as_slice() {
        [x, y] => Ok([number(x)?, number(y)?]),
        _ => Err(format!("`{text}` is not X,Y in pixels")),
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    let wall = Instant::now();
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut config = LoopConfig::load(args.nav_config.as_deref())?.for_run(&args.world, args.seed, args.laps);
    config.max_total_s = args.max_seconds.unwrap_or(f64::INFINITY);
    if let (Some(image), Some(pixel)) = (&args.click_image, args.pixel) {
        config.click = Some((image.clone(), pixel, args.click_name.clone()));
    }
    let mut robot = for_world(&args.world, args.robot.as_deref())?;
    if let Some(r) = args.r_max {
        robot.salon.maps.r_max = r;
    }
    tracing::info!("salon demo: fitting the prior codebook on another world (seed {}) …", config.prior_seed);
    let vision = prior_describer(&args.world, config.prior_seed, &robot, &args.backbone.spec_in(&robot.vision)?)?;
    let v_max = sim_of(&robot)?.vehicle.max_speed_mps;
    let laps = args.laps;
    let mut bar = Progress::new("salon demo", laps as f64, "laps");
    let mut progress = |t: f64, laps_driven: f64, stats: &[salon_nav::metrics::LapStats]| {
        let interventions: usize = stats.iter().map(|l| l.interventions).sum();
        bar.update(laps_driven, &format!("{t:.0} s driven · {interventions} interventions in the laps done"));
    };
    let mut viewer = salon_pipeline::view::rerun_recording(args.rerun.as_deref(), "salon demo")?;
    let (out, save_state) = (args.out.clone(), args.save_state);
    let mut risk_pictures =
        |engine: &Salon, maps: &Maps| demo::end_of_run_pictures(engine, maps, &out, v_max, save_state);
    let mut observer = Observer {
        snapshot_times_s: demo::snapshot_times(args.animation_seconds, args.animation_every)?,
        progress: Some(&mut progress),
        at_end: Some(&mut risk_pictures),
        clock: None,
        viewer: viewer.as_mut().map(|v| v.as_mut() as &mut dyn salon_pipeline::view::MapViewer),
    };
    tracing::info!("salon demo: {} laps of the figure-8 in `{}`, learning from scratch", args.laps, args.world);
    let result = closed_loop::run_salon(&config, &robot, &vision, &mut observer)?;
    drop(observer);
    let interventions: usize = result.laps.iter().map(|l| l.interventions).sum();
    bar.finish(result.laps.len() as f64, &format!("{:.0} s driven · {interventions} interventions", result.sim_s));
    let header = demo::DemoHeader { world: &args.world, seed: args.seed, laps: args.laps };
    let text = demo::write_outputs(&args.out, &header, result, &config, &robot, args.animation_seconds, wall)?;
    print!("{text}");
    Ok(())
}
