//! The rivals trained, not set: what `semantic` and `geometry` learn beforehand on other worlds,
//! as their authors train them offline, from the same drives `offline` learns from (the
//! training worlds of [`crate::config::TrainingConfig`], each driven open loop by the course follower).
//!
//! * `semantic` (for GANav): a per-pixel segmenter on the backbone's features (linear
//!   discriminant analysis on the class-id frames, [`Segmenter`]), and per class the line
//!   `roughness = a + b · speed` fitted to the roughness the robot measured on that class
//!   ([`SemanticModel`]): its costs at the planner's two speeds and its speed limit at R_max.
//! * `geometry` (for ALTER's cost): samples of the height map's features next to the truth of
//!   their cells, and [`GeometrySamples::search`], the documented search of its thresholds,
//!   weights and speed scale (docs/benchmarks.md).

use crate::config::LoopConfig;
use crate::truth::SimTruth;
use anyhow::{ensure, Context, Result};
use salon_core::roughness::{RoughnessModel, Sample, SampleHistory, Signal};
use salon_nav::geometry::HeightMap;
use salon_nav::metrics::GroundTruth;
use salon_nav::nav_map::CellValue;
use salon_pipeline::describe::Describer;
use salon_pipeline::profile::Profile;
use salon_sim::camera::SKY_CLASS;
use salon_sim::sim::{SensorEvent, Simulator};
use std::collections::VecDeque;

mod geometry_search;
mod linalg;
mod semantic_model;

pub use geometry_search::{GeometrySample, GeometrySamples};
use semantic_model::{line_fit, SegmenterSums};
pub use semantic_model::{Segmenter, SemanticModel};

/// The rivals' training, from `worlds` training worlds driven `seconds_each` each.
pub struct Rivals {
    pub semantic: SemanticModel,
    pub geometry: GeometrySamples,
    /// Seconds of driving they learned from.
    pub driving_s: f64,
}

impl Rivals {
    pub(crate) fn encode(&self, e: &mut crate::training_cache::Encoder) {
        self.semantic.encode(e);
        self.geometry.encode(e);
        e.f64(self.driving_s);
    }

    pub(crate) fn decode(
        d: &mut crate::training_cache::Decoder,
        roughness: &salon_core::roughness::RoughnessConfig,
    ) -> Result<Rivals> {
        Ok(Rivals {
            semantic: SemanticModel::decode(d)?,
            geometry: GeometrySamples::decode(d, roughness)?,
            driving_s: d.f64()?,
        })
    }

