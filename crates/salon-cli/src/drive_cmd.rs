//! `salon drive`: the whole learning pipeline on the simulator, open loop. A
//! waypoint follower drives the figure-8 while the engine learns: camera →
//! built-in backbone → codebook descriptors → lidar points → BEV map; IMU →
//! roughness → experience buffer → GPs → costmap and speedmap. One click-label
//! on a tree. At the end the learned costs are compared with the ground truth.
//!
//! The closed loop (MPPI driving on the maps, `salon demo`) is in `closed_loop.rs`.

use crate::picture::Canvas;
use anyhow::{Context, Result};
use clap::Args;
use salon_core::{Maps, Salon};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct DriveArgs {
    #[arg(long, default_value = "offroad")]
    world: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    #[arg(long)]
    speed: Option<f64>,
    /// Codebook size.
    #[arg(long, default_value_t = 8)]
    k: usize,
    /// Write costmap and speedmap pictures every this many seconds.
    #[arg(long, default_value_t = 10.0)]
    maps_every: f64,
    #[arg(long)]
    out: PathBuf,
}

fn colour(t: f64, cold: [f64; 3], hot: [f64; 3]) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    std::array::from_fn(|k| (255.0 * (cold[k] + (hot[k] - cold[k]) * t)) as u8)
}

/// A map layer as a picture (north up), unknown cells grey, OOD cells magenta.
pub fn map_picture(maps: &Maps, values: &[f32], max: f64, cold: [f64; 3], hot: [f64; 3]) -> Canvas {
    let [nx, ny] = maps.size;
    let scale = (400 / nx.max(ny)).max(1);
    let mut canvas = Canvas::new(nx * scale, ny * scale);
    for j in 0..ny {
        for i in 0..nx {
            let idx = j * nx + i;
            let c = if !maps.known[idx] {
                [90, 90, 90]
            } else if maps.ood[idx] {
                [255, 0, 255]
            } else {
                colour(values[idx] as f64 / max, cold, hot)
            };
            for dy in 0..scale {
                for dx in 0..scale {
                    canvas.set((i * scale + dx) as i64, ((ny - 1 - j) * scale + dy) as i64, c);
                }
            }
        }
    }
    canvas
}

pub struct DriveReport {
    /// The Markdown summary (also written to `summary.md`).
    pub text: String,
}

pub fn drive(
    world_name: &str,
    seed: u64,
    duration: f64,
    speed: Option<f64>,
    k: usize,
    maps_every: f64,
    out: Option<&Path>,
) -> Result<DriveReport> {
    let vision = crate::pipeline::Vision::prior(world_name, seed.wrapping_add(1000), k)?;
    let vehicle = crate::sim_cmd::vehicle_config(world_name, None)?;
    let fraction = speed.map_or(0.4, |s| s / vehicle.max_speed_mps);
    let config = crate::pipeline::learning_config(&vehicle, vision.residual_max, 0.3);
    let mut salon = Salon::new(config, k)?;
    let max_velocity = salon.config().maps.max_velocity_mps;
    let mut next_picture = maps_every;
    let mut last = None;
    let drive = crate::pipeline::OpenLoopDrive {
        world: world_name,
        vehicle: None,
        seed,
        duration_s: duration,
        speed_fraction: &|_| fraction,
        vision_every_scans: 1,
        // Maps at 2 Hz.
        update_every_scans: 5,
        click_tree: true,
    };
    let sim = crate::pipeline::open_loop_drive(&drive, &vision, &mut salon, &mut |t, update, _| {
        if let Some(dir) = out {
            if t + 1e-9 >= next_picture {
                map_picture(&update.maps, &update.maps.cost, 1.0, [0.05, 0.05, 0.2], [1.0, 0.9, 0.1])
                    .save(&dir.join(format!("costmap_{:03}s.png", t.round() as u64)))?;
                map_picture(&update.maps, &update.maps.speed_mps, max_velocity, [0.8, 0.1, 0.1], [0.1, 0.8, 0.2])
                    .save(&dir.join(format!("speedmap_{:03}s.png", t.round() as u64)))?;
                next_picture += maps_every;
            }
        }
        last = Some(update.clone());
        Ok(())
    })?;
    let update = last.context("the drive was too short for a single map update")?;
    let maps = &update.maps;
    // Compare with the ground truth: mean learned cost per true class over known, non-OOD cells.
    let classes = &sim.world.config.classes;
    let mut sum = vec![0.0; classes.len()];
    let mut count = vec![0usize; classes.len()];
    let (mut ood_lethal, mut ood_flagged) = (0, 0);
    for j in 0..maps.size[1] {
        for i in 0..maps.size[0] {
            let idx = j * maps.size[0] + i;
            if !maps.known[idx] {
                continue;
            }
            let p = [
                maps.origin_m[0] + (i as f64 + 0.5) * maps.resolution_m,
                maps.origin_m[1] + (j as f64 + 0.5) * maps.resolution_m,
            ];
            let c = sim.world.class_at(p[0], p[1]);
            if maps.ood[idx] {
                ood_flagged += 1;
                ood_lethal += classes[c].lethal as usize;
                continue;
            }
            sum[c] += maps.cost[idx] as f64;
            count[c] += 1;
        }
    }
    let mut text = String::new();
    let _ = writeln!(text, "# salon drive --world {world_name} --seed {seed} --duration {duration}\n");
    let _ = writeln!(
        text,
        "{} experience rows ({} labels), α_S = {:.3}, costmap at {:.1} m/s\n",
        update.buffer_rows, update.label_rows, maps.alpha_s, maps.cost_speed_mps
    );
    let _ = writeln!(text, "| true class | known cells | mean learned cost | true 2–30 Hz band power at this speed |");
    let _ = writeln!(text, "|---|---|---|---|");
    for (c, class) in classes.iter().enumerate() {
        if count[c] == 0 {
            continue;
        }
        let truth =
            salon_sim::sim::expected_band_power(&sim.world, &sim.vehicle, c, maps.cost_speed_mps.max(0.1), 2.0, 30.0);
        let mean = sum[c] / count[c] as f64;
        let _ = writeln!(text, "| {} | {} | {:.3} | {:.3} |", class.name, count[c], mean, truth);
    }
    let _ = writeln!(text, "\nOOD cells: {ood_flagged}, of which {ood_lethal} truly lethal.");
    Ok(DriveReport { text })
}

pub fn run(args: DriveArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let report = drive(&args.world, args.seed, args.duration, args.speed, args.k, args.maps_every, Some(&args.out))?;
    std::fs::write(args.out.join("summary.md"), &report.text).context("cannot write summary.md")?;
    print!("{}", report.text);
    Ok(())
}
