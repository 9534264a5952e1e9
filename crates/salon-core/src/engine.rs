//! The `Salon` engine: feed it time-stamped descriptors-on-points, IMU, shock
//! and odometry; `update()` returns the costmap, speedmap, OOD mask and known
//! mask.
//!
//! Each roughness window `[start, end]` is paired with the BEV cells under the
//! tyres at several poses *during* that window (interpolated from a bounded
//! odometry history), and the mean descriptor of those cells, the mean speed
//! and the roughness become one experience sample.

use crate::bev::BevMap;
use crate::buffer::{Admission, ExperienceBuffer};
use crate::config::{RoughnessSource, SalonConfig};
use crate::error::{check_finite, CoreError, Result};
use crate::maps::{predict_maps_at, Maps, TraversabilityModel};
use crate::pose::{Odometry, PoseHistory};
use crate::risk::AlphaAdapter;
use crate::roughness::legged::VelocityTrackingCost;
use crate::roughness::{RoughnessModel, RoughnessSample, Sample, SampleHistory, Signal, WindowSkip};

/// One IMU reading: specific force (m/s²) and angular rate (rad/s) in the IMU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub stamp_ns: i64,
    pub accel_mps2: [f64; 3],
    pub gyro_rps: [f64; 3],
}

/// A one-shot label: a descriptor (from a click) and the cost to associate with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    pub name: String,
    pub descriptor: Vec<f32>,
    pub cost: f64,
}

/// What happened to the experience during one `update()`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Roughness windows paired with cells and offered to the buffer.
    pub windows_offered: usize,
    /// Of those, how many the buffer admitted.
    pub windows_admitted: usize,
    /// Windows skipped for a gap in the IMU or shock stream.
    pub windows_with_gaps: usize,
    /// Windows with no odometry covering them.
    pub windows_without_pose: usize,
    /// Windows whose tyre cells were all unknown in the map.
    pub windows_over_unknown_cells: usize,
    /// Whether the GPs were refitted.
    pub refitted: bool,
}

#[derive(Debug, Clone)]
pub struct MapUpdate {
    pub maps: Maps,
    pub stats: UpdateStats,
    /// Data rows and label rows in the buffer after this update.
    pub buffer_rows: usize,
    pub label_rows: usize,
    /// The roughness values computed during this update.
    pub roughness: Vec<RoughnessSample>,
    /// The experience offered to the buffer during this update, admitted or not.
    pub offered: Vec<OfferedExperience>,
}

/// One roughness window offered to the experience buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferedExperience {
    /// The window's first and last stamps.
    pub start_ns: i64,
    pub end_ns: i64,
    /// The mean descriptor under the tyres across the window.
    pub descriptor: Vec<f32>,
    /// The mean speed across the window.
    pub speed_mps: f64,
    pub roughness: f64,
    /// Whether the buffer took it (added or replacing a row).
    pub admitted: bool,
}

/// What [`Salon::describe_descriptors`] makes of descriptors that are not map cells.
#[derive(Debug, Clone, PartialEq)]
pub struct DescriptorCosts {
    /// The cost of each, as a known cell would have it; `None` while there is no model.
    pub cost: Option<Vec<f32>>,
    /// Whether each is out of distribution (lethal on the map).
    pub ood: Vec<bool>,
}

pub struct Salon {
    config: SalonConfig,
    bev: BevMap,
    buffer: ExperienceBuffer,
    roughness: Option<RoughnessModel>,
    samples: SampleHistory,
    external: Vec<RoughnessSample>,
    tracking: Option<VelocityTrackingCost>,
    last_tracking_emit_ns: Option<i64>,
    poses: PoseHistory,
    model: Option<TraversabilityModel>,
    alpha: AlphaAdapter,
    updates: u64,
    next_window_end_ns: Option<i64>,
    /// Set when a buffer change happened since the last refit.
    buffer_changed: bool,
}

