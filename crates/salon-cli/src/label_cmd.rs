//! `salon label`: one click on an image, given on the command line, or many in the browser
//! (`--serve`): frames of the simulator or of a recording, with what the engine makes
//! of each pixel drawn on them; a click saves a label and the overlays follow.

use crate::backbone_args::BackboneArgs;
use crate::label_server;
use anyhow::{bail, Context, Result};
use clap::Args;
use salon_core::codebook::Codebook;
use salon_core::{Maps, Salon};
use salon_eval::closed_loop::{self, LoopConfig, Observer};
use salon_eval::methods::Method;
use salon_io::image::read_png;
use salon_pipeline::describe::Describer;
use salon_pipeline::labeler::{Frame, LabelSession, LabelerSettings};
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::{replay_keeping, KeepFrames};
use salon_pipeline::robots::for_world;
use salon_pipeline::sim_drive::{click_pixel, prior_describer};
use salon_vision::labels::{click_descriptor, LabelEntry, LabelFile};
use std::collections::BTreeMap;
use std::io::Write as _;
use std::net::TcpListener;
use std::path::{Path, PathBuf};

/// The page the labeler serves.
const PAGE: &str = include_str!("label_page.html");

#[derive(Args)]
pub struct LabelArgs {
    /// Label in the browser: serve the click-labeler (see the options under "serve") instead of
    /// taking one click from `--image` and `--pixel`.
    #[arg(long)]
    serve: bool,
    #[arg(long, required_unless_present = "serve")]
    image: Option<PathBuf>,
    /// The clicked pixel, `X,Y` (column, row).
    #[arg(long, required_unless_present = "serve")]
    pixel: Option<String>,
    /// The cost the clicked terrain stands for (1.0: lethal, like a tree).
    #[arg(long, default_value_t = 1.0)]
    cost: f64,
    /// The codebook the descriptor is made with (`--serve` makes its own, and writes it to the
    /// served folder as `codebook.bin`).
    #[arg(long)]
    codebook: Option<PathBuf>,
    #[command(flatten)]
    backbone: BackboneArgs,
    #[arg(long, default_value = "label")]
    name: String,
    /// Radius of the patch averaged around the pixel (input pixels). 2, as the benches' and the
    /// demo's clicks: a wider patch mixes in what lies around a thin trunk.
    #[arg(long, default_value_t = 2)]
    radius: usize,
    /// The label file; an existing one keeps its labels and gains the new ones.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    serve_args: ServeArgs,
}

#[derive(Args)]
#[command(next_help_heading = "serve")]
struct ServeArgs {
    /// Frames of a recording (ROS 1 bag, MCAP, rosbag2 folder), replayed with `--profile`: the
    /// engine serves as the recording left it. Without it, the simulator's.
    #[arg(long, requires = "profile")]
    bag: Option<PathBuf>,
    /// The robot's profile, with `--bag`.
    #[arg(long, requires = "bag")]
    profile: Option<PathBuf>,
    /// Without `--bag`: the simulated world driven first (offroad, urban, park).
    #[arg(long, default_value = "offroad")]
    world: String,
    /// The simulated robot (default: the world's own).
    #[arg(long)]
    robot: Option<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seconds of simulated driving (SALON learning, no label given) before the frames are served.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// One frame kept every so many seconds of driving or recording.
    #[arg(long, default_value_t = 3.0)]
    every: f64,
    /// At most this many frames.
    #[arg(long, default_value_t = 100)]
    max_frames: usize,
    /// The speed (m/s) the overlay's costs are computed at.
    #[arg(long, default_value_t = 2.0)]
    speed: f64,
    /// The address served on: this machine only unless told otherwise (anyone who reaches the
    /// page can add labels).
    #[arg(long, default_value = "127.0.0.1")]
    bind: String,
    /// The port (0: any free one; the address is printed).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// The served folder: the page, the frames and their overlays are written here.
    #[arg(long, default_value = "label-site")]
    site: PathBuf,
}

