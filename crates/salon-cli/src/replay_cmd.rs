//! `salon replay --bag PATH --profile FILE --out DIR`: the whole pipeline on a recording
//! (salon-pipeline's `replay`), with a progress bar on stderr.

use anyhow::Result;
use clap::Args;
use salon_io::progress::Progress;
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::replay_viewed;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReplayArgs {
    /// A ROS 1 bag, an MCAP file, or a rosbag2 folder.
    #[arg(long)]
    bag: PathBuf,
    /// The robot's profile (profiles/atv.toml, profiles/wheelchair.toml, profiles/quadruped.toml, …).
    #[arg(long, required_unless_present = "publish")]
    profile: Option<PathBuf>,
    #[arg(long, required_unless_present = "publish")]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Another backbone than the profile's `vision.backbone` (builtin, dinov2).
    #[arg(long)]
    backbone: Option<String>,
    /// DINOv2 weights, instead of the profile's `vision.weights`.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Play the recording onto DDS (ROS 2) at its recorded pace instead, for `salon node` or any
    /// ROS 2 subscriber (cargo feature `ros2`; a ROS 1 bag is re-encoded as ROS 2 CDR).
    #[arg(long)]
    publish: bool,
    /// With --publish: the DDS domain (ROS_DOMAIN_ID).
    #[arg(long, default_value_t = 0)]
    domain: u16,
    /// With --publish: times the recorded pace (0: as fast as possible).
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// With --publish: seconds to wait for subscribers to be discovered before the first message.
    #[arg(long, default_value_t = 2.0)]
    discovery_wait: f64,
    /// With --publish: a topic not to publish (another publisher has it); repeat for more.
    #[arg(long)]
    exclude: Vec<String>,
    /// With --publish: play the recording this many times in a row (a soak of `salon node`; the
    /// messages' header stamps repeat, so the node restarts its clock at each pass).
    #[arg(long = "loop", default_value_t = 1)]
    passes: usize,
    /// Also write every map update to a rerun recording (FILE.rrd: camera with the costmap,
    /// costmap, speedmap, points, robot; open it with `rerun FILE.rrd`). Cargo feature `rerun`.
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
}

pub fn run(args: ReplayArgs) -> Result<()> {
    if args.publish {
        let settings = crate::node_cmd::PublishSettings {
            domain_id: args.domain,
            rate: args.rate,
            discovery_s: args.discovery_wait,
            exclude: args.exclude.clone(),
            passes: args.passes,
        };
        return crate::node_cmd::publish(&args.bag, settings);
    }
    let (Some(profile_path), Some(out)) = (&args.profile, &args.out) else {
        anyhow::bail!("salon replay needs --profile and --out (or --publish)");
    };
    let mut profile = Profile::load(profile_path)?;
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
    let mut viewer = salon_pipeline::view::rerun_recording(args.rerun.as_deref(), "salon replay")?;
    let mut progress = |now: i64, span: Option<(i64, i64)>| {
        if args.quiet {
            return;
        }
        // Recording seconds from the first message read (the index's span, where it has one).
        let start = span.map_or_else(|| *first_ns.get_or_insert(now), |(a, _)| a);
        done_s = (now - start) as f64 * 1e-9;
        let total_s = span.map_or(f64::NAN, |(a, b)| (b - a) as f64 * 1e-9);
        bar.get_or_insert_with(|| Progress::new("replay", total_s, "s of recording")).update(done_s, "");
    };
    let viewer = viewer.as_mut().map(|v| v.as_mut() as &mut dyn salon_pipeline::view::MapViewer);
    let report = replay_viewed(&args.bag, &profile, out, &mut progress, viewer)?;
    if let Some(bar) = bar.as_mut() {
        bar.finish(done_s, &format!("{} map updates", report.map_updates));
    }
    println!("{}", report.text);
    Ok(())
}
