//! The open-loop learning drive (`salon drive`): a waypoint follower drives the figure-8
//! while the engine learns: camera → backbone → codebook descriptors → lidar points → BEV
//! map; IMU → roughness → experience buffer → GPs → costmap and speedmap. One click-label on
//! a tree. At the end the learned costs are compared with the ground truth.

use anyhow::{Context, Result};
use salon_core::Salon;
use salon_pipeline::picture::figure::{map_figure, Ramp};
use salon_pipeline::robots::{engine_config, for_world, sim_of};
use salon_pipeline::sim_source::{open_loop_drive, prior_clicks, prior_describer, OpenLoopDrive};
use salon_vision::spec::BackboneSpec;
use std::fmt::Write as _;
use std::path::Path;

pub struct DriveReport {
    /// The Markdown summary (also written to `summary.md`).
    pub text: String,
}

/// One open-loop learning drive.
pub struct Drive<'a> {
    pub world: &'a str,
    pub seed: u64,
    /// Simulated seconds.
    pub duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    pub speed: Option<f64>,
    /// The robot: built-in name or profile file (default: the world's own).
    pub robot: Option<&'a str>,
    /// Codebook size (default: the robot's `vision.kmeans.k`).
    pub k: Option<usize>,
    /// Costmap and speedmap pictures every this many seconds, into `out`.
    pub maps_every: f64,
    pub out: Option<&'a Path>,
    pub backbone: &'a BackboneSpec,
}

/// Drives the figure-8 open loop while learning; compares the learned costs with the truth.
pub fn drive(d: &Drive) -> Result<DriveReport> {
    let (world_name, seed, duration, maps_every, out) = (d.world, d.seed, d.duration, d.maps_every, d.out);
    let mut robot = for_world(world_name, d.robot)?;
    if let Some(k) = d.k {
        robot.vision.kmeans.k = k;
    }
    let vision = prior_describer(world_name, seed.wrapping_add(1000), &robot, d.backbone)?;
    let clicks = prior_clicks(world_name, seed.wrapping_add(1000), &robot, &vision)?;
    let top_speed = sim_of(&robot)?.vehicle.max_speed_mps;
    let fraction = d.speed.map_or(0.4, |s| s / top_speed);
    let mut salon = Salon::new(engine_config(&robot, vision.residual_max), vision.k())?;
    let max_velocity = salon.config().maps.max_velocity_mps;
    let mut next_picture = maps_every;
    let mut last = None;
    let drive = OpenLoopDrive {
        world: world_name,
        robot: &robot,
        seed,
        duration_s: duration,
        speed_fraction: &|_| fraction,
        vision_every_scans: 1,
        // Maps at 2 Hz.
        update_every_scans: 5,
        clicks: &clicks,
    };
    let r_max = salon.config().maps.r_max;
    let sim = open_loop_drive(&drive, &vision, &mut salon, &mut |t, update, _| {
        if let Some(dir) = out {
            if t + 1e-9 >= next_picture {
                let m = &update.maps;
                let title = format!("costmap at {:.1} m/s, {t:.0} s", m.cost_speed_mps);
                map_figure(m, m.cost(), &Ramp::cost(), &title, None)
                    .save(&dir.join(format!("costmap_{:03}s.png", t.round() as u64)))?;
                let title = format!("speed limit for r_max {:.2}, {t:.0} s", r_max);
                map_figure(m, m.speed_mps(), &Ramp::speed(max_velocity), &title, None)
                    .save(&dir.join(format!("speedmap_{:03}s.png", t.round() as u64)))?;
                next_picture += maps_every;
            }
        }
        last = Some(update.clone());
        Ok(())
    })?;
    let update = last.context("the drive was too short for a single map update")?;
    let maps = &update.maps;
    // Compare with the ground truth: mean learned cost per true class over known cells that are
    // neither OOD nor tall obstacles (both lethal whatever the GP says)
    // (the maps are in the odometry's frame; each cell's class is where it truly is).
    let classes = &sim.world.config.classes;
    let world_from_odometry = sim.world_from_odometry();
    let mut sum = vec![0.0; classes.len()];
    let mut count = vec![0usize; classes.len()];
    let (mut ood_lethal, mut ood_flagged) = (0, 0);
    let (mut obstacles, mut obstacles_lethal) = (0, 0);
    for j in 0..maps.size[1] {
        for i in 0..maps.size[0] {
            let idx = j * maps.size[0] + i;
            if !maps.known()[idx] {
                continue;
            }
            let [cx, cy] = maps.cell_centre_m([i, j]);
            let p = world_from_odometry.apply([cx, cy, 0.0]);
            let c = sim.world.class_at(p[0], p[1]);
            if maps.ood()[idx] {
                ood_flagged += 1;
                ood_lethal += classes[c].lethal as usize;
                continue;
            }
            if maps.obstacle()[idx] {
                obstacles += 1;
                obstacles_lethal += classes[c].lethal as usize;
                continue;
            }
            sum[c] += maps.cost()[idx] as f64;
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
    let _ = writeln!(text, "Tall-obstacle cells: {obstacles}, of which {obstacles_lethal} truly lethal.");
    Ok(DriveReport { text })
}
