//! `salon node --profile FILE`: salon live on a ROS 2 graph, over DDS (cargo feature `ros2`);
//! and `salon replay --publish`, which plays a recording onto DDS for it.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct NodeArgs {
    /// The robot's profile: its topics, frames, calibration and `vision.codebook_file`.
    #[arg(long)]
    profile: PathBuf,
    /// The DDS domain (ROS_DOMAIN_ID).
    #[arg(long, default_value_t = 0)]
    domain: u16,
    /// `maps.mcap` and `summary.md` of the session go here, as `salon replay` writes them.
    #[arg(long, default_value = "node-out")]
    out: PathBuf,
    /// Stop after this many seconds without a message, once one came (default: run until stopped).
    #[arg(long)]
    until_idle: Option<f64>,
    /// Stop after this many seconds in all.
    #[arg(long)]
    max_seconds: Option<f64>,
    /// The message type of a topic where it is not the usual one: `--type /shock=std_msgs/Float32`.
    #[arg(long = "type", value_name = "TOPIC=TYPE")]
    types: Vec<String>,
    /// Seconds between the rate and latency lines on stderr (0: none).
    #[arg(long, default_value_t = 10.0)]
    report_every: f64,
    /// Read reliably (lost samples are sent again): only reliable publishers match, such as
    /// `salon replay --publish`. Default: best effort, ROS's sensor-data QoS, which every
    /// publisher matches.
    #[arg(long)]
    reliable: bool,
    /// Seconds to wait, before starting, for the first message of `topics.tf_static` (when the
    /// profile lacks a sensor mount) and of `topics.camera_info` (when it lacks
    /// `calibration.camera`; its intrinsics are then used).
    #[arg(long, default_value_t = 30.0)]
    startup_wait: f64,
}

#[cfg(feature = "ros2")]
pub fn run(args: NodeArgs) -> Result<()> {
    use anyhow::Context;
    let profile = salon_pipeline::profile::Profile::load(&args.profile)?;
    let mut types = std::collections::BTreeMap::new();
    for t in &args.types {
        let (topic, type_name) = t.split_once('=').with_context(|| format!("--type {t:?}: expected TOPIC=TYPE"))?;
        types.insert(topic.to_string(), type_name.to_string());
    }
    let settings = salon_pipeline::ros2::NodeSettings {
        domain_id: args.domain,
        until_idle_s: args.until_idle,
        max_seconds: args.max_seconds,
        types,
        report_every_s: args.report_every,
        reliable: args.reliable,
        startup_wait_s: args.startup_wait,
    };
    tracing::info!(
        "salon node: `{}` on DDS domain {}; maps on /salon/maps, /salon/costmap, /salon/camera_costmap",
        profile.name,
        args.domain
    );
    let report = salon_pipeline::ros2::run_node(&profile, &settings, &args.out)?;
    println!("{}", report.text);
    Ok(())
}

#[cfg(not(feature = "ros2"))]
pub fn run(_: NodeArgs) -> Result<()> {
    anyhow::bail!(NOT_BUILT)
}

/// Why the live commands are missing from this build.
#[cfg(not(feature = "ros2"))]
pub const NOT_BUILT: &str = "this salon was built without ROS 2: `cargo build --release -p salon-cli --features ros2`";

/// `salon replay --publish`'s options (read only by a build with the feature `ros2`).
#[cfg_attr(not(feature = "ros2"), allow(dead_code))]
pub struct PublishSettings {
    pub domain_id: u16,
    pub rate: f64,
    pub discovery_s: f64,
    pub exclude: Vec<String>,
    pub passes: usize,
}

/// `salon replay --publish`: the recording onto DDS instead of through the pipeline.
#[cfg(feature = "ros2")]
pub fn publish(bag: &std::path::Path, settings: PublishSettings) -> Result<()> {
    let PublishSettings { domain_id, rate, discovery_s, exclude, passes } = settings;
    tracing::info!("salon replay --publish: {} onto DDS domain {domain_id} at {rate}× …", bag.display());
    let play = salon_pipeline::ros2::PlaySettings { domain_id, rate, discovery_s, exclude, passes };
    let r = salon_pipeline::ros2::play(bag, &play)?;
    let total: usize = r.published.values().sum();
    println!(
        "published {total} messages of {:.1} s of recording in {:.1} s on {} topics",
        r.recording_s,
        r.wall_s,
        r.published.len()
    );
    for (topic, n) in &r.published {
        println!("  {topic}: {n}");
    }
    for (why, n) in &r.skipped {
        println!("  not published: {n} × {why}");
    }
    Ok(())
}

#[cfg(not(feature = "ros2"))]
pub fn publish(_: &std::path::Path, _: PublishSettings) -> Result<()> {
    anyhow::bail!(NOT_BUILT)
}