pub fn run(args: LabelArgs) -> Result<()> {
    if args.serve {
        return run_serve(args);
    }
    let (Some(image_path), Some(pixel_text), Some(codebook_path)) = (&args.image, &args.pixel, &args.codebook) else {
        bail!("one click needs --image, --pixel and --codebook (or label in the browser with --serve)");
    };
    let parts: Vec<&str> = pixel_text.split(',').collect();
    let [x, y] = parts[..] else { bail!("--pixel must be X,Y (got {pixel_text:?})") };
    let pixel = [
        x.trim().parse().with_context(|| format!("--pixel: bad X {x:?}"))?,
        y.trim().parse().with_context(|| format!("--pixel: bad Y {y:?}"))?,
    ];
    if !args.cost.is_finite() {
        bail!("--cost must be a finite number");
    }
    let backbone = args.backbone.spec()?.build()?;
    let codebook = read_codebook(codebook_path)?;
    let image = read_png(image_path)?;
    let descriptor = click_descriptor(&image, backbone.as_ref(), &codebook, pixel, args.radius)?;
    let mut file = if args.out.exists() {
        let text = std::fs::read_to_string(&args.out).with_context(|| format!("cannot read {}", args.out.display()))?;
        LabelFile::from_toml(&text, &args.out.display().to_string())?
    } else {
        LabelFile::default()
    };
    file.labels.push(LabelEntry {
        name: args.name.clone(),
        cost: args.cost,
        descriptor: descriptor.clone(),
        backbone: backbone.id(),
        source: format!("{} pixel {},{}", image_path.display(), pixel[0], pixel[1]),
    });
    salon_io::atomic::write(&args.out, file.to_toml()?)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "label `{}` (cost {}) at pixel {:?}: descriptor {:?} → {} ({} labels)",
        args.name,
        args.cost,
        pixel,
        descriptor,
        args.out.display(),
        file.labels.len()
    );
    Ok(())
}

fn read_codebook(path: &Path) -> Result<Codebook> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read codebook {}", path.display()))?;
    Codebook::from_bytes(&bytes).with_context(|| format!("codebook {}", path.display()))
}

fn run_serve(args: LabelArgs) -> Result<()> {
    let s = &args.serve_args;
    if !(s.every.is_finite() && s.every > 0.0) {
        bail!("--every must be a positive number of seconds, not {}", s.every);
    }
    if s.max_frames == 0 {
        bail!("--max-frames must be at least 1");
    }
    // Bind first: a taken port is reported before minutes of driving.
    let listener = TcpListener::bind((s.bind.as_str(), s.port))
        .with_context(|| format!("cannot listen on {}:{}", s.bind, s.port))?;
    let (describer, engine, frames) = if let Some(bag) = &s.bag {
        recording_frames(bag, s, &args.backbone)?
    } else {
        simulated_frames(s, &args.backbone)?
    };
    let settings = LabelerSettings { view_speed_mps: s.speed, click_radius_px: args.radius };
    let session = LabelSession::new(describer, engine, frames, &args.out, settings)?;
    write_site(&s.site, &session)?;
    let address = listener.local_addr()?;
    if !address.ip().is_loopback() {
        eprintln!("note: serving on {address}: anyone who reaches it can add labels to {}", args.out.display());
    }
    println!(
        "salon label: {} frames at http://{address}/ (labels → {}; Ctrl-C to stop)",
        session.frames().len(),
        args.out.display()
    );
    std::io::stdout().flush()?;
    label_server::serve(listener, session, &s.site)
}

/// The page and the frames into the served folder (the overlays are drawn when asked for).
fn write_site(site: &Path, session: &LabelSession) -> Result<()> {
    for dir in ["frames", "overlays"] {
        let path = site.join(dir);
        std::fs::create_dir_all(&path).with_context(|| format!("cannot create {}", path.display()))?;
    }
    salon_io::atomic::write(site.join("index.html"), PAGE).context("cannot write the page")?;
    // The labels are descriptors over this codebook: `salon label --image` takes it too.
    salon_io::atomic::write(site.join("codebook.bin"), session.describer().codebook.to_bytes())
        .context("cannot write codebook.bin")?;
    for f in session.frames() {
        let path = site.join("frames").join(format!("{}.png", f.name));
        salon_pipeline::picture::write_rgb_png(&path, f.image.width, f.image.height, &f.image.rgb)?;
    }
    Ok(())
}

