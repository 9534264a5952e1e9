//! The methods the closed loop compares, one file each. All drive with the same MPPI, the
//! same judge and the same sensors; they differ only in the map they give the planner.
//!
//! * [`salon`]: starts with an empty buffer and one click on a tree, and learns online;
//! * [`geometry`]: slope, step height and planarity of the lidar height map, its thresholds,
//!   weights and speed scale searched on other worlds ([`crate::rivals`]);
//! * [`semantic`]: a segmenter trained on other worlds' class-id frames labels what the camera
//!   sees, and each class costs the roughness measured on it there (the stand-in for GANav);
//! * [`offline`]: SALON's GPs trained beforehand on other worlds, then frozen (the stand-in
//!   for Velociraptor and HDIF);
//! * [`oracle`]: the true roughness at every speed, everywhere (an upper bound).
//!
//! A new method is a new file here with its [`Needs`] (`NEEDS`) and its constructor (`build`,
//! from a [`MethodContext`]), and one line in the `register_methods!` call below: `bench nav
//! --methods`, the loop and the tables know it from there.

use crate::config::LoopConfig;
use crate::rivals::Rivals;
use crate::truth::SimTruth;
use anyhow::{bail, Context, Result};
use offline::OfflineModel;
use salon_core::{ImuSample, Maps, Odometry, Salon};
use salon_nav::mppi::{CostWeights, SpeedLimitAt};
use salon_nav::nav_map::NavMap;
use salon_pipeline::describe::Describer;
use salon_pipeline::profile::Profile;
use salon_sim::sim::Simulator;

/// Declares the methods: for each, its variant of [`Method`] and its module, whose name is the
/// method's name on the command line and in the tables.
macro_rules! register_methods {
    ($($variant:ident => $module:ident),* $(,)?) => {
        $(pub mod $module;)*

        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum Method {
            $($variant),*
        }

        impl Method {
            /// Every method, in the tables' order.
            pub const ALL: &'static [Method] = &[$(Method::$variant),*];

            pub fn name(self) -> &'static str {
                match self {
                    $(Method::$variant => stringify!($module)),*
                }
            }

            /// What the method needs prepared before it drives.
            pub fn needs(self) -> Needs {
                match self {
                    $(Method::$variant => $module::NEEDS),*
                }
            }

            /// The method, ready to drive the run that `context` describes.
            pub fn build<'a>(self, context: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
                match self {
                    $(Method::$variant => $module::build(context)),*
                }
            }
        }
    };
}

// One line a method.
register_methods! {
    Geometry => geometry,
    Semantic => semantic,
    Offline => offline,
    Salon => salon,
    Oracle => oracle,
}

impl Method {
    /// `all` or a comma-separated list of method names.
    pub fn parse_list(text: &str) -> Result<Vec<Method>> {
        if text == "all" {
            return Ok(Method::ALL.to_vec());
        }
        let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        text.split(',')
            .map(|name| {
                Method::ALL
                    .iter()
                    .copied()
                    .find(|m| m.name() == name.trim())
                    .with_context(|| format!("unknown method `{name}` (known: {}, all)", known.join(", ")))
            })
            .collect()
    }
}

/// What a method needs prepared before it drives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Needs {
    /// The backbone, codebook and projection (the methods that see).
    pub describer: bool,
    /// `offline`'s buffer, trained on other worlds.
    pub offline_training: bool,
    /// The rivals' training on other worlds (segmenter, roughness lines, geometry search).
    pub rival_training: bool,
}

/// What the methods trained beforehand bring to the loop (a bench trains them once, for every
/// seed): `offline`'s buffer, and the segmenter, roughness lines and geometry samples of
/// `semantic` and `geometry`.
#[derive(Default)]
pub struct Trained {
    pub offline: Option<OfflineModel>,
    pub rivals: Option<Rivals>,
}

/// Checks a method list against what the caller prepared.
pub fn check_inputs(methods: &[Method], describer: Option<&Describer>, trained: &Trained) -> Result<()> {
    for m in methods {
        let needs = m.needs();
        if needs.describer && describer.is_none() {
            bail!("method {} needs the describer", m.name())
        }
        if needs.offline_training && trained.offline.is_none() {
            bail!("method {} needs its trained buffer", m.name())
        }
        if needs.rival_training && trained.rivals.is_none() {
            bail!("method {} needs its training on other worlds", m.name())
        }
    }
    Ok(())
}

/// Everything a method is built from: the run's settings, the robot, the scene and what was
/// trained.
pub struct MethodContext<'a, 's> {
    pub config: &'a LoopConfig,
    pub robot: &'a Profile,
    pub describer: Option<&'a Describer>,
    pub trained: &'a Trained,
    /// The simulator as the run starts (borrowed only while the method is built).
    pub sim: &'s Simulator,
    pub truth: &'a SimTruth,
    /// Where the vehicle starts, in the world.
    pub start: [f64; 2],
    /// The robot's engine grid, which every method maps on: resolution (m), cells per side.
    pub grid: (f64, usize),
    /// The vehicle's top speed (m/s).
    pub top_speed_mps: f64,
}

impl<'a> MethodContext<'a, '_> {
    /// The describer, for a method that sees.
    pub fn describer(&self) -> Result<&'a Describer> {
        self.describer.context("the learned methods need the describer")
    }
    /// The rivals' training.
    pub fn rivals(&self, method: &str) -> Result<&'a Rivals> {
        self.trained.rivals.as_ref().with_context(|| format!("{method} needs its training (rivals::train_rivals)"))
    }
    /// The robot's engine configuration, for the learned methods.
    pub fn engine_config(&self) -> Result<(salon_core::SalonConfig, &'a Describer)> {
        let describer = self.describer()?;
        Ok((salon_pipeline::robots::engine_config(self.robot, describer.residual_max), describer))
    }
}