impl Salon {
    /// A fresh engine for descriptors of length `k`.
    pub fn new(config: SalonConfig, k: usize) -> Result<Salon> {
        config.validate()?;
        let bev = BevMap::new(&config.map, &config.fusion, k, [0.0, 0.0])?;
        let buffer = ExperienceBuffer::new(config.buffer.clone(), k)?;
        let roughness = match config.roughness_source {
            RoughnessSource::Imu => Some(RoughnessModel::new(config.roughness.clone())?),
            RoughnessSource::External | RoughnessSource::VelocityTracking => None,
        };
        let tracking = match config.roughness_source {
            RoughnessSource::VelocityTracking => Some(VelocityTrackingCost::new(config.velocity_tracking.clone())?),
            _ => None,
        };
        Ok(Salon {
            samples: SampleHistory::new(&config.roughness),
            poses: PoseHistory::new(config.engine.pose_history_s, config.engine.max_pose_gap_s)?,
            alpha: AlphaAdapter::new(config.alpha.clone())?,
            bev,
            buffer,
            roughness,
            external: vec![],
            tracking,
            last_tracking_emit_ns: None,
            model: None,
            updates: 0,
            next_window_end_ns: None,
            buffer_changed: false,
            config,
        })
    }

    pub fn config(&self) -> &SalonConfig {
        &self.config
    }
    pub fn buffer(&self) -> &ExperienceBuffer {
        &self.buffer
    }
    pub fn bev(&self) -> &BevMap {
        &self.bev
    }
    pub fn alpha_s(&self) -> f64 {
        self.alpha.alpha
    }
    pub fn model(&self) -> Option<&TraversabilityModel> {
        self.model.as_ref()
    }
    pub fn latest_pose(&self) -> Option<&Odometry> {
        self.poses.latest()
    }
    /// The pose at `stamp_ns`, interpolated in the odometry history (None outside it or across a gap).
    pub fn pose_at(&self, stamp_ns: i64) -> Option<Odometry> {
        self.poses.at(stamp_ns)
    }

    /// Replaces the experience buffer (for example one loaded from disk). Its
    /// descriptor length must match the engine's.
    pub fn replace_buffer(&mut self, buffer: ExperienceBuffer) -> Result<()> {
        if buffer.descriptor_len() != self.bev.descriptor_len() {
            return Err(CoreError::Dimension {
                what: "loaded buffer descriptor".into(),
                expected: self.bev.descriptor_len(),
                got: buffer.descriptor_len(),
            });
        }
        self.buffer = buffer;
        self.buffer_changed = true;
        self.model = None;
        Ok(())
    }

    /// Forgets every time series (IMU, shock, velocity tracking, poses and the roughness
    /// windows' position), keeping what was learned (the map, the buffer, the model): for a
    /// clock that jumped, whose old stamps no longer compare with the new.
    pub fn restart_clock(&mut self) -> Result<()> {
        self.samples = SampleHistory::new(&self.config.roughness);
        self.poses = PoseHistory::new(self.config.engine.pose_history_s, self.config.engine.max_pose_gap_s)?;
        self.external.clear();
        self.last_tracking_emit_ns = None;
        self.next_window_end_ns = None;
        Ok(())
    }

    pub fn push_odometry(&mut self, odom: Odometry) -> Result<()> {
        self.poses.push(odom)?;
        self.alpha.observe_speed(odom.speed_mps());
        Ok(())
    }

    pub fn push_imu(&mut self, imu: ImuSample) -> Result<()> {
        check_finite("IMU sample", imu.accel_mps2.iter().chain(&imu.gyro_rps).copied())?;
        if let Some(last) = self.samples.latest_stamp_ns(Signal::Az) {
            if imu.stamp_ns < last {
                return Err(CoreError::TimeBackwards { what: "IMU".into(), previous_ns: last, stamp_ns: imu.stamp_ns });
            }
        }
        let values = [
            (Signal::Ax, imu.accel_mps2[0]),
            (Signal::Ay, imu.accel_mps2[1]),
            (Signal::Az, imu.accel_mps2[2]),
            (Signal::Wx, imu.gyro_rps[0]),
            (Signal::Wy, imu.gyro_rps[1]),
            (Signal::Wz, imu.gyro_rps[2]),
        ];
        for (s, v) in values {
            self.samples.push(s, Sample { stamp_ns: imu.stamp_ns, value: v })?;
        }
        Ok(())
    }

    pub fn push_shock(&mut self, stamp_ns: i64, travel: f64) -> Result<()> {
        self.samples.push(Signal::Shock, Sample { stamp_ns, value: travel })
    }

