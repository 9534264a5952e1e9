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
use salon_eval::methods::Method;
use salon_io::progress::Progress;
use salon_pipeline::picture::animation::{enlarged, padded_to_largest, side_by_side, write_gif, SHEET};
use salon_pipeline::picture::figure::{map_figure, Ramp};
use salon_pipeline::picture::write_rgb_png;
use salon_pipeline::robots::{for_world, sim_of};
use salon_pipeline::sim_drive::prior_describer;
use std::fmt::Write as _;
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
    #[command(flatten)]
    backbone: BackboneArgs,
}

/// Times of the still snapshots (s of driving): how far the maps have come after 5, 10 and 60 s.
const STILLS_S: [f64; 3] = [5.0, 10.0, 60.0];
/// Seconds each frame of `first_minute.gif` is shown.
const ANIMATION_FRAME_S: f64 = 0.5;

/// The snapshot times: the stills and every `every` seconds up to `until` (none for 0), in order.
fn snapshot_times(stills: &[f64], until: f64, every: f64) -> Result<Vec<f64>> {
    anyhow::ensure!(until.is_finite() && until >= 0.0, "--animation-seconds must be 0 or more, not {until}");
    let mut times = stills.to_vec();
    if until > 0.0 {
        anyhow::ensure!(every.is_finite() && every > 0.0, "--animation-every must be positive, not {every}");
        anyhow::ensure!(
            until / every <= 1000.0,
            "--animation-seconds / --animation-every asks for more than 1,000 frames"
        );
        times.extend((1..=(until / every + 1e-9).floor() as usize).map(|k| k as f64 * every));
    }
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    Ok(times)
}

