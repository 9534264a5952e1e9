//! One stream of readings into the engine, whatever produced it.
//!
//! Every source turns what it senses into [`Reading`]s: the simulator (`sim_source::readings`),
//! a recording (`replay`, after decoding, reordering and looking up TF), and later a live
//! robot. One [`EngineFeed`] feeds them to the engine: proprioception as it comes, camera frames
//! kept until a range scan arrives, and each scan described with the latest frame through
//! the one [`Describer`]. With a vision latency, a frame is usable only that long after its
//! time (the backbone's time on the robot), and frames that arrive meanwhile are skipped. Nothing that sources do differently lives here; nothing here is
//! done twice by them.

use crate::describe::{Described, Describer, Features};
use salon_core::camera::Pinhole;
use salon_core::config::RoughnessSource;
use salon_core::image::RgbImage;
use salon_core::transform::Rigid;
use salon_core::{ImuSample, Odometry, Salon};
use std::borrow::BorrowMut;

/// A range scan: points in their sensor's frame, and where that sensor was.
pub struct RangeScan {
    pub stamp_ns: i64,
    pub points: Vec<[f64; 3]>,
    /// The camera's frame from the points' (calibration or TF at the scan's time).
    pub camera_from_points: Rigid,
    /// The robot's base frame from the points'.
    pub base_from_points: Rigid,
    /// The world frame from the points', where the source knows it (the simulator); absent,
    /// it comes from the engine's odometry at the scan's time.
    pub world_from_points: Option<Rigid>,
}

/// What a robot senses, one time-stamped reading at a time.
pub enum Reading {
    Imu(ImuSample),
    /// Shock travel (m).
    Shock {
        stamp_ns: i64,
        travel_m: f64,
    },
    Odometry(Odometry),
    /// The commanded and the measured twist `[vx, vy, vz, wx, wy, wz]`, for the legged
    /// robots' velocity-tracking cost.
    Twists {
        stamp_ns: i64,
        commanded: [f64; 6],
        measured: [f64; 6],
    },
    /// A camera frame and the camera's intrinsics (full-resolution pixels).
    Camera {
        stamp_ns: i64,
        image: RgbImage,
        camera: Pinhole,
    },
    /// Boxed: a scan's transforms make it much larger than the other readings.
    Scan(Box<RangeScan>),
}

/// Where readings come from: the simulator ([`crate::sim_source::SimSource`]), a recording
/// ([`crate::recording::RecordingSource`]), later a live robot. Each poll takes the source one
/// event further (a sensor event of the simulator, a message of a recording) and appends that
/// event's readings, in time order; an event may give none (a message only looked at).
pub trait Source {
    /// Ok(false) once the source has ended, with nothing appended.
    fn poll(&mut self, out: &mut Vec<Reading>) -> anyhow::Result<bool>;
}

/// What became of a reading.
pub enum Fed {
    /// Given to the engine (or, a camera frame, kept for the next scan).
    Used,
    /// Not for this engine (a commanded twist when roughness comes from the IMU), or a camera
    /// frame that came while vision was still at work on an earlier one.
    Ignored,
    /// A scan, described and fused: its points and descriptors, and how many the map took.
    Described { scan: Described, fused: usize },
}

/// The engine (owned, or borrowed: `E` is `Salon` or `&mut Salon`), fed by readings.
pub struct EngineFeed<'d, E: BorrowMut<Salon> = Salon> {
    pub engine: E,
    describer: Option<&'d Describer>,
    /// A scan is described with the latest frame only if that is at most this old (s).
    max_image_age_s: Option<f64>,
    /// The latest frame vision is done with: stamp, image, intrinsics.
    camera: Option<(i64, RgbImage, Pinhole)>,
    /// The frame vision is at work on (only with a latency).
    in_work: Option<(i64, RgbImage, Pinhole)>,
    /// A frame's time to be usable (ns; 0: at once).
    vision_latency_ns: i64,
    /// The latest frame's features, computed once (at its first scan) for every scan after.
    features: Option<(i64, Features)>,
}