    /// An externally computed roughness for the window `[start_ns, end_ns]`
    /// (used when `roughness_source = "external"`).
    pub fn push_roughness(&mut self, sample: RoughnessSample) -> Result<()> {
        check_finite("external roughness", [sample.roughness])?;
        if sample.end_ns < sample.start_ns {
            return Err(CoreError::TimeBackwards {
                what: "roughness window".into(),
                previous_ns: sample.start_ns,
                stamp_ns: sample.end_ns,
            });
        }
        self.external.push(sample);
        Ok(())
    }

    /// One commanded and one measured twist `[vx, vy, vz, wx, wy, wz]` (used when
    /// `roughness_source = "velocity_tracking"`). Updates the filtered tracking
    /// error on every call and emits a roughness value every `roughness.hop_s`.
    pub fn push_velocity_tracking(&mut self, stamp_ns: i64, commanded: &[f64; 6], measured: &[f64; 6]) -> Result<()> {
        let Some(tracking) = &mut self.tracking else {
            return Err(CoreError::config(
                "roughness_source",
                "push_velocity_tracking needs roughness_source = \"velocity_tracking\"",
            ));
        };
        if let Some(last) = self.last_tracking_emit_ns {
            if stamp_ns < last {
                return Err(CoreError::TimeBackwards { what: "velocity tracking".into(), previous_ns: last, stamp_ns });
            }
        }
        let cost = tracking.update(commanded, measured)?;
        let hop_ns = (self.config.roughness.hop_s * 1e9).round() as i64;
        if self.last_tracking_emit_ns.is_none_or(|last| stamp_ns - last >= hop_ns) {
            let window_ns = (self.config.roughness.window_s * 1e9).round() as i64;
            self.external.push(RoughnessSample { start_ns: stamp_ns - window_ns, end_ns: stamp_ns, roughness: cost });
            self.last_tracking_emit_ns = Some(stamp_ns);
        }
        Ok(())
    }

    /// Fuses one scan of points in the world frame with their descriptors (`n × k`).
    /// The map first re-centres on the latest pose.
    pub fn push_points(&mut self, stamp_ns: i64, points_in_world: &[[f64; 3]], descriptors: &[f32]) -> Result<usize> {
        let base_z = match self.poses.latest() {
            Some(p) => {
                self.bev.move_to([p.position_m[0], p.position_m[1]])?;
                p.position_m[2]
            }
            None => 0.0,
        };
        self.bev.fuse(stamp_ns as f64 * 1e-9, points_in_world, descriptors, base_z)
    }

    /// Adds a one-shot label as protected buffer rows, replicated across speeds.
    pub fn add_label(&mut self, label: &Label) -> Result<()> {
        let k = self.bev.descriptor_len();
        if label.descriptor.len() != k {
            return Err(CoreError::Dimension {
                what: format!("label `{}` descriptor", label.name),
                expected: k,
                got: label.descriptor.len(),
            });
        }
        check_finite(
            &format!("label `{}`", label.name),
            label.descriptor.iter().map(|&x| x as f64).chain([label.cost]),
        )?;
        for i in 0..self.config.labels.copies {
            self.buffer.add_label(&label.descriptor, i as f64 * self.config.labels.speed_spacing_mps, label.cost)?;
        }
        self.buffer_changed = true;
        Ok(())
    }

    /// Roughness windows that have completed up to `now_ns`.
    fn completed_windows(&mut self, now_ns: i64, stats: &mut UpdateStats) -> Result<Vec<RoughnessSample>> {
        let Some(model) = &self.roughness else {
            let (ready, pending): (Vec<_>, Vec<_>) = self.external.drain(..).partition(|s| s.end_ns <= now_ns);
            self.external = pending;
            return Ok(ready);
        };
        let config = model.config();
        let signals = config.signals();
        let available = signals.iter().map(|&s| self.samples.latest_stamp_ns(s)).collect::<Option<Vec<_>>>();
        let Some(available) = available else { return Ok(vec![]) };
        let latest = available.into_iter().min().unwrap_or(i64::MIN).min(now_ns);
        let hop_ns = ((config.hop_s * 1e9).round() as i64).max(1);
        let window_ns = (config.window_s * 1e9).round() as i64;
        let mut end = match self.next_window_end_ns {
            Some(e) => e,
            None => crate::roughness::align_up(latest, hop_ns),
        };
        let mut out = vec![];
        while end <= latest {
            match self.samples.window(config, end) {
                Ok(w) => out.push(RoughnessSample {
                    start_ns: end - window_ns,
                    end_ns: end,
                    roughness: model.roughness(&w)?,
                }),
                Err(WindowSkip::Gap { .. }) => stats.windows_with_gaps += 1,
                Err(WindowSkip::Filling) => {}
            }
            end += hop_ns;
        }
        self.next_window_end_ns = Some(end);
        Ok(out)
    }

