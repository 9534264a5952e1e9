//! The `offline` method: SALON's GPs trained beforehand on other worlds, then frozen
//! (the stand-in for Velociraptor and HDIF, which learn offline).

use super::salon::Learned;
use super::{MapMethod, MethodContext, Needs};
use crate::config::LoopConfig;
use anyhow::{Context, Result};
use salon_core::buffer::ExperienceBuffer;
use salon_core::Salon;
use salon_pipeline::describe::Describer;
use salon_pipeline::profile::Profile;
use salon_pipeline::robots::engine_config;
use salon_pipeline::sim_source::{open_loop_drive, OpenLoopDrive};

/// An experience buffer gathered beforehand on other worlds, for the `offline` method.
pub struct OfflineModel {
    pub buffer: ExperienceBuffer,
    /// Seconds of driving it was gathered from.
    pub driving_s: f64,
}

/// Drives `worlds` other worlds (the training worlds of `config.training`: seeds 2000, 2001, …,
/// at a speed sweeping from 30 % to 80 % of the top speed and back) open loop, learning as
/// SALON does; returns the buffer at the end.
pub fn train_offline(
    config: &LoopConfig,
    robot: &Profile,
    describer: &Describer,
    worlds: usize,
    seconds_each: f64,
) -> Result<OfflineModel> {
    let mut salon = Salon::new(engine_config(robot, describer.residual_max), describer.k())?;
    // The same clicks SALON gets, made once before the first training world.
    let clicks = config.clicks(robot, describer)?;
    let mut bar = salon_io::progress::Progress::new("offline training", worlds as f64 * seconds_each, "s driven");
    for w in 0..worlds {
        let speed_fraction = |t: f64| config.training.speed_fraction(w, worlds, t);
        let drive = OpenLoopDrive {
            world: &config.world,
            robot,
            seed: config.training.first_seed + w as u64,
            duration_s: seconds_each,
            speed_fraction: &speed_fraction,
            vision_every_scans: config.vision_every_scans,
            update_every_scans: 5,
            clicks: if w == 0 { &clicks } else { &[] },
        };
        let before_s = w as f64 * seconds_each;
        open_loop_drive(&drive, describer, &mut salon, &mut |t, _, _| {
            bar.update(before_s + t, &format!("world {} of {worlds}", w + 1));
            Ok(())
        })?;
        // Every world's clock starts at zero: a new engine per world, carrying the buffer over.
        let buffer = salon.buffer().clone();
        salon = Salon::new(salon.config().clone(), describer.k())?;
        salon.replace_buffer(buffer)?;
    }
    bar.finish(worlds as f64 * seconds_each, &format!("{} rows", salon.buffer().data_count()));
    Ok(OfflineModel { buffer: salon.buffer().clone(), driving_s: worlds as f64 * seconds_each })
}

impl OfflineModel {
    pub(crate) fn encode(&self, e: &mut crate::training_cache::Encoder) {
        e.blob(&self.buffer.to_bytes());
        e.f64(self.driving_s);
    }

    /// What [`OfflineModel::encode`] wrote, under the robot's buffer settings (part of the key).
    pub(crate) fn decode(
        d: &mut crate::training_cache::Decoder,
        config: &salon_core::buffer::BufferConfig,
    ) -> Result<OfflineModel> {
        let buffer = ExperienceBuffer::from_bytes(d.bytes()?, config.clone()).context("the cached buffer")?;
        Ok(OfflineModel { buffer, driving_s: d.f64()? })
    }
}

/// Needs the backbone, and its buffer trained on other worlds.
pub const NEEDS: Needs = Needs { describer: true, offline_training: true, rival_training: false };

/// SALON's engine on the robot's configuration, frozen on the trained buffer.
pub fn build<'a>(c: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
    let (engine_config, describer) = c.engine_config()?;
    Ok(Box::new(offline(engine_config, describer, c.trained.offline.as_ref(), c.config)?))
}

/// The frozen engine on the trained buffer: it maps, but learns nothing more.
pub fn offline<'d>(
    mut engine_config: salon_core::SalonConfig,
    describer: &'d Describer,
    model: Option<&OfflineModel>,
    config: &LoopConfig,
) -> Result<Learned<'d>> {
    engine_config.engine.learn = false;
    let model = model.context("the offline method needs its trained buffer")?;
    let mut engine = Salon::new(engine_config, describer.k())?;
    engine.replace_buffer(model.buffer.clone())?;
    let vision = super::VisionSchedule::new(config.vision_every_scans, config.vision_latency_s)?;
    Ok(Learned::new(engine, describer, vision, config.lethal_cost))
}