fn parse_pixel(text: &str) -> std::result::Result<[usize; 2], String> {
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
    eprintln!("salon demo: fitting the prior codebook on another world (seed {}) …", config.prior_seed);
    let vision = prior_describer(&args.world, config.prior_seed, &robot, &args.backbone.spec_in(&robot.vision)?)?;
    let v_max = sim_of(&robot)?.vehicle.max_speed_mps;
    let laps = args.laps;
    let mut bar = Progress::new("salon demo", laps as f64, "laps");
    let mut progress = |t: f64, laps_driven: f64, stats: &[salon_nav::metrics::LapStats]| {
        let interventions: usize = stats.iter().map(|l| l.interventions).sum();
        bar.update(laps_driven, &format!("{t:.0} s driven · {interventions} interventions in the laps done"));
    };
    let out = args.out.clone();
    let save_state = args.save_state;
    let mut risk_pictures = |engine: &Salon, maps: &Maps| -> Result<()> {
        if save_state {
            salon_io::atomic::write(out.join("experience.bin"), engine.buffer().to_bytes())
                .context("cannot write experience.bin")?;
            let (_, descriptors) = engine.bev().known_cells();
            let bytes = salon_core::maps::descriptors_to_bytes(&descriptors, engine.bev().descriptor_len());
            salon_io::atomic::write(out.join("descriptors.bin"), bytes).context("cannot write descriptors.bin")?;
        }
        for f in [0.2, 0.4, 0.6, 0.8] {
            let speed = f * v_max;
            let cost = engine.cost_at_speed(maps, speed)?;
            let title = format!("cost at {speed:.1} m/s, end of the run");
            map_figure(maps, &cost, &Ramp::cost(), &title, None)
                .save(&out.join(format!("cost_at_{speed:.1}mps.png")))?;
        }
        for r in [0.1, 0.2, 0.3, 0.5] {
            if let Some(speed) = engine.speed_at_r_max(maps, r)? {
                let title = format!("speed limit for r_max {r:.1}, end of the run");
                map_figure(maps, &speed, &Ramp::speed(v_max), &title, None)
                    .save(&out.join(format!("speed_at_rmax_{r:.1}.png")))?;
            }
        }
        Ok(())
    };
    let mut observer = Observer {
        snapshot_times_s: snapshot_times(&STILLS_S, args.animation_seconds, args.animation_every)?,
        progress: Some(&mut progress),
        at_end: Some(&mut risk_pictures),
        clock: None,
    };
    eprintln!("salon demo: {} laps of the figure-8 in `{}`, learning from scratch", args.laps, args.world);
    let result = closed_loop::run(&config, &robot, Method::Salon, Some(&vision), &Default::default(), &mut observer)?;
    drop(observer);
    let interventions: usize = result.laps.iter().map(|l| l.interventions).sum();
    bar.finish(result.laps.len() as f64, &format!("{:.0} s driven · {interventions} interventions", result.sim_s));
    // The stills: the first snapshot at or after each of their times.
    let stills: Vec<usize> =
        STILLS_S.iter().filter_map(|&t| result.snapshots.iter().position(|s| s.time_s + 1e-9 >= t)).collect();
    let mut frames = vec![];
    for (n, s) in result.snapshots.iter().enumerate() {
        let title = format!("costmap at {:.1} m/s, {:.0} s", s.maps.cost_speed_mps, s.time_s);
        let costmap = map_figure(&s.maps, &s.maps.cost(), &Ramp::cost(), &title, s.robot.as_ref());
        let title = format!("speed limit for r_max {:.2}, {:.0} s", robot.salon.maps.r_max, s.time_s);
        let speedmap = map_figure(&s.maps, &s.maps.speed_mps(), &Ramp::speed(v_max), &title, s.robot.as_ref());
        let c = &s.camera_with_costmap;
        if stills.contains(&n) {
            let tag = format!("{:03.0}s", s.time_s);
            write_rgb_png(&args.out.join(format!("camera_{tag}.png")), s.camera.width, s.camera.height, &s.camera.rgb)?;
            write_rgb_png(&args.out.join(format!("camera_costmap_{tag}.png")), c.width, c.height, &c.rgb)?;
            costmap.save(&args.out.join(format!("costmap_{tag}.png")))?;
            speedmap.save(&args.out.join(format!("speedmap_{tag}.png")))?;
        }
        if s.time_s <= args.animation_seconds + 1e-9 && args.animation_seconds > 0.0 {
            let camera = enlarged(c.width, c.height, &c.rgb, 2);
            frames.push(side_by_side(&[&camera, &costmap, &speedmap], 12));
        }
    }
    if !frames.is_empty() {
        // On the side-by-side background, so that the padding does not show.
        let frames = padded_to_largest(frames, SHEET);
        write_gif(&args.out.join("first_minute.gif"), &frames, ANIMATION_FRAME_S)?;
    }
    let (world, _, _) = salon_pipeline::scenario::scenario(&args.world, &robot, args.seed)?;
    salon_eval::tables::path_picture(&world, &result, v_max)?.save(&args.out.join("path.png"))?;
    let row = salon_eval::tables::Row { method: Method::Salon, r_max: None };
    let runs = [(row, result)];
    let table = salon_eval::tables::table(&runs, &[row], args.laps, None);
    let result = &runs[0].1;
    salon_io::atomic::write(args.out.join("laps.md"), &table).context("cannot write laps.md")?;
    let mut text = String::new();
    let _ = writeln!(text, "# salon demo --world {} --seed {} --laps {}\n", args.world, args.seed, args.laps);
    let _ = writeln!(
        text,
        "{} laps in {:.0} s of driving ({:.0} s wall), {} experience rows learned, {} safety-driver interventions.\n",
        result.laps.len(),
        result.sim_s,
        wall.elapsed().as_secs_f64(),
        result.buffer_rows,
        result.interventions.len()
    );
    if result.vision.frames > 0 {
        let v = result.vision;
        let _ = writeln!(
            text,
            "Vision: {} camera frames described ({:.1} per second of driving), {:.0} ms of wall time each on this \
             machine (backbone, projection and fusion: {:.1} frames/s at most in real time); `vision_latency_s` {} s.\n",
            v.frames,
            v.frames as f64 / result.sim_s.max(1e-9),
            1e3 * v.wall_s / v.frames as f64,
            v.frames as f64 / v.wall_s.max(1e-9),
            config.vision_latency_s
        );
    }
    if !result.finished {
        let why = if result.sim_s >= config.max_total_s {
            format!("--max-seconds {}", config.max_total_s)
        } else {
            format!("a lap took longer than {:.0} s", config.max_lap_s)
        };
        let _ = writeln!(text, "**The run stopped before its last lap: {why}.**\n");
    }
    text.push_str(&table);
    let _ = writeln!(text, "\n## Pictures\n");
    for s in &result.snapshots {
        let tag = format!("{:03.0}s", s.time_s);
        let _ = writeln!(text, "- at {:.0} s: `camera_{tag}.png`, `costmap_{tag}.png`, `speedmap_{tag}.png`", s.time_s);
    }
    let _ = writeln!(
        text,
        "- at the end: `cost_at_*mps.png` (costmap at rising speeds), `speed_at_rmax_*.png` (speedmap at rising R_max)"
    );
    let _ = writeln!(
        text,
        "- `path.png`: the path, blue (slow) to red (fast); white rings: interventions; yellow: take-overs when stuck"
    );
    salon_io::atomic::write(args.out.join("summary.md"), &text).context("cannot write summary.md")?;
    print!("{text}");
    Ok(())
}
