//! `salon`: the command-line front end. Each command lives in its own module;
//! this file only parses arguments and reports errors.

#![forbid(unsafe_code)]

mod backbone_args;
mod bench_cmd;
mod demo_cmd;
mod drive_cmd;
mod fuzz_cmd;
mod label_cmd;
mod node_cmd;
mod profile_cmd;
mod replay_cmd;
mod roughness_cmd;
mod sim_cmd;
mod vision_cmd;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "salon",
    version,
    about = "SALON: self-supervised adaptive traversability learning for off-road robots"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: laps of the figure-8 in a simulated world, SALON learning online from one
    /// click while MPPI drives on its maps; pictures and the lap table in the output folder.
    Demo(demo_cmd::DemoArgs),
    /// Roughness from IMU (and shock) recordings, and fitting its parameters to annotations.
    Roughness(roughness_cmd::RoughnessCommand),
    /// Drive a course in a simulated world and write camera frames, lidar scans, IMU and odometry.
    Sim(sim_cmd::SimArgs),
    /// Run the whole pipeline on a recording (ROS 1 bag, MCAP) with a robot profile; write the
    /// maps as MCAP (GridMap, OccupancyGrid, camera overlay), PNG snapshots and a summary.
    Replay(replay_cmd::ReplayArgs),
    /// Live on a ROS 2 graph over DDS (no ROS installation needed; cargo feature `ros2`): the
    /// profile's topics in, GridMap, OccupancyGrid and the camera overlay out.
    Node(node_cmd::NodeArgs),
    /// Robot profiles for `salon replay`: print a simulated robot's, or check a file.
    Profile(profile_cmd::ProfileArgs),
    /// Codebooks: k-means centres of backbone features.
    Codebook(vision_cmd::CodebookArgs),
    /// Labels: one click on an image (the descriptor under a pixel, saved as a label: a lethal
    /// terrain, say), or many in the browser with `--serve`.
    Label(label_cmd::LabelArgs),
    /// Learn while driving the simulator (open loop): costmap and speedmap pictures, and the learned
    /// costs against the ground truth.
    Drive(drive_cmd::DriveArgs),
    /// Measured performance (Markdown tables).
    Bench(bench_cmd::BenchArgs),
    /// Print the full default configuration as TOML (every constant, with its default).
    Config(ConfigArgs),
    /// Mutation fuzzing of every parser (bags, MCAP, CDR, message definitions, TOML, PNG, JPEG),
    /// seeded from the real data; crashing inputs are saved.
    Fuzz(fuzz_cmd::FuzzArgs),
}

#[derive(clap::Args)]
struct ConfigArgs {
    /// The closed loop's settings (`salon demo --nav-config`, `salon bench nav --nav-config`) instead
    /// of the engine's.
    #[arg(long)]
    nav: bool,
}

/// A reader that closes the pipe early (`salon config | head`) ends the output; that is not a
/// crash, so it ends the program quietly. Every other panic reports as Rust does.
fn quiet_on_closed_pipe() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or_default();
        if message.contains("Broken pipe") {
            std::process::exit(0);
        }
        report(info);
    }));
}

/// The libraries' `tracing` events to standard error, filtered by `RUST_LOG` (default `info`:
/// progress lines, notes and warnings; `RUST_LOG=warn` for warnings only).
fn install_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .with_target(false)
        .init();
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
    install_logging();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo_cmd::run(args),
        Command::Roughness(cmd) => roughness_cmd::run(cmd),
        Command::Sim(args) => sim_cmd::run(args),
        Command::Replay(args) => replay_cmd::run(args),
        Command::Node(args) => node_cmd::run(args),
        Command::Profile(args) => profile_cmd::run(args),
        Command::Bench(args) => bench_cmd::run(args),
        Command::Drive(args) => drive_cmd::run(args),
        Command::Codebook(args) => vision_cmd::run_codebook(args),
        Command::Label(args) => label_cmd::run(args),
        Command::Fuzz(args) => fuzz_cmd::run(args),
        Command::Config(args) if args.nav => {
            toml::to_string(&salon_eval::config::LoopConfig::default()).map(|text| print!("{text}")).map_err(Into::into)
        }
        Command::Config(_) => salon_pipeline::config_file::default_toml().map(|text| print!("{text}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