impl<'d, E: BorrowMut<Salon>> EngineFeed<'d, E> {
    /// Without a describer scans are refused (no codebook); `max_image_age_s` bounds how old
    /// a frame may be for a scan (None: any).
    pub fn new(engine: E, describer: Option<&'d Describer>, max_image_age_s: Option<f64>) -> EngineFeed<'d, E> {
        EngineFeed {
            engine,
            describer,
            max_image_age_s,
            camera: None,
            in_work: None,
            vision_latency_ns: 0,
            features: None,
        }
    }

    /// A frame becomes usable `latency_s` after its time (the backbone's time per frame on
    /// the robot), and vision takes no other frame meanwhile. A scan is then described with a
    /// frame at least that old, so its points are moved into the camera where it was at the
    /// frame's time (the odometry gives both poses), and the age limit grows by the latency.
    pub fn with_vision_latency(mut self, latency_s: f64) -> Result<Self, String> {
        if !(latency_s >= 0.0 && latency_s.is_finite()) {
            return Err(format!("vision latency must be a non-negative number of seconds, not {latency_s}"));
        }
        self.vision_latency_ns = (latency_s * 1e9).round() as i64;
        Ok(self)
    }

    /// The frame in work is done by `now_ns`: it becomes the latest usable frame.
    fn finish_frame(&mut self, now_ns: i64) {
        if self.in_work.as_ref().is_some_and(|(stamp, _, _)| stamp + self.vision_latency_ns <= now_ns) {
            self.camera = self.in_work.take();
        }
    }

    /// The latest camera frame: stamp and image.
    pub fn latest_image(&self) -> Option<(i64, &RgbImage)> {
        self.camera.as_ref().map(|(s, image, _)| (*s, image))
    }

    /// Feeds one reading. An error says why it was refused (the engine's own reason, or what a
    /// scan lacked); nothing of it is stored then.
    pub fn feed(&mut self, reading: Reading) -> Result<Fed, String> {
        let rejected = |e: salon_core::CoreError| format!("rejected by the engine: {e}");
        let engine = self.engine.borrow_mut();
        match reading {
            Reading::Imu(s) => engine.push_imu(s).map_err(rejected)?,
            Reading::Shock { stamp_ns, travel_m } => engine.push_shock(stamp_ns, travel_m).map_err(rejected)?,
            Reading::Odometry(o) => engine.push_odometry(o).map_err(rejected)?,
            Reading::Twists { stamp_ns, commanded, measured } => {
                if engine.config().roughness_source != RoughnessSource::VelocityTracking {
                    return Ok(Fed::Ignored);
                }
                engine.push_velocity_tracking(stamp_ns, &commanded, &measured).map_err(rejected)?;
            }
            Reading::Camera { stamp_ns, image, camera } => {
                if self.vision_latency_ns == 0 {
                    self.camera = Some((stamp_ns, image, camera));
                } else {
                    self.finish_frame(stamp_ns);
                    if self.in_work.is_some() {
                        return Ok(Fed::Ignored);
                    }
                    self.in_work = Some((stamp_ns, image, camera));
                }
            }
            Reading::Scan(scan) => {
                self.finish_frame(scan.stamp_ns);
                return self.scan(scan);
            }
        }
        Ok(Fed::Used)
    }

    fn scan(&mut self, scan: Box<RangeScan>) -> Result<Fed, String> {
        let Some(describer) = self.describer else { return Err("no codebook (no camera images to fit one on)".into()) };
        let Some((image_stamp, image, camera)) = &self.camera else { return Err("no camera image yet".into()) };
        if let Some(max) = self.max_image_age_s {
            let latency = self.vision_latency_ns as f64 * 1e-9;
            if (scan.stamp_ns - image_stamp).abs() as f64 * 1e-9 > max + latency {
                return Err(match latency > 0.0 {
                    true => format!("no camera image within {max} s (+ {latency} s of vision latency)"),
                    false => format!("no camera image within {max} s"),
                });
            }
        }
        let world_from_points = match scan.world_from_points {
            Some(w) => w,
            None => {
                let pose = self.engine.borrow().pose_at(scan.stamp_ns).ok_or("no odometry at the cloud's time")?;
                Rigid::from_quaternion(&pose.orientation, pose.position_m).compose(&scan.base_from_points)
            }
        };
        let image_stamp = *image_stamp;
        // With a latency the frame is older than the scan by at least that much: the points go
        // into the camera where it was at the frame's time (at once, the calibration's own).
        let camera_from_points = if self.vision_latency_ns > 0 {
            let pose = self.engine.borrow().pose_at(image_stamp).ok_or("no odometry at the camera frame's time")?;
            let world_from_base_then = Rigid::from_quaternion(&pose.orientation, pose.position_m);
            let camera_from_base = scan.camera_from_points.compose(&scan.base_from_points.inverse());
            camera_from_base.compose(&world_from_base_then.inverse()).compose(&world_from_points)
        } else {
            scan.camera_from_points
        };
        let features = match self.features.take() {
            Some((s, f)) if s == image_stamp => f,
            _ => describer.features(image, camera).map_err(|e| e.to_string())?,
        };
        let described = describer
            .describe(&features, &scan.points, &camera_from_points, &world_from_points)
            .map_err(|e| e.to_string());
        self.features = Some((image_stamp, features));
        let described = described?;
        let fused = self
            .engine
            .borrow_mut()
            .push_points(scan.stamp_ns, &described.points_world, &described.descriptors)
            .map_err(|e| format!("rejected: {e}"))?;
        Ok(Fed::Described { scan: described, fused })
    }
}
