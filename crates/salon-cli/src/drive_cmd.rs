//! `salon drive`: the whole learning pipeline on the simulator, open loop. A
//! waypoint follower drives the figure-8 while the engine learns: camera →
//! built-in backbone → codebook descriptors → lidar points → BEV map; IMU →
//! roughness → experience buffer → GPs → costmap and speedmap. One click-label
//! on a tree. At the end the learned costs are compared with the ground truth.
//! The drive itself is salon-eval's `drive`; the closed loop (MPPI driving on the maps,
//! `salon demo`) is salon-eval's `closed_loop`.

use crate::backbone_args::BackboneArgs;
use anyhow::{Context, Result};
use clap::Args;
use salon_eval::open_loop::{drive, Drive};
use std::path::PathBuf;

#[derive(Args)]
pub struct DriveArgs {
    #[arg(long, default_value = "offroad")]
    world: String,
    /// The robot: atv, wheelchair, quadruped, or a profile file (default: the world's own).
    #[arg(long)]
    robot: Option<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    #[arg(long)]
    speed: Option<f64>,
    /// Codebook size (default: the robot's `vision.kmeans.k`).
    #[arg(long)]
    k: Option<usize>,
    /// Write costmap and speedmap pictures every this many seconds.
    #[arg(long, default_value_t = 10.0)]
    maps_every: f64,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    backbone: BackboneArgs,
    /// A class is "driven on" (ranked, paired) after this many seconds under the vehicle.
    #[arg(long, default_value_t = 2.0)]
    min_driven_s: f64,
    /// Lethal cells within this distance (m) of the path are checked against the map.
    #[arg(long, default_value_t = 20.0)]
    lethal_reach_m: f64,
    /// Print one JSON object per class and one for the drive instead of the summary.
    #[arg(long)]
    json: bool,
}

pub fn run(args: DriveArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    // With the robot profile's `[vision.builtin]` and `[vision.dinov2]` settings.
    let vision = salon_pipeline::robots::for_world(&args.world, args.robot.as_deref())?.vision;
    let backbone = args.backbone.spec_in(&vision)?;
    let report = drive(&Drive {
        world: &args.world,
        robot: args.robot.as_deref(),
        seed: args.seed,
        duration: args.duration,
        speed: args.speed,
        k: args.k,
        maps_every: args.maps_every,
        out: Some(&args.out),
        backbone: &backbone,
        min_driven_s: args.min_driven_s,
        lethal_reach_m: args.lethal_reach_m,
    })?;
    salon_io::atomic::write(args.out.join("summary.md"), &report.text).context("cannot write summary.md")?;
    print!("{}", if args.json { report.json_lines() } else { report.text });
    Ok(())
}