/// A planner that is not the robot's: the vehicle's true model, fed its true state, with its own
/// objective (the oracle's).
#[derive(Debug, Clone, PartialEq)]
pub struct TruePlanner {
    pub weights: CostWeights,
    pub speed_limit_at: SpeedLimitAt,
}

/// When a method's vision takes a camera frame, and when what it made of the frame reaches its
/// map: a frame is taken on every `every_scans`-th range scan while vision is free, and its
/// result is held for `latency` of the loop's time (the backbone's time on the robot's
/// computer), during which vision takes no other frame. The loop itself never waits: the
/// compute happens when the frame is taken, but nothing of it is used before its time.
pub struct VisionSchedule<T> {
    every_scans: usize,
    latency_ns: i64,
    scans: usize,
    held: Option<(i64, T)>,
}

impl<T> VisionSchedule<T> {
    pub fn new(every_scans: usize, latency_s: f64) -> Result<VisionSchedule<T>> {
        anyhow::ensure!(
            latency_s >= 0.0 && latency_s.is_finite(),
            "vision_latency_s must be a non-negative number, not {latency_s}"
        );
        Ok(VisionSchedule {
            every_scans: every_scans.max(1),
            latency_ns: (latency_s * 1e9).round() as i64,
            scans: 0,
            held: None,
        })
    }

    /// Counts a range scan; whether vision takes this scan's frame.
    pub fn takes_frame(&mut self) -> bool {
        self.scans += 1;
        self.held.is_none() && self.scans.is_multiple_of(self.every_scans)
    }

    /// The result of the frame taken at `stamp_ns`: at once with no latency, else held.
    pub fn hold(&mut self, stamp_ns: i64, result: T) -> Option<T> {
        if self.latency_ns == 0 {
            return Some(result);
        }
        self.held = Some((stamp_ns + self.latency_ns, result));
        None
    }

    /// The held result, once its time has come by `now_ns`.
    pub fn ready(&mut self, now_ns: i64) -> Option<T> {
        match &self.held {
            Some((due, _)) if *due <= now_ns => self.held.take().map(|(_, r)| r),
            _ => None,
        }
    }
}

/// What a method does in the loop: hear the sensors, and make the planner's map.
pub trait MapMethod {
    /// An IMU sample (the learned methods feed the engine, or its velocity tracking).
    fn on_imu(&mut self, _sim: &Simulator, _imu: ImuSample) -> Result<()> {
        Ok(())
    }
    fn on_odometry(&mut self, _odometry: Odometry) -> Result<()> {
        Ok(())
    }
    /// A range scan is due.
    fn on_scan(&mut self, sim: &Simulator, stamp_ns: i64) -> Result<()>;
    /// The planner's map now at the two cost speeds; the learned methods also give the engine's maps.
    fn build_map(&mut self, sim: &Simulator, now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)>;
    /// The engine of a learned method.
    fn engine(&self) -> Option<&Salon> {
        None
    }
    /// The frames a seeing method took and what they cost (none for the blind methods).
    fn vision_stats(&self) -> VisionStats {
        VisionStats::default()
    }
    /// The planner this method drives with when not the robot's (the oracle's).
    fn true_planner(&self) -> Option<TruePlanner> {
        None
    }
}

/// Camera frames taken, and their wall time on this machine (not part of any map).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VisionStats {
    pub frames: usize,
    pub wall_s: f64,
}

impl VisionStats {
    /// Times `work` as one frame's.
    pub fn time<T>(&mut self, work: impl FnOnce() -> T) -> T {
        let start = std::time::Instant::now();
        let out = work();
        self.frames += 1;
        self.wall_s += start.elapsed().as_secs_f64();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::VisionSchedule;

    /// Scans every 100 ms; returns, per scan, (taken, delivered frame stamp) in ms.
    fn run(every_scans: usize, latency_s: f64, scans: usize) -> Vec<(bool, Option<i64>)> {
        let mut schedule = VisionSchedule::new(every_scans, latency_s).unwrap();
        (1..=scans as i64)
            .map(|i| {
                let now = i * 100_000_000;
                let delivered = schedule.ready(now);
                let taken = schedule.takes_frame();
                let at_once = if taken { schedule.hold(now, now) } else { None };
                (taken, delivered.or(at_once).map(|stamp| stamp / 1_000_000))
            })
            .collect()
    }

    #[test]
    fn without_latency_every_nth_frame_is_used_at_once() {
        let got = run(2, 0.0, 6);
        let want: Vec<(bool, Option<i64>)> =
            vec![(false, None), (true, Some(200)), (false, None), (true, Some(400)), (false, None), (true, Some(600))];
        assert_eq!(got, want);
    }

    #[test]
    fn with_latency_frames_wait_and_vision_takes_none_while_busy() {
        // 250 ms per frame, a frame on every scan when free: the frame of 100 ms is ready at
        // 350 ms, so it is delivered on the scan of 400 ms, which also takes the next frame.
        let got = run(1, 0.25, 9);
        let taken: Vec<bool> = got.iter().map(|g| g.0).collect();
        assert_eq!(taken, [true, false, false, true, false, false, true, false, false]);
        let delivered: Vec<Option<i64>> = got.iter().map(|g| g.1).collect();
        assert_eq!(delivered, [None, None, None, Some(100), None, None, Some(400), None, None]);
        assert!(VisionSchedule::<()>::new(1, -0.1).is_err());
        assert!(VisionSchedule::<()>::new(1, f64::NAN).is_err());
    }
}
