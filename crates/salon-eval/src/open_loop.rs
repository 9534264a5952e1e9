//! The open-loop learning drive (`salon drive`): a waypoint follower drives the figure-8
//! while the engine learns: camera → backbone → codebook descriptors → lidar points → BEV
//! map; IMU → roughness → experience buffer → GPs → costmap and speedmap. One click-label on
//! a tree. At the end the learned costs are compared with the ground truth.

use anyhow::{Context, Result};
use salon_core::Salon;
use salon_pipeline::picture::figure::{map_figure, Ramp};
use salon_pipeline::robots::{engine_config, for_world, sim_of};
use salon_pipeline::sim_source::{open_loop_drive, prior_clicks, prior_describer, OpenLoopDrive};
use salon_vision::spec::BackboneSpec;
use std::fmt::Write as _;
use std::path::Path;

pub struct DriveReport {
    /// The Markdown summary (also written to `summary.md`).
    pub text: String,
    /// Per class with known cells (lethal classes aside): what was learned beside the truth.
    pub classes: Vec<ClassScore>,
    /// Spearman's ρ between the mean learned cost and the true roughness of the classes driven
    /// on (at least `min_driven_s`).
    pub rho: Option<f64>,
    /// Each look-alike pair driven on: (smoother, rougher by the truth, learned cost ratio).
    pub pairs: Vec<(String, String, f64)>,
    /// Per lethal class, its cells within reach of the path.
    pub lethal: Vec<LethalScore>,
    /// Known cells of non-lethal classes, and how many of them the map holds lethal.
    pub false_lethal: (usize, usize),
}

/// A lethal class's objects (trees, rocks, …) within reach of the driven path and inside the final
/// map, and what the map
/// made of them. An object is seen when a map cell within its footprint (its circumscribed
/// circle and one cell more: the lidar meets a trunk on its surface, and the cells inside it are
/// never observed) is known, and lethal in the map when one of them is lethal (cost, OOD or tall
/// obstacle).
#[derive(Debug, Clone, PartialEq)]
pub struct LethalScore {
    pub name: String,
    pub objects: usize,
    pub seen: usize,
    pub lethal: usize,
}

/// One class of the map at the end of the drive.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassScore {
    pub name: String,
    /// Seconds the vehicle spent on it.
    pub driven_s: f64,
    /// Known cells of the class, neither OOD nor tall obstacles.
    pub cells: usize,
    /// The mean of the costmap (CVaR at α_C, scaled) over those cells.
    pub cost: f64,
    /// The mean of the cost GP's mean roughness over those cells (None before a model).
    pub gp_mean: Option<f64>,
    /// The class's true roughness at the costmap's speed (the judge's).
    pub truth: f64,
    /// The mean relief of its cells the lidar reached: highest minus lowest point (m), what a
    /// geometric channel beside the descriptors would carry.
    pub relief_m: Option<f64>,
    /// The mean of its cells' scan relief (one scan's height spread, fused over scans; m).
    pub scan_relief_m: Option<f64>,
}

impl DriveReport {
    /// One JSON object per class, then one for the drive (ρ, pairs, lethal hit rates).
    pub fn json_lines(&self) -> String {
        let mut out = String::new();
        for c in &self.classes {
            let line = serde_json::json!({
                "class": c.name, "driven_s": c.driven_s, "cells": c.cells, "cost": c.cost,
                "gp_mean": c.gp_mean, "truth": c.truth, "relief_m": c.relief_m, "scan_relief_m": c.scan_relief_m,
            });
            let _ = writeln!(out, "{line}");
        }
        let pairs: Vec<_> =
            self.pairs.iter().map(|(a, b, r)| serde_json::json!({ "smooth": a, "rough": b, "ratio": r })).collect();
        let lethal: Vec<_> = self
            .lethal
            .iter()
            .map(|l| serde_json::json!({ "class": l.name, "objects": l.objects, "seen": l.seen, "lethal": l.lethal }))
            .collect();
        let drive = serde_json::json!({
            "drive": true, "rho": self.rho, "pairs": pairs, "lethal": lethal,
            "false_lethal": { "cells": self.false_lethal.0, "lethal": self.false_lethal.1 },
        });
        let _ = writeln!(out, "{drive}");
        out
    }
}