    /// What they learned, as Markdown: per class the roughness windows, the fitted line and the
    /// speed limit at each R_max; the geometry settings the search found at each R_max.
    ///
    /// The segmenter's recall per class is measured on `held_out`: frames of a world seed
    /// neither trained on nor driven in the benchmark.
    pub fn report(
        &self,
        config: &LoopConfig,
        r_maxes: &[f64],
        top_speed_mps: f64,
        held_out: &[(u64, f64)],
    ) -> Result<String> {
        use std::fmt::Write as _;
        let mut t = String::new();
        let m = &self.semantic;
        let speeds = [config.cost_speed_fractions[0] * top_speed_mps, config.cost_speed_fractions[1] * top_speed_mps];
        let _ = writeln!(
            t,
            "Trained on {:.0} s of driving: the segmenter on {} feature pixels, {} geometry cells.\n",
            self.driving_s,
            m.pixels,
            self.geometry.samples.len()
        );
        let limits: String = r_maxes.iter().map(|r| format!(" limit at R_max {r} (m/s) |")).collect();
        let _ = writeln!(
            t,
            "| class | segmenter recall (held-out pixels) | windows | roughness at {:.1} m/s | at {:.1} m/s |{limits}",
            speeds[0], speeds[1]
        );
        let _ = writeln!(t, "|---|---|---|---|---|{}", "---|".repeat(r_maxes.len()));
        for (c, name) in m.classes.iter().enumerate() {
            let recall = match held_out.get(c) {
                Some(&(n, r)) if n > 0 => format!("{:.2} ({n})", r),
                _ => "– (0)".into(),
            };
            if m.lethal[c] {
                let lethal = " lethal |".repeat(r_maxes.len());
                let _ = writeln!(t, "| {name} | {recall} | {} | lethal | lethal |{lethal}", m.windows[c]);
                continue;
            }
            let v: Vec<CellValue> =
                r_maxes.iter().map(|&r| m.cell_value(c, speeds, r, top_speed_mps, &config.semantic)).collect();
            let fitted = if m.lines[c].is_some() { "" } else { " (default)" };
            // As the planner gets them: raised to the loop's speed floor.
            let floor = config.speed_floor_mps.min(top_speed_mps) as f32;
            let limits: String = v.iter().map(|v| format!(" {:.2} |", v.speed_limit_mps.max(floor))).collect();
            let _ = writeln!(
                t,
                "| {name} | {recall} | {} | {:.3}{fitted} | {:.3}{fitted} |{limits}",
                m.windows[c], v[0].cost_low, v[0].cost_high
            );
        }
        let _ = writeln!(t, "\n| geometry at R_max | lethal step (m) | lethal slope (rad) | weights slope, step, residual | residual scale (m) |");
        let _ = writeln!(t, "|---|---|---|---|---|");
        for &r in r_maxes {
            let g = self.geometry.search(&config.geometry_base(), r, top_speed_mps)?;
            let _ = writeln!(
                t,
                "| {r} | {:.2} | {:.2} | {:.3}, {:.3}, {:.3} | {:.3} |",
                g.lethal_step_m,
                g.lethal_slope_rad,
                g.slope_weight,
                g.step_weight,
                g.residual_weight,
                g.residual_scale_m
            );
        }
        Ok(t)
    }
}