    /// Mean descriptor and mean speed under the tyres across a window, if any tyre cell is known.
    fn experience_during(&self, start_ns: i64, end_ns: i64) -> std::result::Result<(Vec<f32>, f64), bool> {
        let n = self.config.engine.tyre_samples_per_window;
        let k = self.bev.descriptor_len();
        let mut sum = vec![0.0f64; k];
        let mut cells = 0usize;
        let mut speed = 0.0;
        let mut poses = 0usize;
        for i in 0..n {
            let t = start_ns + ((end_ns - start_ns) as f64 * (i as f64 + 0.5) / n as f64) as i64;
            let Some(pose) = self.poses.at(t) else { continue };
            poses += 1;
            speed += pose.speed_mps();
            for &tyre in &self.config.robot.tyre_points_m {
                let p = pose.transform(tyre);
                let Some(cell) = self.bev.grid().cell_of([p[0], p[1]]) else { continue };
                if let Some(d) = self.bev.descriptor_at(cell) {
                    sum.iter_mut().zip(&d).for_each(|(s, &v)| *s += v as f64);
                    cells += 1;
                }
            }
        }
        if poses == 0 {
            return Err(false);
        }
        if cells == 0 {
            return Err(true);
        }
        Ok((sum.iter().map(|s| (s / cells as f64) as f32).collect(), speed / poses as f64))
    }

    /// Learns from the experience gathered up to `now_ns` and predicts the maps, the costmap at
    /// the robot's current speed.
    pub fn update(&mut self, now_ns: i64) -> Result<MapUpdate> {
        self.update_at(now_ns, None)
    }

    /// As [`Salon::update`], with the costmap at `cost_speed_mps` instead of the current speed.
    pub fn update_at(&mut self, now_ns: i64, cost_speed_mps: Option<f64>) -> Result<MapUpdate> {
        self.update_at_speeds(now_ns, cost_speed_mps.as_slice())
    }

    /// As [`Salon::update`], with the costmap at `cost_speeds_mps[0]` (the current speed when
    /// empty) and costmaps at the further speeds in `maps.costs_at`: the planner's two cost
    /// speeds from one evaluation of the kernel.
    pub fn update_at_speeds(&mut self, now_ns: i64, cost_speeds_mps: &[f64]) -> Result<MapUpdate> {
        check_finite("cost speed", cost_speeds_mps.iter().copied())?;
        let mut stats = UpdateStats::default();
        let windows = self.completed_windows(now_ns, &mut stats)?;
        let mut offered = vec![];
        for w in windows.iter().filter(|_| self.config.engine.learn) {
            self.alpha.observe_roughness(w.roughness);
            match self.experience_during(w.start_ns, w.end_ns) {
                Ok((descriptor, speed)) => {
                    stats.windows_offered += 1;
                    let admission = self.buffer.offer(&descriptor, speed, w.roughness)?;
                    let admitted = matches!(admission, Admission::Added | Admission::Replaced(_));
                    if admitted {
                        stats.windows_admitted += 1;
                        self.buffer_changed = true;
                    }
                    offered.push(OfferedExperience {
                        start_ns: w.start_ns,
                        end_ns: w.end_ns,
                        descriptor,
                        speed_mps: speed,
                        roughness: w.roughness,
                        admitted,
                    });
                }
                Err(false) => stats.windows_without_pose += 1,
                Err(true) => stats.windows_over_unknown_cells += 1,
            }
        }
        self.updates += 1;
        let due = self.updates.is_multiple_of(self.config.engine.refit_every_updates);
        if self.buffer_changed && (self.model.is_none() || due) {
            stats.refitted = self.refit()?;
        }
        let pose = self.poses.latest().copied();
        if let Some(p) = pose {
            self.bev.move_to([p.position_m[0], p.position_m[1]])?;
        }
        let speed_now = pose.map_or(0.0, |p| p.speed_mps());
        let speeds = if cost_speeds_mps.is_empty() { vec![speed_now] } else { cost_speeds_mps.to_vec() };
        if stats.refitted {
            if let Some(model) = &self.model {
                // The three projections in parallel, rather than one by one inside the update.
                model.prepare(&speeds, self.config.maps.r_max)?;
            }
        }
        let maps = predict_maps_at(
            &self.bev,
            self.model.as_ref(),
            &speeds,
            self.alpha.alpha,
            &self.config.maps,
            &self.config.ood,
        )?;
        if self.config.engine.learn {
            self.adapt_alpha(&maps, pose.as_ref());
        }
        tracing::debug!(
            update = self.updates,
            windows_offered = stats.windows_offered,
            windows_admitted = stats.windows_admitted,
            refitted = stats.refitted,
            buffer_rows = self.buffer.data_count(),
            alpha_s = self.alpha.alpha,
            "map update"
        );
        Ok(MapUpdate {
            maps,
            stats,
            buffer_rows: self.buffer.data_count(),
            label_rows: self.buffer.label_count(),
            roughness: windows,
            offered,
        })
    }

