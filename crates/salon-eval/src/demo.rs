//! `salon demo`'s outputs, as a library: the snapshot times, the pictures at the end of the run
//! and the folder of stills, animation, path, lap table and summary the README shows.

use crate::closed_loop::{LoopConfig, RunResult};
use crate::methods::Method;
use anyhow::{Context, Result};
use salon_core::{Maps, Salon};
use salon_pipeline::picture::animation::{enlarged, padded_to_largest, side_by_side, write_gif, SHEET};
use salon_pipeline::picture::figure::{map_figure, Ramp};
use salon_pipeline::picture::write_rgb_png;
use salon_pipeline::profile::Profile;
use salon_pipeline::robots::sim_of;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// Times of the still snapshots (s of driving): how far the maps have come after 5, 10 and 60 s.
pub const STILLS_S: [f64; 3] = [5.0, 10.0, 60.0];
/// Seconds each frame of `first_minute.gif` is shown.
pub const ANIMATION_FRAME_S: f64 = 0.5;

/// The snapshot times: the stills ([`STILLS_S`]) and every `every` seconds up to `until` (none for 0), in order.
pub fn snapshot_times(until: f64, every: f64) -> Result<Vec<f64>> {
    anyhow::ensure!(until.is_finite() && until >= 0.0, "--animation-seconds must be 0 or more, not {until}");
    let mut times = STILLS_S.to_vec();
    if until > 0.0 {
        anyhow::ensure!(every.is_finite() && every > 0.0, "--animation-every must be positive, not {every}");
        anyhow::ensure!(
            until / every <= 1000.0,
            "--animation-seconds / --animation-every asks for more than 1,000 frames"
        );
        times.extend((1..=(until / every + 1e-9).floor() as usize).map(|k| k as f64 * every));
    }
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    Ok(times)
}

/// At the end of the run: the costmap at rising speeds (`cost_at_*mps.png`) and the speedmap at
/// rising R_max (`speed_at_rmax_*.png`) into `out`; with `save_state`, the engine's experience
/// and its descriptor map (`experience.bin`, `descriptors.bin`).
pub fn end_of_run_pictures(engine: &Salon, maps: &Maps, out: &Path, v_max: f64, save_state: bool) -> Result<()> {
    if save_state {
        salon_io::atomic::write(out.join("experience.bin"), engine.buffer().to_bytes())
            .context("cannot write experience.bin")?;
        let (_, descriptors) = engine.bev().known_cells();
        let bytes = salon_core::maps::descriptors_to_bytes(&descriptors, engine.bev().descriptor_len());
        salon_io::atomic::write(out.join("descriptors.bin"), bytes).context("cannot write descriptors.bin")?;
    }
    for f in [0.2, 0.4, 0.6, 0.8] {
        let speed = f * v_max;
        let cost = engine.cost_at_speed(maps, speed)?;
        let title = format!("cost at {speed:.1} m/s, end of the run");
        map_figure(maps, &cost, &Ramp::cost(), &title, None).save(&out.join(format!("cost_at_{speed:.1}mps.png")))?;
    }
    for r in [0.1, 0.2, 0.3, 0.5] {
        if let Some(speed) = engine.speed_at_r_max(maps, r)? {
            let title = format!("speed limit for r_max {r:.1}, end of the run");
            map_figure(maps, &speed, &Ramp::speed(v_max), &title, None)
                .save(&out.join(format!("speed_at_rmax_{r:.1}.png")))?;
        }
    }
    Ok(())
}

/// What the demo was asked for, for its summary's title.
pub struct DemoHeader<'a> {
    pub world: &'a str,
    pub seed: u64,
    pub laps: usize,
}

