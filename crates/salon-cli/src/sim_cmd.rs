//! `salon sim`: drive a course in a simulated world and write what the sensors saw.
//!
//! Output (documented in docs/formats.md): `recording.mcap` (every stream as standard ROS 2
//! messages, see `sim_recording`; `salon replay` reads it), `camera/*.png` + `camera.csv`, `lidar/*.bin` (float32 x, y, z
//! in the range sensor's frame) + `lidar.csv`, `imu.csv` (with the shock column), `odometry.csv`,
//! `world.png` (top-down, path coloured by speed), `truth.csv`, `meta.toml`; with `--classes`,
//! `classes/*.png` (class id per pixel).

use anyhow::Result;
use clap::Args;
use salon_pipeline::robots::for_world;
use salon_pipeline::scenario::world_config;
use salon_pipeline::sim_recording::{simulate, SimRun};
use std::path::PathBuf;

#[derive(Args)]
pub struct SimArgs {
    /// World preset (offroad for the ATV, urban for the wheelchair, park for the quadruped),
    /// or a TOML file of a world configuration (see --print-config).
    #[arg(long, default_value = "offroad")]
    world: String,
    /// The robot: atv, wheelchair, quadruped (default: the world's own), or a profile file whose
    /// `[sim]` section holds the vehicle and sensor mounts (see --print-config).
    #[arg(long, alias = "vehicle")]
    robot: Option<String>,
    /// Print the world configuration and the robot's profile as TOML (to edit and pass back) and exit.
    #[arg(long)]
    print_config: bool,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    #[arg(long)]
    speed: Option<f64>,
    /// Write every n-th camera frame as PNG (the camera runs at 10 Hz).
    #[arg(long, default_value_t = 10)]
    camera_every: usize,
    /// Also write each PNG frame's class ids (`classes/NNNNNN.png`, 8-bit, the index into
    /// meta.toml's `classes`, 255 for sky): the ground truth a segmenter trains on.
    #[arg(long)]
    classes: bool,
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: SimArgs) -> Result<()> {
    if args.print_config {
        let world = world_config(&args.world)?;
        let robot = for_world(&args.world, args.robot.as_deref())?;
        println!("# world (save as world.toml, pass with --world world.toml)\n{}", toml::to_string(&world)?);
        println!("# robot (save as robot.toml, pass with --robot robot.toml)\n{}", toml::to_string(&robot)?);
        return Ok(());
    }
    let Some(out) = args.out else { anyhow::bail!("`salon sim` needs --out DIR (or --print-config)") };
    let run = SimRun {
        world: args.world,
        robot: args.robot,
        seed: args.seed,
        duration: args.duration,
        speed: args.speed,
        camera_every: args.camera_every,
        classes: args.classes,
        out,
    };
    println!("{}", simulate(&run)?);
    Ok(())
}