    /// Fits the GPs now if the buffer changed since the last fit (a label added between map
    /// updates, say) rather than at the next update that is due. Returns whether it fitted.
    pub fn refit(&mut self) -> Result<bool> {
        if !self.buffer_changed {
            return Ok(false);
        }
        let model =
            TraversabilityModel::fit(&self.buffer, &self.config.cost_gp, &self.config.speed_gp, &self.config.maps)?;
        if let (Some(new), Some(old)) = (&model, &self.model) {
            new.reuse_cache_of(old);
        }
        self.model = model;
        self.buffer_changed = false;
        Ok(true)
    }

    /// Descriptors off the map (`k` entries each, finite) and a finite speed, checked before the
    /// model sees them; returns `k`.
    fn check_descriptors(&self, descriptors: &[f32], speed_mps: f64) -> Result<usize> {
        check_finite("speed", [speed_mps])?;
        let k = self.bev.descriptor_len();
        if !descriptors.len().is_multiple_of(k) {
            return Err(CoreError::Dimension {
                what: "descriptors (k entries each)".into(),
                expected: k * descriptors.len().div_ceil(k),
                got: descriptors.len(),
            });
        }
        check_finite("descriptors", descriptors.iter().map(|&x| x as f64))?;
        Ok(k)
    }

    /// What the model makes of descriptors that are not map cells (`k` entries each: the
    /// pixels of a camera frame, say) at `speed_mps`: the cost a known cell with that descriptor
    /// gets (CVaR at α_C, scaled; `None` while there is no model) and whether it is out of
    /// distribution. The OOD rule is the cells' own, without the map's opening, which needs a
    /// cell's neighbours; an OOD descriptor is lethal on the map whatever its cost.
    pub fn describe_descriptors(&self, descriptors: &[f32], speed_mps: f64) -> Result<DescriptorCosts> {
        let k = self.check_descriptors(descriptors, speed_mps)?;
        let m = &self.config.maps;
        let cost = match &self.model {
            Some(model) => {
                let predicted = model.costs(descriptors, &[speed_mps], m.cost_alpha, m.cvar_form, None)?.remove(0);
                Some(
                    predicted
                        .iter()
                        .map(|&c| {
                            let v = m.cost_scale * c;
                            if v.is_finite() {
                                m.written_cost(v as f32)
                            } else {
                                m.unknown_cost as f32
                            }
                        })
                        .collect(),
                )
            }
            None => None,
        };
        let ood = crate::maps::OodConfig { kernel_cells: 1, ..self.config.ood.clone() };
        let n = descriptors.len() / k;
        let ood = crate::maps::ood_mask(descriptors, k, &vec![true; n], [n, 1], &ood);
        Ok(DescriptorCosts { cost, ood })
    }

    /// The cost GP's mean roughness for descriptors (`k` entries each) at `speed_mps`: no
    /// CVaR, no scaling, no mask; what the GP believes a cell's roughness is, for checking its
    /// calibration against a truth. `None` while there is no model.
    pub fn mean_roughness(&self, descriptors: &[f32], speed_mps: f64) -> Result<Option<Vec<f64>>> {
        self.check_descriptors(descriptors, speed_mps)?;
        let Some(model) = &self.model else { return Ok(None) };
        // α = 0: the CVaR factor is 0, so the prediction is the GP's mean.
        Ok(Some(model.costs(descriptors, &[speed_mps], 0.0, self.config.maps.cvar_form, None)?.remove(0)))
    }

