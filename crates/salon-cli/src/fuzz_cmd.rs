//! `salon fuzz`: the parsers under mutated real input (`salon_eval::fuzz`).

use anyhow::{bail, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct FuzzArgs {
    /// Targets to fuzz, comma-separated: bag, mcap, cdr, msgdef, toml, png, jpeg, or all.
    #[arg(long, default_value = "all")]
    target: String,
    /// Executions per target.
    #[arg(long, default_value_t = 100_000)]
    runs: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The real data the seeds are cut from.
    #[arg(long, default_value = "../shared/data/real")]
    data: PathBuf,
    /// Where crashing inputs are written (`OUT/crashes/`).
    #[arg(long, default_value = "target/fuzz")]
    out: PathBuf,
}

pub fn run(args: FuzzArgs) -> Result<()> {
    let names: Vec<&str> =
        if args.target == "all" { salon_eval::fuzz::TARGETS.to_vec() } else { args.target.split(',').collect() };
    println!("| target | seeds | executions | per second | corpus | distinct outcomes | slowest | crashes |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut crashes = vec![];
    for name in names {
        let target = salon_eval::fuzz::target(name.trim(), &args.data)?;
        let r = salon_eval::fuzz::fuzz(&target, args.runs, args.seed, &args.out)?;
        println!(
            "| {} | {} | {} | {:.0} | {} | {} | {:.1} ms | {} |",
            r.target,
            target.seeds.len(),
            r.executions,
            r.executions as f64 / r.seconds.max(1e-9),
            r.corpus,
            r.outcomes,
            1e3 * r.slowest_s,
            r.crashes.len()
        );
        crashes.extend(r.crashes.into_iter().map(|(m, p)| format!("{name}: {m} ({})", p.display())));
    }
    if !crashes.is_empty() {
        bail!("{} crash(es):\n{}", crashes.len(), crashes.join("\n"));
    }
    Ok(())
}