/// Drives the training worlds (as `offline` does: [`crate::config::TrainingConfig`]) and gathers, with the
/// robot's own sensors, what the segmenter, the semantic roughness lines and the geometry
/// search learn from.
pub fn train_rivals(
    config: &LoopConfig,
    robot: &Profile,
    describer: &Describer,
    worlds: usize,
    seconds_each: f64,
) -> Result<Rivals> {
    let t = &config.training;
    t.validate()?;
    ensure!(worlds > 0 && seconds_each > 0.0, "the rivals need at least one training world and a positive duration");
    let roughness_model = RoughnessModel::new(robot.salon.roughness.clone())?;
    let (res, cells) = crate::sensing::grid(&robot.salon.map)?;
    let mut segmenter: Option<SegmenterSums> = None;
    let mut windows: Vec<Vec<(f64, f64)>> = vec![];
    let mut samples = vec![];
    let mut names: Vec<String> = vec![];
    let mut lethal: Vec<bool> = vec![];
    let mut pixels = 0;
    // The truth table depends on the class list and the vehicle only, the same on every training
    // world: built on the first.
    let mut truth: Option<SimTruth> = None;
    let mut bar = salon_io::progress::Progress::new("rivals' training", worlds as f64 * seconds_each, "s driven");
    for w in 0..worlds {
        let seed = t.first_seed + w as u64;
        let (world, vehicle, sensors) = salon_pipeline::scenario::scenario(&config.world, robot, seed)?;
        // The follower as `offline`'s drives set it up (salon_pipeline::sim_source::SimSource).
        let v_max = vehicle.max_speed_mps;
        let first = t.speed_fraction(w, worlds, 0.0) * v_max;
        let (start, mut follower) =
            salon_pipeline::scenario::figure_eight_follower(&world, 3.0 * first.max(1.0), first)?;
        let mut sim = Simulator::new(world, vehicle, sensors, start, seed)?;
        let classes = &sim.world.config.classes;
        if names.is_empty() {
            names = classes.iter().map(|c| c.name.clone()).collect();
            lethal = classes.iter().map(|c| c.lethal).collect();
            windows = vec![vec![]; names.len()];
        }
        ensure!(classes.iter().map(|c| &c.name).eq(names.iter()), "the training worlds' class lists differ");
        let truth = &*truth.get_or_insert_with(|| SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness));
        let cost_speeds = [config.cost_speed_fractions[0] * v_max, config.cost_speed_fractions[1] * v_max];
        let mut height = HeightMap::new(res, cells, config.geometry.clone())?;
        let mut history = SampleHistory::new(roughness_model.config());
        let rate = sim.sensors.imu_rate_hz;
        let window_steps = (roughness_model.config().window_s * rate).round().max(1.0) as usize;
        let hop_ns = (roughness_model.config().hop_s * 1e9).round() as i64;
        let mut next_window_ns = (roughness_model.config().window_s * 1e9).round() as i64;
        // The class under the robot and its speed over the last window.
        let mut recent: VecDeque<(usize, f64)> = VecDeque::with_capacity(window_steps + 1);
        let (frame_every, geometry_every) =
            ((t.frame_every_s * rate).round().max(1.0) as u64, (t.geometry_every_s * rate).round().max(1.0) as u64);
        let steps = (seconds_each * rate).round() as u64;
        for step in 1..=steps {
            if step % (rate as u64).max(1) == 0 {
                bar.update(w as f64 * seconds_each + step as f64 / rate, &format!("world {} of {worlds}", w + 1));
            }
            follower.speed_mps = t.speed_fraction(w, worlds, (step - 1) as f64 / rate) * v_max;
            let command = follower.command(&sim.state, &sim.vehicle);
            let events = sim.advance(&command);
            let s = &sim.state;
            recent.push_back((sim.world.class_at(s.x, s.y), s.vx.hypot(s.vy)));
            if recent.len() > window_steps {
                recent.pop_front();
            }
            for e in events {
                match e {
                    SensorEvent::Imu(imu) => {
                        history.push(Signal::Az, Sample { stamp_ns: imu.stamp_ns, value: imu.accel_mps2[2] })?;
                    }
                    SensorEvent::RangeDue { .. } => crate::sensing::map_scan(&mut height, &sim)?,
                    _ => {}
                }
            }
            let now_ns = sim.stamp_ns();
            while now_ns >= next_window_ns {
                if let Ok(window) = history.window(roughness_model.config(), next_window_ns) {
                    if let Some((class, speed)) = majority(&recent) {
                        windows[class].push((speed, roughness_model.roughness(&window)?));
                    }
                }
                next_window_ns += hop_ns;
            }
            if step % frame_every == 0 {
                let (image, ids) = sim.render_camera_with_classes();
                let features = describer.features(&image, &sim.sensors.camera.intrinsics())?.image;
                let sums = segmenter.get_or_insert_with(|| SegmenterSums::new(names.len(), features.channels));
                pixels += labelled_feature_pixels(&features, &ids, image.width, &mut |class, x| sums.add(class, x));
            }
            if step % geometry_every == 0 {
                let world_from_odometry = sim.world_from_odometry();
                let on = truth.on(&sim.world);
                let [nx, ny] = height.size();
                for j in (0..ny).step_by(t.geometry_cell_stride) {
                    for i in (0..nx).step_by(t.geometry_cell_stride) {
                        let Some(features) = height.features([i, j]) else { continue };
                        let centre = height.cell_centre([i, j]);
                        let p = world_from_odometry.apply([centre[0], centre[1], 0.0]);
                        samples.push(GeometrySample {
                            features,
                            lethal: on.is_lethal(p[0], p[1]),
                            roughness: [
                                on.roughness(p[0], p[1], cost_speeds[0]),
                                on.roughness(p[0], p[1], cost_speeds[1]),
                            ],
                            class: sim.world.class_at(p[0], p[1]),
                            factor: sim.world.roughness_factor(p[0], p[1]),
                        });
                    }
                }
            }
        }
    }
    bar.finish(worlds as f64 * seconds_each, &format!("{pixels} segmenter pixels, {} geometry cells", samples.len()));
    let segmenter = segmenter.context("no camera frame in the training drives")?.fit(t.shrinkage)?;
    let lines = windows.iter().map(|w| (w.len() >= t.min_windows).then(|| line_fit(w)).flatten()).collect();
    Ok(Rivals {
        semantic: SemanticModel {
            classes: names,
            lethal,
            segmenter,
            lines,
            windows: windows.iter().map(Vec::len).collect(),
            pixels,
        },
        geometry: GeometrySamples { samples, truth: truth.context("no training world")? },
        driving_s: worlds as f64 * seconds_each,
    })
}

