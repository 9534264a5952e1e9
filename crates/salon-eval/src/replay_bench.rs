//! `salon bench replay`: how fast recordings are read and replayed.

use anyhow::Result;
use salon_io::Recording;
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::replay;
use salon_pipeline::sim_recording::{simulate, SimRun};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// `salon bench replay`: decoding alone and the whole replay, on the real Husky recording
/// in both formats and on a simulated ATV recording, as a Markdown table.
pub fn bench_replay(data: &Path, sim_seconds: f64, out: &Path) -> Result<String> {
    let husky_mcap = data.join("rosbag2_mcap_converted/husky_outdoor_gps_test1");
    let husky_bag = data.join("rosbag1/robot_localization/husky_outdoor_gps_test1.bag");
    let husky = Profile::load(Path::new("profiles/husky.toml"))?;
    let atv = Profile::load(Path::new("profiles/atv.toml"))?;
    std::fs::create_dir_all(out)?;
    let sim_dir = out.join("sim");
    let sim_run = SimRun::recording("offroad", 3, sim_seconds, &sim_dir);
    // Its "wrote" line would land in the middle of the benchmark's Markdown on stdout: dropped.
    simulate(&sim_run)?;
    let sim_bag = sim_dir.join("recording.mcap");
    let mut t = String::from(
        "| recording | what | messages | recording (s) | wall (s) | messages / s | recording s / wall s |\n|---|---|---:|---:|---:|---:|---:|\n",
    );
    for (name, bag, profile, dir) in [
        ("Husky MCAP (zstd)", &husky_mcap, &husky, "husky-mcap"),
        ("Husky ROS 1 bag (bz2)", &husky_bag, &husky, "husky-bag"),
        ("simulated ATV MCAP (LZ4)", &sim_bag, &atv, "sim-atv"),
    ] {
        let t0 = Instant::now();
        let (mut n, mut first, mut last) = (0usize, i64::MAX, i64::MIN);
        for m in Recording::open(bag)? {
            let m = m?;
            m.channel.decode(&m.data)?;
            n += 1;
            first = first.min(m.log_time_ns);
            last = last.max(m.log_time_ns);
        }
        let wall = t0.elapsed().as_secs_f64();
        let span = (last - first) as f64 * 1e-9;
        let _ = writeln!(
            t,
            "| {name} | read + decode | {n} | {span:.1} | {wall:.2} | {:.0} | {:.0} |",
            n as f64 / wall,
            span / wall
        );
        let r = replay(bag, profile, &out.join(dir), &mut |_, _| {})?;
        let _ = writeln!(
            t,
            "| {name} | `salon replay` | {} | {:.1} | {:.2} | {:.0} | {:.1} |",
            r.messages_read,
            r.recording_s,
            r.wall_s,
            r.messages_read as f64 / r.wall_s,
            r.recording_s / r.wall_s
        );
    }
    Ok(t)
}
