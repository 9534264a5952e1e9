//! `salon label`: one click on an image, given on the command line, or many in the browser
//! (`--serve`): frames of the simulator or of a recording, with what the engine makes
//! of each pixel drawn on them; a click saves a label and the overlays follow.

use crate::backbone_args::BackboneArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use salon_core::codebook::Codebook;
use salon_eval::label_frames;
use salon_io::image::read_png;
use salon_pipeline::label_server;
use salon_pipeline::labeler::{LabelSession, LabelerSettings};
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::KeepFrames;
use salon_pipeline::robots::for_world;
use salon_vision::labels::{click_descriptor, LabelEntry};
use std::io::Write as _;
use std::net::TcpListener;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct LabelArgs {
    /// Label in the browser: serve the click-labeler (see the options under "serve") instead of
    /// taking one click from `--image` and `--pixel`.
    #[arg(long)]
    serve: bool,
    #[arg(long, required_unless_present = "serve")]
    image: Option<PathBuf>,
    /// The clicked pixel, `X,Y` (column, row).
    #[arg(long, required_unless_present = "serve", value_parser = crate::demo_cmd::parse_pixel)]
    pixel: Option<[usize; 2]>,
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
    let (Some(image_path), Some(pixel), Some(codebook_path)) = (&args.image, args.pixel, &args.codebook) else {
        bail!("one click needs --image, --pixel and --codebook (or label in the browser with --serve)");
    };
    if !args.cost.is_finite() {
        bail!("--cost must be a finite number");
    }
    let backbone = args.backbone.spec()?.build()?;
    let codebook = read_codebook(codebook_path)?;
    let image = read_png(image_path)?;
    let descriptor = click_descriptor(&image, backbone.as_ref(), &codebook, pixel, args.radius)?;
    let mut file = salon_pipeline::labeler::load_labels(&args.out)?;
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
    let keep = KeepFrames { every_s: s.every, max_frames: s.max_frames };
    let (describer, engine, frames) = if let Some(bag) = &s.bag {
        let profile_path = s.profile.as_deref().context("--bag needs --profile")?;
        let mut profile = Profile::load(profile_path)?;
        if args.backbone.backbone != "builtin" || args.backbone.weights.is_some() {
            profile.vision.backbone = args.backbone.backbone.clone();
            if let Some(w) = &args.backbone.weights {
                profile.vision.weights = w.display().to_string();
            }
        }
        label_frames::recording(bag, &profile, &s.site.join("replay"), keep)
            .with_context(|| format!("{} with {}", bag.display(), profile_path.display()))?
    } else {
        let robot = for_world(&s.world, s.robot.as_deref())?;
        let backbone = args.backbone.spec_in(&robot.vision)?;
        label_frames::simulated(&s.world, robot, s.seed, s.seconds, keep, &backbone)?
    };
    let settings = LabelerSettings { view_speed_mps: s.speed, click_radius_px: args.radius };
    let session = LabelSession::new(describer, engine, frames, &args.out, settings)?;
    label_server::write_site(&s.site, &session)?;
    let address = listener.local_addr()?;
    if !address.ip().is_loopback() {
        tracing::warn!("serving on {address}: anyone who reaches it can add labels to {}", args.out.display());
    }
    println!(
        "salon label: {} frames at http://{address}/ (labels → {}; Ctrl-C to stop)",
        session.frames().len(),
        args.out.display()
    );
    std::io::stdout().flush()?;
    label_server::serve(listener, session, &s.site)
}