/// Calls `f` with the class (from the class-id image under the feature pixel's centre) and the
/// feature vector of every feature pixel that is not sky; returns how many.
fn labelled_feature_pixels(
    features: &salon_vision::features::FeatureImage,
    ids: &[u8],
    image_width: usize,
    f: &mut dyn FnMut(usize, &[f32]),
) -> usize {
    let image_height = ids.len() / image_width.max(1);
    let mut x = vec![0.0f32; features.channels];
    let mut n = 0;
    for fy in 0..features.height {
        for fx in 0..features.width {
            let u = (((fx as f64 + 0.5) * features.stride[0]) as usize).min(image_width - 1);
            let v = (((fy as f64 + 0.5) * features.stride[1]) as usize).min(image_height - 1);
            let class = ids[v * image_width + u];
            if class == SKY_CLASS {
                continue;
            }
            for (c, slot) in x.iter_mut().enumerate() {
                *slot = features.data[(c * features.height + fy) * features.width + fx];
            }
            f(class as usize, &x);
            n += 1;
        }
    }
    n
}

/// The segmenter on a world it was not trained on (`seed`): per class, its feature pixels in
/// `frames` frames along the course (one a second) and the share of them it labels right.
pub fn segmenter_recall(
    model: &SemanticModel,
    describer: &Describer,
    world: &str,
    seed: u64,
    frames: usize,
) -> Result<Vec<(u64, f64)>> {
    // The frames are the world's own robot's (as `salon bench appearance` takes them).
    let robot = salon_pipeline::robots::for_world(world, None)?;
    let camera = salon_pipeline::robots::sim_of(&robot)?.sensors.camera.intrinsics();
    let mut counts = vec![(0u64, 0u64); model.classes.len()];
    for (rgb, ids) in crate::appearance_bench::frames_with_classes(world, seed, frames, 1.0)? {
        let image = salon_core::image::RgbImage { width: camera.width, height: camera.height, rgb };
        let features = describer.features(&image, &camera)?.image;
        labelled_feature_pixels(&features, &ids, image.width, &mut |class, x| {
            counts[class].0 += 1;
            counts[class].1 += (model.segmenter.classify(x) == class) as u64;
        });
    }
    Ok(counts.iter().map(|&(n, right)| (n, if n > 0 { right as f64 / n as f64 } else { f64::NAN })).collect())
}

/// The class the robot spent most of the window on (ties: the lowest index), and its mean
/// speed over the window.
fn majority(recent: &VecDeque<(usize, f64)>) -> Option<(usize, f64)> {
    let mut counts: Vec<usize> = vec![];
    for &(c, _) in recent {
        if counts.len() <= c {
            counts.resize(c + 1, 0);
        }
        counts[c] += 1;
    }
    let class = (0..counts.len()).max_by_key(|&c| (counts[c], std::cmp::Reverse(c)))?;
    let speed = recent.iter().map(|r| r.1).sum::<f64>() / recent.len() as f64;
    Some((class, speed))
}