    /// The costmap of the last [`Salon::update`]'s cells, at another speed: known cells from the
    /// cost GP (CVaR at α_C, scaled), unknown cells at `unknown_cost`, OOD cells and tall
    /// obstacles lethal. The planner blends two of these to cost each sampled speed.
    pub fn cost_at_speed(&self, maps: &Maps, speed_mps: f64) -> Result<Vec<f32>> {
        check_finite("cost speed", [speed_mps])?;
        let m = &self.config.maps;
        let mut cost = vec![m.unknown_cost as f32; maps.cost().len()];
        if let Some(model) = &self.model {
            let (cells, keys, descriptors) = self.known_cells_keyed();
            let keyed = Some((keys.as_slice(), self.bev.grid().cell_count()));
            let predicted = model.costs(&descriptors, &[speed_mps], m.cost_alpha, m.cvar_form, keyed)?.remove(0);
            for (cell, c) in cells.iter().zip(&predicted) {
                let v = m.cost_scale * c;
                if let Some(slot) = cost.get_mut(maps.index(*cell)) {
                    *slot = if v.is_finite() { m.written_cost(v as f32) } else { m.unknown_cost as f32 };
                }
            }
        }
        for (i, c) in cost.iter_mut().enumerate() {
            if maps.masked_lethal(i) {
                *c = m.lethal_cost as f32;
            }
        }
        Ok(cost)
    }

    /// The speedmap of the last [`Salon::update`]'s cells for another tolerated roughness
    /// `r_max` (at the α_S `maps` was made with): known cells from the speed GP (max-pooled over known cells
    /// when configured), the others as in the update. `None` while there is no speed GP.
    pub fn speed_at_r_max(&self, maps: &Maps, r_max: f64) -> Result<Option<Vec<f32>>> {
        check_finite("r_max", [r_max])?;
        let m = &self.config.maps;
        let Some(model) = self.model.as_ref().filter(|m| m.has_speed_model()) else { return Ok(None) };
        let (cells, keys, descriptors) = self.known_cells_keyed();
        let keyed = Some((keys.as_slice(), self.bev.grid().cell_count()));
        let Some(predicted) = model.speed_keyed(&descriptors, r_max, maps.alpha_s, m.cvar_form, keyed)? else {
            return Ok(None);
        };
        let mut speed = maps.speed_mps().to_vec();
        for (cell, v) in cells.iter().zip(&predicted) {
            if let Some(slot) = speed.get_mut(maps.index(*cell)) {
                *slot = if v.is_finite() { *v as f32 } else { m.unknown_speed_mps as f32 };
            }
        }
        if m.maxpool_speedmap {
            speed = crate::maps::maxpool_known(&speed, maps.known(), maps.size);
        }
        speed.iter_mut().for_each(|v| *v = v.clamp(0.0, m.max_velocity_mps as f32));
        Ok(Some(speed))
    }

    /// The known cells, their storage indices (the prediction cache's keys) and descriptors.
    fn known_cells_keyed(&self) -> (Vec<[usize; 2]>, Vec<usize>, Vec<f32>) {
        let (cells, descriptors) = self.bev.known_cells();
        let keys = cells.iter().map(|&c| self.bev.grid().buffer_index(c)).collect();
        (cells, keys, descriptors)
    }

    /// α_S rule (reference §5.4) on the speedmap under the tyres now; reset during warm-up.
    fn adapt_alpha(&mut self, maps: &Maps, pose: Option<&Odometry>) {
        if !self.model.as_ref().is_some_and(|m| m.has_speed_model()) {
            self.alpha.reset_alpha();
            return;
        }
        let Some(pose) = pose else { return };
        let mut sum = 0.0;
        let mut n = 0;
        for &tyre in &self.config.robot.tyre_points_m {
            let p = pose.transform(tyre);
            if let Some(cell) = maps.cell_of([p[0], p[1]]) {
                let idx = maps.index(cell);
                if maps.known()[idx] {
                    sum += maps.speed_mps()[idx] as f64;
                    n += 1;
                }
            }
        }
        if n > 0 {
            self.alpha.update(sum / n as f64, self.config.maps.r_max);
        }
    }
}
