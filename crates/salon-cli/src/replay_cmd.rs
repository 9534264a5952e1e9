//! `salon replay --bag PATH --profile FILE --out DIR`: the whole pipeline on a recording
//! (salon-pipeline's `replay`), with a progress bar on stderr.

use anyhow::Result;
use clap::Args;
use salon_io::progress::Progress;
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::replay;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReplayArgs {
    /// A ROS 1 bag, an MCAP file, or a rosbag2 folder.
    #[arg(long)]
    bag: PathBuf,
    /// The robot's profile (profiles/atv.toml, profiles/wheelchair.toml, profiles/quadruped.toml, …).
    #[arg(long)]
    profile: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Another backbone than the profile's `vision.backbone` (builtin, dinov2).
    #[arg(long)]
    backbone: Option<String>,
    /// DINOv2 weights, instead of the profile's `vision.weights`.
    #[arg(long)]
    weights: Option<PathBuf>,
}

pub fn run(args: ReplayArgs) -> Result<()> {
    let mut profile = Profile::load(&args.profile)?;
    if let Some(name) = args.backbone {
        profile.vision.backbone = name;
    }
    if let Some(w) = args.weights {
        profile.vision.weights = w.display().to_string();
    }
    profile.vision.backbone_spec()?;
    let mut bar: Option<Progress> = None;
    let mut first_ns: Option<i64> = None;
    let mut done_s = 0.0;
    let report = replay(&args.bag, &profile, &args.out, &mut |now, span| {
        if args.quiet {
            return;
        }
        // Recording seconds from the first message read (the index's span, where it has one).
        let start = span.map_or_else(|| *first_ns.get_or_insert(now), |(a, _)| a);
        done_s = (now - start) as f64 * 1e-9;
        let total_s = span.map_or(f64::NAN, |(a, b)| (b - a) as f64 * 1e-9);
        bar.get_or_insert_with(|| Progress::new("replay", total_s, "s of recording")).update(done_s, "");
    })?;
    if let Some(bar) = bar.as_mut() {
        bar.finish(done_s, &format!("{} map updates", report.map_updates));
    }
    println!("{}", report.text);
    Ok(())
}
