//! `salon replay --bag PATH --profile FILE --out DIR`: the whole pipeline on a recording
//! (salon-pipeline's `replay`), with a progress bar on stderr.

use anyhow::Result;
use clap::Args;
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::replay;
use std::io::IsTerminal;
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
    let mut bar = Progress::new(!args.quiet);
    let report = replay(&args.bag, &profile, &args.out, &mut |now, span| bar.show(now, span))?;
    bar.finish();
    println!("{}", report.text);
    Ok(())
}

/// Recording time done and left, on stderr.
struct Progress {
    on: bool,
    terminal: bool,
    last_shown: i64,
}

impl Progress {
    fn new(on: bool) -> Progress {
        Progress { on, terminal: std::io::stderr().is_terminal(), last_shown: i64::MIN }
    }

    fn show(&mut self, now: i64, span: Option<(i64, i64)>) {
        // Every 1 s of recording on a terminal, every 10 % (or 30 s) in a log.
        let step = match (self.terminal, span) {
            (true, _) => 1_000_000_000,
            (false, Some((a, b))) => ((b - a) / 10).max(1),
            (false, None) => 30_000_000_000,
        };
        if !self.on || now < self.last_shown.saturating_add(step) {
            return;
        }
        self.last_shown = now;
        let line = match span {
            Some((a, b)) if b > a => {
                let f = ((now - a) as f64 / (b - a) as f64).clamp(0.0, 1.0);
                let filled = (f * 30.0).round() as usize;
                format!(
                    "[{}{}] {:.1} s of {:.1} s, {:.1} s left",
                    "#".repeat(filled),
                    ".".repeat(30 - filled),
                    (now - a) as f64 * 1e-9,
                    (b - a) as f64 * 1e-9,
                    (b - now).max(0) as f64 * 1e-9
                )
            }
            _ => format!("{:.1} s of recording (length unknown: no index)", now as f64 * 1e-9),
        };
        if self.terminal {
            eprint!("\r{line}   ");
        } else {
            eprintln!("{line}");
        }
    }

    fn finish(&self) {
        if self.on && self.terminal {
            eprintln!();
        }
    }
}
