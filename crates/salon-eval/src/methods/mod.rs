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
//! A new method is a new file here, a [`Method`] variant and its arm in
//! [`crate::closed_loop::run`]'s constructor.

pub mod geometry;
pub mod offline;
pub mod oracle;
pub mod salon;
pub mod semantic;

use anyhow::{Context, Result};
use salon_core::{ImuSample, Maps, Odometry, Salon};
use salon_nav::nav_map::NavMap;
use salon_sim::sim::Simulator;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Salon,
    Geometry,
    Semantic,
    Offline,
    Oracle,
}

impl Method {
    pub const ALL: [Method; 5] = [Method::Geometry, Method::Semantic, Method::Offline, Method::Salon, Method::Oracle];

    pub fn name(self) -> &'static str {
        match self {
            Method::Salon => "salon",
            Method::Geometry => "geometry",
            Method::Semantic => "semantic",
            Method::Offline => "offline",
            Method::Oracle => "oracle",
        }
    }

    /// `all` or a comma-separated list of method names.
    pub fn parse_list(text: &str) -> Result<Vec<Method>> {
        if text == "all" {
            return Ok(Method::ALL.to_vec());
        }
        text.split(',')
            .map(|name| {
                Method::ALL.into_iter().find(|m| m.name() == name.trim()).with_context(|| {
                    format!("unknown method `{name}` (known: salon, geometry, semantic, offline, oracle, all)")
                })
            })
            .collect()
    }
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

/// The grid every method maps on: the robot's engine map (resolution, cells per side).
pub(crate) fn grid(map: &salon_core::bev::MapConfig) -> Result<(f64, usize)> {
    Ok((map.resolution_m, map.cells_per_side().context("the map's size")?))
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