/// The demo's folder from its run: the stills at [`STILLS_S`], `first_minute.gif` (snapshots up
/// to `animation_seconds`), `path.png`, `laps.md` and `summary.md`, whose text is returned.
pub fn write_outputs(
    out: &Path,
    header: &DemoHeader,
    result: RunResult,
    config: &LoopConfig,
    robot: &Profile,
    animation_seconds: f64,
    wall: Instant,
) -> Result<String> {
    let v_max = sim_of(robot)?.vehicle.max_speed_mps;
    // The stills: the first snapshot at or after each of their times.
    let stills: Vec<usize> =
        STILLS_S.iter().filter_map(|&t| result.snapshots.iter().position(|s| s.time_s + 1e-9 >= t)).collect();
    let mut frames = vec![];
    for (n, s) in result.snapshots.iter().enumerate() {
        let title = format!("costmap at {:.1} m/s, {:.0} s", s.maps.cost_speed_mps, s.time_s);
        let costmap = map_figure(&s.maps, s.maps.cost(), &Ramp::cost(), &title, s.robot.as_ref());
        let title = format!("speed limit for r_max {:.2}, {:.0} s", robot.salon.maps.r_max, s.time_s);
        let speedmap = map_figure(&s.maps, s.maps.speed_mps(), &Ramp::speed(v_max), &title, s.robot.as_ref());
        let c = &s.camera_with_costmap;
        if stills.contains(&n) {
            let tag = format!("{:03.0}s", s.time_s);
            write_rgb_png(&out.join(format!("camera_{tag}.png")), s.camera.width, s.camera.height, &s.camera.rgb)?;
            write_rgb_png(&out.join(format!("camera_costmap_{tag}.png")), c.width, c.height, &c.rgb)?;
            costmap.save(&out.join(format!("costmap_{tag}.png")))?;
            speedmap.save(&out.join(format!("speedmap_{tag}.png")))?;
        }
        if s.time_s <= animation_seconds + 1e-9 && animation_seconds > 0.0 {
            let camera = enlarged(c.width, c.height, &c.rgb, 2);
            frames.push(side_by_side(&[&camera, &costmap, &speedmap], 12));
        }
    }
    if !frames.is_empty() {
        // On the side-by-side background, so that the padding does not show.
        let frames = padded_to_largest(frames, SHEET);
        write_gif(&out.join("first_minute.gif"), &frames, ANIMATION_FRAME_S)?;
    }
    let (world, _, _) = salon_pipeline::scenario::scenario(header.world, robot, header.seed)?;
    crate::bench_nav::path_picture(&world, &result, v_max)?.save(&out.join("path.png"))?;
    let row = crate::bench_nav::Row { method: Method::Salon, r_max: None };
    let runs = [(row, result)];
    let table = crate::bench_nav::table(&runs, &[row], header.laps, None);
    let result = &runs[0].1;
    salon_io::atomic::write(out.join("laps.md"), &table).context("cannot write laps.md")?;
    let mut text = String::new();
    let _ = writeln!(text, "# salon demo --world {} --seed {} --laps {}\n", header.world, header.seed, header.laps);
    let _ = writeln!(
        text,
        "{} laps in {:.0} s of driving ({:.0} s wall), {} experience rows learned, {} safety-driver interventions.\n",
        result.laps.len(),
        result.sim_s,
        wall.elapsed().as_secs_f64(),
        result.buffer_rows,
        result.interventions.len()
    );
    if result.vision.frames > 0 {
        let v = result.vision;
        let _ = writeln!(
            text,
            "Vision: {} camera frames described ({:.1} per second of driving), {:.0} ms of wall time each on this \
             machine (backbone, projection and fusion: {:.1} frames/s at most in real time); `vision_latency_s` {} s.\n",
            v.frames,
            v.frames as f64 / result.sim_s.max(1e-9),
            1e3 * v.wall_s / v.frames as f64,
            v.frames as f64 / v.wall_s.max(1e-9),
            config.vision_latency_s
        );
    }
    if !result.finished {
        let why = if result.sim_s >= config.max_total_s {
            format!("--max-seconds {}", config.max_total_s)
        } else {
            format!("a lap took longer than {:.0} s", config.max_lap_s)
        };
        let _ = writeln!(text, "**The run stopped before its last lap: {why}.**\n");
    }
    text.push_str(&table);
    let _ = writeln!(text, "\n## Pictures\n");
    for s in &result.snapshots {
        let tag = format!("{:03.0}s", s.time_s);
        let _ = writeln!(text, "- at {:.0} s: `camera_{tag}.png`, `costmap_{tag}.png`, `speedmap_{tag}.png`", s.time_s);
    }
    let _ = writeln!(
        text,
        "- at the end: `cost_at_*mps.png` (costmap at rising speeds), `speed_at_rmax_*.png` (speedmap at rising R_max)"
    );
    let _ = writeln!(
        text,
        "- `path.png`: the path, blue (slow) to red (fast); white rings: interventions; yellow: take-overs when stuck"
    );
    salon_io::atomic::write(out.join("summary.md"), &text).context("cannot write summary.md")?;
    Ok(text)
}