/// SALON drives the simulated world for `--seconds` from an empty buffer, with no label; its
/// camera frames and its experience are served.
fn simulated_frames(s: &ServeArgs, backbone: &BackboneArgs) -> Result<(Describer, Salon, Vec<Frame>)> {
    if !(s.seconds.is_finite() && s.seconds > 0.0) {
        bail!("--seconds must be a positive number, not {}", s.seconds);
    }
    let mut robot = for_world(&s.world, s.robot.as_deref())?;
    // The person labels in the browser: no automatic click before driving.
    if let Some(sim) = robot.sim.as_mut() {
        sim.click_classes.clear();
    }
    let mut config = LoopConfig::default().for_run(&s.world, s.seed, 1000);
    config.max_total_s = s.seconds;
    eprintln!("salon label: fitting the codebook on a prior world (seed {}) …", config.prior_seed);
    let describer = prior_describer(&s.world, config.prior_seed, &robot, &backbone.spec_in(&robot.vision)?)?;
    let count = ((s.seconds / s.every).floor() as usize).clamp(1, s.max_frames);
    let times: Vec<f64> = (0..count).map(|i| (i + 1) as f64 * s.every).collect();
    let mut learned: Option<Salon> = None;
    let mut keep_engine = |engine: &Salon, _: &Maps| -> Result<()> {
        let mut copy = Salon::new(engine.config().clone(), engine.bev().descriptor_len())?;
        copy.replace_buffer(engine.buffer().clone())?;
        learned = Some(copy);
        Ok(())
    };
    let mut observer = Observer { snapshot_times_s: times, at_end: Some(&mut keep_engine), ..Default::default() };
    eprintln!(
        "salon label: SALON drives `{}` for {:.0} s, learning, before the frames are served …",
        s.world, s.seconds
    );
    let result =
        closed_loop::run(&config, &robot, Method::Salon, Some(&describer), &Default::default(), &mut observer)?;
    drop(observer);
    let engine = learned.context("the drive ended before its first map")?;
    let classes = salon_pipeline::scenario::world_config(&s.world)?.classes;
    let frames = result
        .snapshots
        .into_iter()
        .enumerate()
        .map(|(i, snap)| {
            let truth = classes
                .iter()
                .enumerate()
                .filter_map(|(c, class)| {
                    click_pixel(&snap.camera_classes, snap.camera.width, c as u8).map(|p| (class.name.clone(), p))
                })
                .collect();
            Frame { name: format!("{i:04}"), time_s: snap.time_s, image: snap.camera, truth }
        })
        .collect();
    Ok((describer, engine, frames))
}

/// The recording replayed with its profile (into `--site`/replay); frames kept every `--every` s.
fn recording_frames(bag: &Path, s: &ServeArgs, backbone: &BackboneArgs) -> Result<(Describer, Salon, Vec<Frame>)> {
    let profile_path = s.profile.as_deref().context("--bag needs --profile")?;
    let mut profile = Profile::load(profile_path)?;
    if backbone.backbone != "builtin" || backbone.weights.is_some() {
        profile.vision.backbone = backbone.backbone.clone();
        if let Some(w) = &backbone.weights {
            profile.vision.weights = w.display().to_string();
        }
    }
    eprintln!("salon label: replaying {} …", bag.display());
    let keep = KeepFrames { every_s: s.every, max_frames: s.max_frames };
    let (report, end) = replay_keeping(bag, &profile, &s.site.join("replay"), &mut |_, _| {}, Some(keep))?;
    eprintln!("salon label: {} map updates, {} rows of experience", report.map_updates, report.buffer_rows);
    let describer = end.describer.with_context(|| {
        format!("{}: the profile names no camera and points, so there is nothing to label", profile_path.display())
    })?;
    if end.frames.is_empty() {
        bail!("{}: no camera frame reached a map update", bag.display());
    }
    let frames = end
        .frames
        .into_iter()
        .enumerate()
        .map(|(i, (time_s, image))| Frame { name: format!("{i:04}"), time_s, image, truth: BTreeMap::new() })
        .collect();
    Ok((describer, end.engine, frames))
}