/// One open-loop learning drive.
pub struct Drive<'a> {
    pub world: &'a str,
    pub seed: u64,
    /// Simulated seconds.
    pub duration: f64,
    /// Follower speed (m/s); default 40 % of the vehicle's top speed.
    pub speed: Option<f64>,
    /// The robot: built-in name or profile file (default: the world's own).
    pub robot: Option<&'a str>,
    /// Codebook size (default: the robot's `vision.kmeans.k`).
    pub k: Option<usize>,
    /// Costmap and speedmap pictures every this many seconds, into `out`.
    pub maps_every: f64,
    pub out: Option<&'a Path>,
    pub backbone: &'a BackboneSpec,
    /// A class counts as driven on after this many seconds under the vehicle.
    pub min_driven_s: f64,
    /// Lethal cells within this distance (m) of the driven path are checked against the map.
    pub lethal_reach_m: f64,
}

/// Drives the figure-8 open loop while learning; compares the learned costs with the truth.
pub fn drive(d: &Drive) -> Result<DriveReport> {
    let (world_name, seed, duration, maps_every, out) = (d.world, d.seed, d.duration, d.maps_every, d.out);
    let mut robot = for_world(world_name, d.robot)?;
    if let Some(k) = d.k {
        robot.vision.kmeans.k = k;
    }
    let vision = prior_describer(world_name, seed.wrapping_add(1000), &robot, d.backbone)?;
    let clicks = prior_clicks(world_name, seed.wrapping_add(1000), &robot, &vision)?;
    let top_speed = sim_of(&robot)?.vehicle.max_speed_mps;
    let fraction = d.speed.map_or(0.4, |s| s / top_speed);
    let mut salon = Salon::new(engine_config(&robot, vision.residual_max), vision.k())?;
    let max_velocity = salon.config().maps.max_velocity_mps;
    let mut next_picture = maps_every;
    let mut last = None;
    let drive = OpenLoopDrive {
        world: world_name,
        robot: &robot,
        seed,
        duration_s: duration,
        speed_fraction: &|_| fraction,
        vision_every_scans: 1,
        // Maps at 2 Hz.
        update_every_scans: 5,
        clicks: &clicks,
    };
    let r_max = salon.config().maps.r_max;
    // Where the vehicle was at each update (world frame), for the classes driven on and the reach.
    let mut path: Vec<[f64; 2]> = vec![];
    let mut path_times_s: Vec<f64> = vec![];
    // The odometry's drift at each update: where each cell truly was when it was last seen.
    let mut world_from_odometry = vec![];
    let mut offered: Vec<salon_core::OfferedExperience> = vec![];
    let sim = open_loop_drive(&drive, &vision, &mut salon, &mut |t, update, sim| {
        path.push([sim.state.x, sim.state.y]);
        path_times_s.push(t);
        world_from_odometry.push(sim.world_from_odometry());
        offered.extend(update.offered.iter().cloned());
        if let Some(dir) = out {
            if t + 1e-9 >= next_picture {
                let m = &update.maps;
                let title = format!("costmap at {:.1} m/s, {t:.0} s", m.cost_speed_mps);
                map_figure(m, m.cost(), &Ramp::cost(), &title, None)
                    .save(&dir.join(format!("costmap_{:03}s.png", t.round() as u64)))?;
                let title = format!("speed limit for r_max {:.2}, {t:.0} s", r_max);
                map_figure(m, m.speed_mps(), &Ramp::speed(max_velocity), &title, None)
                    .save(&dir.join(format!("speedmap_{:03}s.png", t.round() as u64)))?;
                next_picture += maps_every;
            }
        }
        last = Some(update.clone());
        Ok(())
    })?;
    let update = last.context("the drive was too short for a single map update")?;
    let maps = &update.maps;
    let period_s = duration / path.len().max(1) as f64;
    let track = Track { positions: &path, times_s: &path_times_s, world_from_odometry: &world_from_odometry };
    let scores = score(&sim, &salon, maps, &track, period_s, d, &robot)?;
    if let Some(dir) = out {
        let csv = experience_csv(&sim, &robot, &offered, &track);
        std::fs::write(dir.join("experience.csv"), csv).context("writing experience.csv")?;
    }
    Ok(report(world_name, seed, duration, &update, scores))
}

