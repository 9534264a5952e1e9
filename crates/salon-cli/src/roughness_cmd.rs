//! `salon roughness`: one roughness value per window of an IMU recording, and
//! `salon roughness fit`: roughness parameters fitted to annotations.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use salon_core::roughness::fit::{fit, FitConfig};
use salon_core::roughness::{roughness_series, windows_at_times, RoughnessConfig, RoughnessModel, Signal};
use salon_pipeline::{config_file, imu_csv};
use std::io::Write;
use std::path::PathBuf;

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RoughnessCommand {
    #[command(subcommand)]
    action: Option<RoughnessAction>,
    #[command(flatten)]
    compute: ComputeArgs,
}

#[derive(Subcommand)]
enum RoughnessAction {
    /// Fit weights, bands and offset to annotations in [0, 1]; prints the parameters as TOML.
    Fit(FitArgs),
}

#[derive(Args)]
struct ComputeArgs {
    /// CSV with a `time` column (seconds) and any of ax ay az wx wy wz shock.
    #[arg(long)]
    imu: Option<PathBuf>,
    /// A salon configuration (TOML); only its [roughness] section is used here.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where to write `time,roughness` (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    rates: RateArgs,
}

#[derive(Args)]
struct RateArgs {
    /// IMU rate in Hz; default: measured from the file.
    #[arg(long)]
    imu_rate: Option<f64>,
    /// Shock-travel rate in Hz; default: measured from the file.
    #[arg(long)]
    shock_rate: Option<f64>,
}

#[derive(Args)]
struct FitArgs {
    #[arg(long)]
    imu: PathBuf,
    /// CSV `time,label`: annotations in [0, 1] for the windows ending at those times.
    #[arg(long)]
    labels: PathBuf,
    /// Starting parameters (TOML); default: the reference ATV parameters.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    rates: RateArgs,
    /// Random restarts of the optimiser.
    #[arg(long, default_value_t = FitConfig::default().restarts)]
    restarts: usize,
    /// Seed of the restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(cmd: RoughnessCommand) -> Result<()> {
    match cmd.action {
        Some(RoughnessAction::Fit(args)) => run_fit(args),
        None => run_compute(cmd.compute),
    }
}

/// Sets the configured rates to what the file shows (or to the flags), saying so when they differ.
fn settle_rates(config: &mut RoughnessConfig, recording: &imu_csv::ImuCsv, rates: &RateArgs) -> Result<()> {
    let measured = |signal: Signal| {
        recording.streams.iter().find(|(s, _)| *s == signal).and_then(|(_, v)| imu_csv::median_rate_hz(v))
    };
    let imu_signal = config.signals().into_iter().find(|s| !s.is_shock());
    if let Some(s) = imu_signal {
        let rate = rates.imu_rate.or_else(|| measured(s));
        if let Some(r) = rate {
            if (r - config.imu_rate_hz).abs() > 0.02 * config.imu_rate_hz {
                tracing::warn!(
                    "using an IMU rate of {r:.2} Hz (roughness.imu_rate_hz is {}); set --imu-rate to override",
                    config.imu_rate_hz
                );
            }
            config.imu_rate_hz = r;
        }
    }
    if config.signals().contains(&Signal::Shock) {
        if let Some(r) = rates.shock_rate.or_else(|| measured(Signal::Shock)) {
            config.shock_rate_hz = r;
        }
    }
    config.validate().context("roughness configuration after setting the rates")?;
    Ok(())
}

fn run_compute(args: ComputeArgs) -> Result<()> {
    let Some(imu) = args.imu else { bail!("`salon roughness` needs --imu FILE.csv (or the `fit` subcommand)") };
    let mut config = config_file::load(args.config.as_deref())?.roughness;
    let recording = imu_csv::read(&imu)?;
    settle_rates(&mut config, &recording, &args.rates)?;
    let model = RoughnessModel::new(config)?;
    let (series, skipped) = roughness_series(&model, &recording.streams)
        .with_context(|| format!("computing roughness of {}", imu.display()))?;
    let mut text = String::from("time,roughness\n");
    for s in &series {
        text.push_str(&format!("{:.9},{}\n", s.end_ns as f64 * 1e-9, s.roughness));
    }
    match &args.out {
        Some(path) => {
            salon_io::atomic::write(path, &text).with_context(|| format!("cannot write {}", path.display()))?
        }
        None => std::io::stdout().write_all(text.as_bytes())?,
    }
    tracing::info!(
        "{} windows from {} rows of {}; {} skipped for gaps",
        series.len(),
        recording.rows,
        imu.display(),
        skipped
    );
    Ok(())
}

fn run_fit(args: FitArgs) -> Result<()> {
    let mut config = config_file::load(args.config.as_deref())?.roughness;
    let recording = imu_csv::read(&args.imu)?;
    settle_rates(&mut config, &recording, &args.rates)?;
    let labels = imu_csv::read_labels(&args.labels)?;
    let times: Vec<i64> = labels.iter().map(|l| l.0).collect();
    let windows = windows_at_times(&config, &recording.streams, &times)?;
    let mut used_windows = vec![];
    let mut used_labels = vec![];
    for (w, (_, label)) in windows.into_iter().zip(&labels) {
        if let Some(w) = w {
            used_windows.push(w);
            used_labels.push(*label);
        }
    }
    let dropped = labels.len() - used_windows.len();
    if used_windows.is_empty() {
        bail!("none of the {} labels has a complete IMU window ending at its time", labels.len());
    }
    let settings = FitConfig { restarts: args.restarts, seed: args.seed, ..FitConfig::default() };
    let result = fit(&config, &used_windows, &used_labels, &settings)?;
    #[derive(serde::Serialize)]
    struct Out<'a> {
        roughness: &'a RoughnessConfig,
    }
    println!(
        "# salon roughness fit: {} labelled windows ({} labels without a full window skipped)",
        result.windows, dropped
    );
    println!(
        "# summed L1 error {:.6} (mean {:.6} per window); starting parameters: {:.6}",
        result.l1_error,
        result.l1_error / result.windows as f64,
        result.initial_l1_error
    );
    println!("# {} evaluations", result.evaluations);
    print!("{}", toml::to_string(&Out { roughness: &result.config })?);
    Ok(())
}
