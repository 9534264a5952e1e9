//! `salon profile`: print the profile of a simulated robot (the files in `profiles/`
//! are its output), or check a profile file.

use anyhow::{bail, Result};
use clap::Args;
use salon_pipeline::profile::Profile;
use salon_pipeline::robots::sim_profile_toml;
use std::path::PathBuf;

#[derive(Args)]
pub struct ProfileArgs {
    /// Print the profile of a simulated robot: atv, wheelchair or quadruped.
    #[arg(long)]
    sim: Option<String>,
    /// Check a profile file and print it with every default filled in.
    #[arg(long)]
    check: Option<PathBuf>,
}

pub fn run(args: ProfileArgs) -> Result<()> {
    match (&args.sim, &args.check) {
        (Some(name), None) => print!("{}", sim_profile_toml(name)?),
        (None, Some(path)) => {
            let profile = Profile::load(path)?;
            print!("{}", toml::to_string(&profile)?);
            eprintln!("{}: ok", path.display());
        }
        _ => bail!("give one of --sim NAME or --check FILE"),
    }
    Ok(())
}