/// Every window offered to the buffer beside what the simulator knows of it: where the robot was
/// in the window's middle (the first update at or after it), the class there, and that class's true
/// roughness at the window's speed; and the descriptor's nearest cluster (the smallest of its k
/// distances). The file that says whether the labels or the descriptors are wrong.
fn experience_csv(
    sim: &salon_sim::sim::Simulator,
    robot: &salon_pipeline::profile::Profile,
    offered: &[salon_core::OfferedExperience],
    track: &Track,
) -> String {
    let truth = crate::truth::SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness);
    let classes = &sim.world.config.classes;
    let mut text = String::from(
        "end_s,speed_mps,roughness,admitted,class,true_roughness,nearest_cluster,nearest_distance,descriptor\n",
    );
    for o in offered {
        let middle_s = (o.start_ns + o.end_ns) as f64 * 0.5e-9;
        let Some(p) = track.positions.get(track.at_or_after(middle_s)) else { continue };
        let class = sim.world.class_at(p[0], p[1]);
        let cluster = salon_core::codebook::argmin(&o.descriptor);
        let distance = o.descriptor[cluster];
        let _ = writeln!(
            text,
            "{:.2},{:.3},{:.4},{},{},{:.4},{cluster},{distance:.4},{}",
            o.end_ns as f64 * 1e-9,
            o.speed_mps,
            o.roughness,
            o.admitted,
            classes[class].name,
            truth.class_roughness(class, o.speed_mps),
            o.descriptor.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" ")
        );
    }
    text
}

/// Where the robot was at each map update (world frame), when, and the odometry's drift then.
struct Track<'a> {
    positions: &'a [[f64; 2]],
    times_s: &'a [f64],
    world_from_odometry: &'a [salon_core::transform::Rigid],
}

impl Track<'_> {
    /// The first update at or after `t_s` (the last if none is).
    fn at_or_after(&self, t_s: f64) -> usize {
        self.times_s.partition_point(|&t| t < t_s).min(self.times_s.len().saturating_sub(1))
    }

    /// The update nearest in time to `t_s`.
    fn nearest(&self, t_s: f64) -> usize {
        let after = self.at_or_after(t_s);
        if after > 0 && (t_s - self.times_s[after - 1]) < (self.times_s[after] - t_s) {
            after - 1
        } else {
            after
        }
    }
}

/// What [`score`] finds.
struct Scores {
    classes: Vec<ClassScore>,
    rho: Option<f64>,
    pairs: Vec<(String, String, f64)>,
    lethal: Vec<LethalScore>,
    false_lethal: (usize, usize),
    ood: (usize, usize),
    obstacles: (usize, usize),
    min_driven_s: f64,
}

