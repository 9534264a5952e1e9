//! The frames `salon label --serve` serves, with the engine that made them: the simulator's,
//! driven by SALON from an empty buffer, or a recording's, replayed with its profile.

use crate::closed_loop::{self, LoopConfig, Observer};
use anyhow::{bail, Context, Result};
use salon_core::{Maps, Salon};
use salon_pipeline::describe::Describer;
use salon_pipeline::labeler::Frame;
use salon_pipeline::profile::Profile;
use salon_pipeline::replay::{replay_keeping, KeepFrames};
use salon_pipeline::sim_source::{click_pixel, prior_describer};
use salon_vision::spec::BackboneSpec;
use std::collections::BTreeMap;
use std::path::Path;

/// SALON drives `world` with `robot` for `seconds` from an empty buffer, with no label (the
/// person labels in the browser); a frame every `keep.every_s` s, at most `keep.max_frames`,
/// each with where the simulator's truth shows each class.
pub fn simulated(
    world: &str,
    mut robot: Profile,
    seed: u64,
    seconds: f64,
    keep: KeepFrames,
    backbone: &BackboneSpec,
) -> Result<(Describer, Salon, Vec<Frame>)> {
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--seconds must be a positive number, not {seconds}");
    }
    if let Some(sim) = robot.sim.as_mut() {
        sim.click_classes.clear();
    }
    let mut config = LoopConfig::default().for_run(world, seed, 1000);
    config.max_total_s = seconds;
    tracing::info!("salon label: fitting the codebook on a prior world (seed {}) …", config.prior_seed);
    let describer = prior_describer(world, config.prior_seed, &robot, backbone)?;
    let count = ((seconds / keep.every_s).floor() as usize).clamp(1, keep.max_frames);
    let times: Vec<f64> = (0..count).map(|i| (i + 1) as f64 * keep.every_s).collect();
    let mut learned: Option<Salon> = None;
    let mut keep_engine = |engine: &Salon, _: &Maps| -> Result<()> {
        let mut copy = Salon::new(engine.config().clone(), engine.bev().descriptor_len())?;
        copy.replace_buffer(engine.buffer().clone())?;
        learned = Some(copy);
        Ok(())
    };
    let mut observer = Observer { snapshot_times_s: times, at_end: Some(&mut keep_engine), ..Default::default() };
    tracing::info!("salon label: SALON drives `{world}` for {seconds:.0} s, learning, before the frames are served …");
    let result = closed_loop::run_salon(&config, &robot, &describer, &mut observer)?;
    drop(observer);
    let engine = learned.context("the drive ended before its first map")?;
    let classes = salon_pipeline::scenario::world_config(world)?.classes;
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

/// The recording `bag` replayed with `profile` (its output in `replay_out`), the frames `keep`
/// asks for kept; the engine as the recording left it.
pub fn recording(
    bag: &Path,
    profile: &Profile,
    replay_out: &Path,
    keep: KeepFrames,
) -> Result<(Describer, Salon, Vec<Frame>)> {
    tracing::info!("salon label: replaying {} …", bag.display());
    let (report, end) = replay_keeping(bag, profile, replay_out, &mut |_, _| {}, Some(keep))?;
    tracing::info!("salon label: {} map updates, {} rows of experience", report.map_updates, report.buffer_rows);
    let describer = end.describer.context("the profile names no camera and points, so there is nothing to label")?;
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