/// The learned maps against the simulator's truth. The maps are in the odometry's frame, which
/// drifts from the world's; each cell's class is looked up where the cell truly was when it was
/// last seen (the drift at the update nearest that time), and each object where the map put it
/// when the robot passed it nearest.
fn score(
    sim: &salon_sim::sim::Simulator,
    salon: &Salon,
    maps: &salon_core::Maps,
    track: &Track,
    period_s: f64,
    d: &Drive,
    robot: &salon_pipeline::profile::Profile,
) -> Result<Scores> {
    let classes = &sim.world.config.classes;
    let path = track.positions;
    let lethal_cost = crate::config::LoopConfig::default().lethal_cost as f32;
    let truth = crate::truth::SimTruth::new(&sim.world, &sim.vehicle, &robot.salon.roughness);
    let speed = maps.cost_speed_mps.max(0.1);
    let mut driven = vec![0.0; classes.len()];
    path.iter().for_each(|p| driven[sim.world.class_at(p[0], p[1])] += period_s);
    // The GP's mean on every known cell and when it was last seen, by map index (the BEV may
    // have scrolled since the last maps, so by position).
    let bev = salon.bev().grid();
    let (known_cells, descriptors) = salon.bev().known_cells();
    let means = salon.mean_roughness(&descriptors, speed)?;
    let last_seen_layer = bev.layer_index(salon_core::bev::LAST_SEEN_LAYER).context("the BEV's last-seen layer")?;
    let mut gp_mean = vec![f64::NAN; maps.cell_count()];
    let mut last_seen_s = vec![f64::NAN; maps.cell_count()];
    for (n, &c) in known_cells.iter().enumerate() {
        if let Some(cell) = maps.cell_of(bev.cell_centre(c)) {
            gp_mean[maps.index(cell)] = means.as_ref().map_or(f64::NAN, |m| m[n]);
            last_seen_s[maps.index(cell)] = bev.get(last_seen_layer, c) as f64;
        }
    }
    let end = track.world_from_odometry.len() - 1;
    let world_from_odometry_of = |idx: usize| {
        let t = last_seen_s[idx];
        &track.world_from_odometry[if t.is_finite() { track.nearest(t) } else { end }]
    };
    let (mut sum, mut mean_sum, mut count) =
        (vec![0.0; classes.len()], vec![0.0; classes.len()], vec![0; classes.len()]);
    let (mut relief_sum, mut relief_count) = (vec![0.0; classes.len()], vec![0; classes.len()]);
    let (mut scan_relief_sum, mut scan_relief_count) = (vec![0.0; classes.len()], vec![0; classes.len()]);
    let scan_relief = maps.scalar(salon_core::maps::layer::SCAN_RELIEF);
    let top = maps.scalar(salon_core::maps::layer::TOP_Z);
    let bottom = maps.scalar(salon_core::maps::layer::BOTTOM_Z);
    let (mut ood, mut obstacles) = ((0, 0), (0, 0));
    let [nx, ny] = maps.size;
    let lethal_map: Vec<bool> = (0..maps.cell_count())
        .map(|idx| maps.known()[idx] && (maps.masked_lethal(idx) || maps.cost()[idx] >= lethal_cost))
        .collect();
    // The cells of each lethal object's footprint, grown by one: where the lidar meets its surface.
    let mut near_object = vec![false; maps.cell_count()];
    let mut lethal: Vec<LethalScore> =
        classes.iter().map(|c| LethalScore { name: c.name.clone(), objects: 0, seen: 0, lethal: 0 }).collect();
    let reach2 = d.lethal_reach_m * d.lethal_reach_m;
    for object in &sim.world.objects {
        let o = object.centre_m;
        let distance2 = |q: &[f64; 2]| (q[0] - o[0]).powi(2) + (q[1] - o[1]).powi(2);
        let nearest = (0..path.len()).min_by(|&a, &b| distance2(&path[a]).total_cmp(&distance2(&path[b]))).unwrap_or(0);
        if !classes[object.class].lethal || path.get(nearest).is_none_or(|q| distance2(q) > reach2) {
            continue;
        }
        let centre = track.world_from_odometry[nearest].inverse().apply([o[0], o[1], 0.0]);
        // Only what the final map covers (it scrolls with the robot).
        if maps.cell_of([centre[0], centre[1]]).is_none() {
            continue;
        }
        let radius = 0.5 * object.size_m[0].hypot(object.size_m[1]) + maps.resolution_m;
        let (mut seen, mut hit) = (false, false);
        let first = |v: f64, origin: f64| ((v - radius - origin) / maps.resolution_m).floor().max(0.0) as usize;
        let (i0, j0) = (first(centre[0], maps.origin_m[0]), first(centre[1], maps.origin_m[1]));
        let span = (2.0 * radius / maps.resolution_m).ceil() as usize + 1;
        for j in j0..(j0 + span).min(ny) {
            for i in i0..(i0 + span).min(nx) {
                let [cx, cy] = maps.cell_centre_m([i, j]);
                if (cx - centre[0]).hypot(cy - centre[1]) <= radius {
                    let idx = maps.index([i, j]);
                    near_object[idx] = true;
                    seen |= maps.known()[idx];
                    hit |= lethal_map[idx];
                }
            }
        }
        let l = &mut lethal[object.class];
        l.objects += 1;
        l.seen += seen as usize;
        l.lethal += hit as usize;
    }
    let mut false_lethal = (0, 0);
    for j in 0..maps.size[1] {
        for i in 0..maps.size[0] {
            let idx = maps.index([i, j]);
            let [cx, cy] = maps.cell_centre_m([i, j]);
            let p = world_from_odometry_of(idx).apply([cx, cy, 0.0]);
            let c = sim.world.class_at(p[0], p[1]);
            let known = maps.known()[idx];
            if known && !classes[c].lethal && !near_object[idx] {
                false_lethal.0 += 1;
                false_lethal.1 += lethal_map[idx] as usize;
            }
            if !known {
                continue;
            }
            if maps.ood()[idx] {
                ood = (ood.0 + 1, ood.1 + classes[c].lethal as usize);
            } else if maps.obstacle()[idx] {
                obstacles = (obstacles.0 + 1, obstacles.1 + classes[c].lethal as usize);
            } else {
                sum[c] += maps.cost()[idx] as f64;
                mean_sum[c] += gp_mean[idx];
                count[c] += 1;
                if let Some(r) = scan_relief.map(|r| r[idx] as f64).filter(|r| r.is_finite()) {
                    scan_relief_sum[c] += r;
                    scan_relief_count[c] += 1;
                }
                if let (Some(t), Some(b)) = (top, bottom) {
                    let relief = (t[idx] - b[idx]) as f64;
                    if relief.is_finite() {
                        relief_sum[c] += relief;
                        relief_count[c] += 1;
                    }
                }
            }
        }
    }
    let scores: Vec<ClassScore> = (0..classes.len())
        .filter(|&c| !classes[c].lethal && count[c] > 0)
        .map(|c| ClassScore {
            name: classes[c].name.clone(),
            driven_s: driven[c],
            cells: count[c],
            cost: sum[c] / count[c] as f64,
            gp_mean: means.as_ref().map(|_| mean_sum[c] / count[c] as f64),
            truth: truth.class_roughness(c, speed),
            relief_m: (relief_count[c] > 0).then(|| relief_sum[c] / relief_count[c] as f64),
            scan_relief_m: (scan_relief_count[c] > 0).then(|| scan_relief_sum[c] / scan_relief_count[c] as f64),
        })
        .collect();
    // The ranking and the pairs are over the classes driven on: what the robot could learn.
    let driven_on: Vec<&ClassScore> = scores.iter().filter(|s| s.driven_s >= d.min_driven_s).collect();
    let costs: Vec<f64> = driven_on.iter().map(|s| s.cost).collect();
    let truths: Vec<f64> = driven_on.iter().map(|s| s.truth).collect();
    let rho = salon_nav::metrics::spearman_rho(&costs, &truths);
    let by_name = |n: &str| driven_on.iter().copied().find(|s| s.name == n);
    let pairs = sim
        .world
        .config
        .look_alikes
        .iter()
        .filter_map(|[a, b]| {
            let (a, b) = (by_name(a)?, by_name(b)?);
            let (smooth, rough) = if a.truth <= b.truth { (a, b) } else { (b, a) };
            Some((smooth.name.clone(), rough.name.clone(), rough.cost / smooth.cost.max(1e-9)))
        })
        .collect();
    let lethal = lethal.into_iter().filter(|l| l.objects > 0).collect();
    Ok(Scores { classes: scores, rho, pairs, lethal, false_lethal, ood, obstacles, min_driven_s: d.min_driven_s })
}

fn percent(part: usize, whole: usize) -> f64 {
    100.0 * part as f64 / whole.max(1) as f64
}

/// The Markdown summary of a drive and its scores.
fn report(world: &str, seed: u64, duration: f64, update: &salon_core::MapUpdate, s: Scores) -> DriveReport {
    let maps = &update.maps;
    let mut text = String::new();
    let _ = writeln!(text, "# salon drive --world {world} --seed {seed} --duration {duration}\n");
    let _ = writeln!(
        text,
        "{} experience rows ({} labels), α_S = {:.3}, costmap at {:.1} m/s\n",
        update.buffer_rows, update.label_rows, maps.alpha_s, maps.cost_speed_mps
    );
    let _ = writeln!(text, "Known cells neither OOD nor tall obstacles, by true class; the true roughness at the costmap's speed. Driven on: at least {:.0} s under the vehicle.\n", s.min_driven_s);
    let _ = writeln!(
        text,
        "| class | driven (s) | known cells | mean learned cost (CVaR) | mean GP mean | true roughness | mean top − bottom (m) | mean scan relief (m) |"
    );
    let _ = writeln!(text, "|---|---|---|---|---|---|---|---|");
    for c in &s.classes {
        let mean = c.gp_mean.map_or("–".to_string(), |m| format!("{m:.3}"));
        let relief = c.relief_m.map_or("–".to_string(), |r| format!("{r:.3}"));
        let scan_relief = c.scan_relief_m.map_or("–".to_string(), |r| format!("{r:.3}"));
        let _ = writeln!(
            text,
            "| {} | {:.0} | {} | {:.3} | {mean} | {:.3} | {relief} | {scan_relief} |",
            c.name, c.driven_s, c.cells, c.cost, c.truth
        );
    }
    let rho = s.rho.map_or("–".to_string(), |r| format!("{r:.3}"));
    let driven = s.classes.iter().filter(|c| c.driven_s >= s.min_driven_s).count();
    let _ = writeln!(text, "\nRanking: Spearman ρ between the learned cost and the true roughness over the {driven} classes driven on: {rho}.");
    for (smooth, rough, ratio) in &s.pairs {
        let _ = writeln!(text, "Look-alikes: {rough} / {smooth} learned cost {ratio:.2}×.");
    }
    let _ = writeln!(
        text,
        "\nLethal objects within reach of the path and inside the final map: seen (a cell of their footprint known) and lethal in the map \
         (a cell of it lethal by cost, OOD or the tall-obstacle mask):\n"
    );
    let _ = writeln!(text, "| class | objects | seen | lethal in the map |");
    let _ = writeln!(text, "|---|---|---|---|");
    for l in &s.lethal {
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} ({:.0} %) |",
            l.name,
            l.objects,
            l.seen,
            l.lethal,
            percent(l.lethal, l.objects)
        );
    }
    let (known, wrong) = s.false_lethal;
    let _ = writeln!(
        text,
        "\nFalse lethal: {wrong} of {known} known cells of non-lethal classes away from every object ({:.2} %).",
        percent(wrong, known)
    );
    let _ = writeln!(text, "OOD cells: {}, of which {} truly lethal.", s.ood.0, s.ood.1);
    let _ = writeln!(text, "Tall-obstacle cells: {}, of which {} truly lethal.", s.obstacles.0, s.obstacles.1);
    DriveReport { text, classes: s.classes, rho: s.rho, pairs: s.pairs, lethal: s.lethal, false_lethal: s.false_lethal }
}

#[cfg(test)]
mod tests {
    use super::Track;

    #[test]
    fn a_time_finds_the_update_nearest_it() {
        let times_s = [0.5, 1.0, 1.5, 2.0];
        let track = Track { positions: &[[0.0; 2]; 4], times_s: &times_s, world_from_odometry: &[] };
        let nearest: Vec<usize> =
            [-3.0, 0.5, 0.7, 0.8, 1.24, 1.26, 2.0, 9.0].iter().map(|&t| track.nearest(t)).collect();
        assert_eq!(nearest, [0, 0, 0, 1, 1, 2, 3, 3]);
    }
}
