//! What a navigation run is judged by (paper Table III), against a ground
//! truth the caller provides:
//!
//! * **intervention**: the safety driver's check, run every control step. By default
//!   ([`TakeOverRule::Imminent`]) the driver takes over when a collision can no longer be
//!   avoided by anything the vehicle could do after the driver's reaction time: the
//!   actuators held for `reaction_s`, then every steering target across the limits (reached
//!   through the true actuator lag), at the present speed or braking at the acceleration
//!   limit, leaves the footprint on a truly lethal point before the vehicle could have
//!   stopped. The paper-era rule ([`TakeOverRule::Sweep`]) takes over as soon as the
//!   footprint, swept along the vehicle's current arc (its speed and yaw rate held) for
//!   `time_to_collision_s` (and at least `min_lookahead_m`), touches a lethal point, which
//!   also stops a vehicle about to turn away. Either way the driver stops the vehicle and
//!   sets it back on the course past the obstacle ([`Course::clear_pose_after`]). A vehicle
//!   that stands still too long is also taken over ([`Judge::take_over`]);
//! * **undesirable behaviour**: more than `min_duration_s` in a row during which
//!   the true roughness under the robot at its speed exceeds `roughness_threshold`
//!   while a non-lethal point at most `lateral_search_m` to the side (at the same
//!   speed) is less than half as rough. Each such episode counts once;
//! * **over budget**: the share of the lap's driving time during which the true roughness
//!   under the robot at its speed exceeds the run's tolerated roughness R_max
//!   ([`Judge::with_budget`]): whether a method kept to what the operator asked for;
//! * per lap: average speed, and average *measured* roughness (the roughness
//!   signal of the vehicle's own IMU, the same signal SALON learns from).

use crate::error::{config_error, positive, Result};
use crate::motion::{Control, MotionModel, PlannerState};
use serde::{Deserialize, Serialize};

/// What the judge knows of the world.
pub trait GroundTruth {
    /// Whether a world point is lethal (a tree, a rock, a foreign object).
    fn is_lethal(&self, x: f64, y: f64) -> bool;
    /// The true roughness of driving over a world point at `speed_mps`.
    fn roughness(&self, x: f64, y: f64, speed_mps: f64) -> f64;
}

/// A closed course: a polyline with its arc lengths.
#[derive(Debug, Clone, PartialEq)]
pub struct Course {
    points: Vec<[f64; 2]>,
    /// Arc length at each point; `length` closes the loop.
    arc: Vec<f64>,
    length: f64,
}

impl Course {
    pub fn new(points: Vec<[f64; 2]>) -> Result<Course> {
        if points.len() < 3 {
            return Err(config_error("course", "need at least three waypoints"));
        }
        let mut arc = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for i in 0..points.len() {
            arc.push(s);
            let (a, b) = (points[i], points[(i + 1) % points.len()]);
            s += (b[0] - a[0]).hypot(b[1] - a[1]);
        }
        positive("course length", s)?;
        Ok(Course { points, arc, length: s })
    }

    pub fn length_m(&self) -> f64 {
        self.length
    }

    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Position and heading at arc length `s` (taken modulo the length).
    pub fn pose_at(&self, s: f64) -> ([f64; 2], f64) {
        let s = s.rem_euclid(self.length);
        let i = match self.arc.binary_search_by(|a| a.total_cmp(&s)) {
            Ok(i) => i,
            Err(i) => i - 1,
        };
        let (a, b) = (self.points[i], self.points[(i + 1) % self.points.len()]);
        let seg = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-12);
        let t = ((s - self.arc[i]) / seg).clamp(0.0, 1.0);
        ([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], (b[1] - a[1]).atan2(b[0] - a[0]))
    }

    /// Arc length of the course point nearest to `p` within `[near − behind, near + ahead]`
    /// (a local search, so the figure-8's crossing does not make it jump to the other branch),
    /// and the distance to it. Returned arc lengths are unwrapped: continuous with `near`.
    pub fn project_near(&self, p: [f64; 2], near: f64, behind: f64, ahead: f64) -> (f64, f64) {
        let step = (self.length / self.points.len() as f64 / 4.0).max(0.05);
        let mut best = (near, f64::INFINITY);
        let mut s = near - behind;
        while s <= near + ahead {
            let (q, _) = self.pose_at(s);
            let d = (q[0] - p[0]).hypot(q[1] - p[1]);
            if d < best.1 {
                best = (s, d);
            }
            s += step;
        }
        best
    }

    /// The first pose on the course, at or after arc length `from`, from which the footprint is
    /// clear of lethal ground for `clearance_m` of course ahead: where a safety driver puts the
    /// vehicle back. `None` when no such pose exists within one lap.
    pub fn clear_pose_after(
        &self,
        truth: &dyn GroundTruth,
        from: f64,
        footprint_m: [f64; 4],
        clearance_m: f64,
    ) -> Option<(f64, [f64; 2], f64)> {
        let step = 0.5;
        let mut s = from;
        let mut clear_since: Option<f64> = None;
        while s < from + self.length {
            let (p, yaw) = self.pose_at(s);
            if footprint_hits(truth, p, yaw, footprint_m) {
                clear_since = None;
            } else {
                let start = *clear_since.get_or_insert(s);
                if s - start >= clearance_m {
                    let (q, q_yaw) = self.pose_at(start);
                    return Some((start, q, q_yaw));
                }
            }
            s += step;
        }
        None
    }
}

/// Whether a footprint rectangle at a pose covers a lethal point (sampled every 0.25 m).
pub fn footprint_hits(truth: &dyn GroundTruth, p: [f64; 2], yaw: f64, footprint_m: [f64; 4]) -> bool {
    footprint_hit(truth, p, yaw, footprint_m).is_some()
}

/// The first lethal point a footprint rectangle at a pose covers (sampled every 0.25 m), if any.
pub fn footprint_hit(truth: &dyn GroundTruth, p: [f64; 2], yaw: f64, footprint_m: [f64; 4]) -> Option<[f64; 2]> {
    let [x0, x1, y0, y1] = footprint_m;
    let (sn, cs) = yaw.sin_cos();
    let nx = ((x1 - x0) / 0.25).ceil().max(1.0) as usize;
    let ny = ((y1 - y0) / 0.25).ceil().max(1.0) as usize;
    for a in 0..=nx {
        for b in 0..=ny {
            let (fx, fy) = (x0 + (x1 - x0) * a as f64 / nx as f64, y0 + (y1 - y0) * b as f64 / ny as f64);
            let q = [p[0] + cs * fx - sn * fy, p[1] + sn * fx + cs * fy];
            if truth.is_lethal(q[0], q[1]) {
                return Some(q);
            }
        }
    }
    None
}

/// When the safety driver takes over before a collision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TakeOverRule {
    /// When no manoeuvre started after `reaction_s` (any steering target, at the present speed
    /// or braking) keeps the footprint clear of lethal points until the vehicle could stop.
    Imminent,
    /// When the footprint swept along the current arc for `time_to_collision_s` (at least
    /// `min_lookahead_m`) touches a lethal point: the rule of the first benchmark, which also
    /// stops a vehicle that is about to turn away.
    Sweep,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JudgeConfig {
    /// Which take-over rule the safety driver follows.
    pub rule: TakeOverRule,
    /// `imminent`: the driver's reaction time (s), during which the actuators hold their state.
    pub reaction_s: f64,
    /// `imminent`: steering targets tried, spread evenly from full left to full right (at
    /// least 2).
    pub escape_steers: usize,
    /// `imminent`: time step of the escape manoeuvres (s); each runs until the vehicle could
    /// have stopped from its present speed at its acceleration limit (two speed lags added),
    /// and at least `min_lookahead_m` of travel or one second.
    pub escape_step_s: f64,
    /// `sweep`: the safety driver looks this many seconds ahead at the current speed ...
    pub time_to_collision_s: f64,
    /// ... and never less than this far (m; `imminent` too).
    pub min_lookahead_m: f64,
    /// After an intervention the vehicle restarts where this much course ahead is clear (m).
    pub restart_clearance_m: f64,
    /// Undesirable behaviour: true roughness above this ...
    pub roughness_threshold: f64,
    /// ... for longer than this (s) ...
    pub min_duration_s: f64,
    /// ... while a point at most this far to the side (m) ...
    pub lateral_search_m: f64,
    /// ... searched at this spacing (m), is less than half as rough.
    pub lateral_step_m: f64,
}

impl Default for JudgeConfig {
    fn default() -> Self {
        JudgeConfig {
            rule: TakeOverRule::Imminent,
            reaction_s: 0.3,
            escape_steers: 9,
            escape_step_s: 0.05,
            time_to_collision_s: 1.0,
            min_lookahead_m: 1.0,
            restart_clearance_m: 4.0,
            roughness_threshold: 0.5,
            min_duration_s: 1.0,
            lateral_search_m: 4.0,
            lateral_step_m: 0.5,
        }
    }
}

impl JudgeConfig {
    pub fn validate(&self) -> Result<()> {
        positive("judge.time_to_collision_s", self.time_to_collision_s)?;
        crate::error::non_negative("judge.reaction_s", self.reaction_s)?;
        positive("judge.escape_step_s", self.escape_step_s)?;
        if self.escape_steers < 2 {
            return Err(config_error("judge.escape_steers", "need at least 2 steering targets (full left and right)"));
        }
        positive("judge.min_lookahead_m", self.min_lookahead_m)?;
        positive("judge.restart_clearance_m", self.restart_clearance_m)?;
        positive("judge.roughness_threshold", self.roughness_threshold)?;
        positive("judge.min_duration_s", self.min_duration_s)?;
        positive("judge.lateral_search_m", self.lateral_search_m)?;
        positive("judge.lateral_step_m", self.lateral_step_m)?;
        Ok(())
    }
}

/// The metrics of one lap.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LapStats {
    pub interventions: usize,
    pub undesirable: usize,
    pub duration_s: f64,
    pub distance_m: f64,
    /// Distance over time, interventions' set-backs excluded.
    pub mean_speed_mps: f64,
    /// Mean of the measured roughness samples during the lap.
    pub mean_roughness: f64,
    pub roughness_samples: usize,
    /// Driving time (s) during which the true roughness under the robot exceeded the budget.
    pub over_budget_s: f64,
    /// How often the old rule ([`TakeOverRule::Sweep`]) would have taken over on this very drive:
    /// the times its condition (the current arc's footprint meets a lethal point) came on after
    /// being off. Under `sweep` it counts that rule's own take-overs for collisions.
    pub sweep_alarms: usize,
}

impl LapStats {
    /// The share of the lap's driving time spent over the roughness budget (0 to 1).
    pub fn over_budget_share(&self) -> f64 {
        if self.duration_s > 0.0 {
            self.over_budget_s / self.duration_s
        } else {
            0.0
        }
    }
}

/// The vehicle as the judge sees it at a control step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleNow {
    pub position: [f64; 2],
    pub yaw: f64,
    /// Speed (m/s), negative when reversing.
    pub speed_mps: f64,
    pub yaw_rate_rps: f64,
    /// The steering actuator (angle, or yaw rate for a skid-steer or legged base) and the
    /// sideways speed actuator, for the escape manoeuvres of [`TakeOverRule::Imminent`].
    pub steer: f64,
    pub lateral_mps: f64,
}

impl VehicleNow {
    /// A vehicle driving straight with its steering centred.
    pub fn straight(position: [f64; 2], yaw: f64, speed_mps: f64) -> VehicleNow {
        VehicleNow { position, yaw, speed_mps, ..VehicleNow::default() }
    }
}

/// What the judge tells the driving loop after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    Continue,
    /// The safety driver took over: put the vehicle at this pose, stopped.
    Intervene {
        position: [f64; 2],
        yaw: f64,
    },
}

/// Counts laps, interventions and undesirable behaviours along a course.
pub struct Judge {
    config: JudgeConfig,
    course: Course,
    footprint_m: [f64; 4],
    /// The vehicle's true kinematics and actuators, for the escape manoeuvres.
    vehicle: MotionModel,
    /// The tolerated roughness: time above it counts as over budget.
    budget: f64,
    /// Unwrapped arc length of the vehicle's course position.
    progress: f64,
    start_progress: f64,
    last_time_s: Option<f64>,
    last_position: Option<[f64; 2]>,
    rough_since: Option<f64>,
    counted_this_episode: bool,
    /// The lethal point of the last take-over for a coming collision.
    last_hit: Option<[f64; 2]>,
    /// Whether the old rule's condition held at the last step (for [`LapStats::sweep_alarms`]).
    sweep_alarm_on: bool,
    current: LapStats,
    roughness_sum: f64,
    laps: Vec<LapStats>,
}

impl Judge {
    /// A judge of the vehicle `vehicle` (its true kinematics and actuator lags) with footprint
    /// `footprint_m`, starting at `start` on `course`. No time counts as over budget until
    /// [`Judge::with_budget`] sets the tolerated roughness.
    pub fn new(
        config: JudgeConfig,
        course: Course,
        footprint_m: [f64; 4],
        vehicle: MotionModel,
        start: [f64; 2],
    ) -> Result<Judge> {
        config.validate()?;
        vehicle.validate()?;
        let (progress, _) = course.project_near(start, 0.0, 0.0, course.length_m());
        Ok(Judge {
            config,
            course,
            footprint_m,
            vehicle,
            budget: f64::INFINITY,
            progress,
            start_progress: progress,
            last_time_s: None,
            last_position: None,
            rough_since: None,
            counted_this_episode: false,
            last_hit: None,
            sweep_alarm_on: false,
            current: LapStats::default(),
            roughness_sum: 0.0,
            laps: vec![],
        })
    }

    /// Time whose true roughness exceeds `r_max` counts as over budget.
    pub fn with_budget(mut self, r_max: f64) -> Judge {
        self.budget = r_max;
        self
    }

    pub fn course(&self) -> &Course {
        &self.course
    }

    /// Completed laps.
    pub fn laps(&self) -> &[LapStats] {
        &self.laps
    }

    /// The lethal point the swept footprint reached at the last intervention, or None when the
    /// last one was a take-over of a stuck vehicle (for the benchmark's list of what was hit).
    pub fn last_hit(&self) -> Option<[f64; 2]> {
        self.last_hit
    }

    /// Unwrapped arc length driven along the course since the start.
    pub fn progress_m(&self) -> f64 {
        self.progress - self.start_progress
    }

    /// The next waypoint, as the paper's course gives them: the course is cut into the whole
    /// number of stretches nearest to `spacing_m` (from the start), and the target is the first
    /// cut more than `reached_m` of course ahead of the vehicle (one it has come that close to
    /// counts as reached).
    pub fn next_waypoint(&self, spacing_m: f64, reached_m: f64) -> [f64; 2] {
        let length = self.course.length_m();
        let stretch = length / (length / spacing_m.max(1e-3)).round().max(1.0);
        let ahead = self.progress - self.start_progress + reached_m;
        let k = (ahead / stretch).floor() + 1.0;
        self.course.pose_at(self.start_progress + k * stretch).0
    }

    /// A measured roughness sample (from the vehicle's own IMU) for the lap's average.
    pub fn record_roughness(&mut self, roughness: f64) {
        if roughness.is_finite() {
            self.roughness_sum += roughness;
            self.current.roughness_samples += 1;
        }
    }

    /// One control step: the vehicle as it is at `time_s`.
    pub fn step(&mut self, truth: &dyn GroundTruth, time_s: f64, now: &VehicleNow) -> Verdict {
        let (position, yaw, speed_mps) = (now.position, now.yaw, now.speed_mps);
        let dt = self.last_time_s.map_or(0.0, |t| (time_s - t).max(0.0));
        self.last_time_s = Some(time_s);
        self.current.duration_s += dt;
        if truth.roughness(position[0], position[1], speed_mps.abs()) > self.budget {
            self.current.over_budget_s += dt;
        }
        if let Some(last) = self.last_position {
            self.current.distance_m += (position[0] - last[0]).hypot(position[1] - last[1]);
        }
        self.last_position = Some(position);
        let (s, _) = self.course.project_near(position, self.progress, 5.0, 20.0);
        self.progress = s.max(self.progress);
        self.undesirable(truth, time_s, position, yaw, speed_mps.abs());
        // The old rule is watched under either rule, so one run gives both counts side by side.
        let swept = self.swept_arc_hit(truth, position, yaw, speed_mps, now.yaw_rate_rps);
        if swept.is_some() && !self.sweep_alarm_on {
            self.current.sweep_alarms += 1;
        }
        self.sweep_alarm_on = swept.is_some();
        let hit = match self.config.rule {
            TakeOverRule::Sweep => swept,
            TakeOverRule::Imminent => self.unavoidable_hit(truth, now),
        };
        let verdict = match hit {
            Some(point) => {
                self.last_hit = Some(point);
                self.intervene(truth, position, yaw)
            }
            None => Verdict::Continue,
        };
        if self.progress - self.start_progress >= self.course.length_m() * (self.laps.len() + 1) as f64 {
            self.close_lap();
        }
        verdict
    }

    fn close_lap(&mut self) {
        let mut lap = self.current;
        lap.mean_speed_mps = if lap.duration_s > 0.0 { lap.distance_m / lap.duration_s } else { 0.0 };
        lap.mean_roughness =
            if lap.roughness_samples > 0 { self.roughness_sum / lap.roughness_samples as f64 } else { f64::NAN };
        self.laps.push(lap);
        self.current = LapStats::default();
        self.roughness_sum = 0.0;
    }

    fn undesirable(&mut self, truth: &dyn GroundTruth, time_s: f64, p: [f64; 2], yaw: f64, speed: f64) {
        let c = &self.config;
        let here = truth.roughness(p[0], p[1], speed);
        let mut better_aside = false;
        if here > c.roughness_threshold {
            let (nx, ny) = (-yaw.sin(), yaw.cos());
            let mut d = c.lateral_step_m;
            'search: while d <= c.lateral_search_m + 1e-9 {
                for side in [1.0, -1.0] {
                    let q = [p[0] + side * d * nx, p[1] + side * d * ny];
                    if !truth.is_lethal(q[0], q[1]) && truth.roughness(q[0], q[1], speed) < 0.5 * here {
                        better_aside = true;
                        break 'search;
                    }
                }
                d += c.lateral_step_m;
            }
        }
        if better_aside {
            let since = *self.rough_since.get_or_insert(time_s);
            if time_s - since > c.min_duration_s && !self.counted_this_episode {
                self.current.undesirable += 1;
                self.counted_this_episode = true;
            }
        } else {
            self.rough_since = None;
            self.counted_this_episode = false;
        }
    }

    /// [`TakeOverRule::Sweep`]: the first lethal point the footprint meets swept along the
    /// current arc for `time_to_collision_s` at the present speed (at least `min_lookahead_m`).
    fn swept_arc_hit(
        &self,
        truth: &dyn GroundTruth,
        p: [f64; 2],
        yaw: f64,
        speed: f64,
        yaw_rate: f64,
    ) -> Option<[f64; 2]> {
        let c = &self.config;
        let reach = (speed.abs() * c.time_to_collision_s).max(c.min_lookahead_m);
        // The footprint swept along the current arc, every 0.25 m, forwards or backwards.
        let direction = if speed < 0.0 { -1.0 } else { 1.0 };
        let curvature = if speed.abs() > 0.1 { yaw_rate / speed.abs() } else { 0.0 };
        let steps = (reach / 0.25).ceil() as usize;
        let (mut q, mut heading) = (p, yaw);
        for _ in 0..=steps {
            if let Some(hit) = footprint_hit(truth, q, heading, self.footprint_m) {
                return Some(hit);
            }
            q = [q[0] + direction * 0.25 * heading.cos(), q[1] + direction * 0.25 * heading.sin()];
            heading += direction * 0.25 * curvature;
        }
        None
    }

    /// [`TakeOverRule::Imminent`]: `None` while some manoeuvre the vehicle could start after the
    /// driver's reaction time keeps its footprint clear until it could have stopped; else the
    /// lethal point the vehicle meets on its present course (or on the first manoeuvre tried).
    fn unavoidable_hit(&self, truth: &dyn GroundTruth, now: &VehicleNow) -> Option<[f64; 2]> {
        let c = &self.config;
        let model = &self.vehicle;
        let dt = c.escape_step_s;
        let footprint = self.footprint_m;
        let hits = |s: &PlannerState| footprint_hit(truth, [s.x as f64, s.y as f64], s.yaw as f64, footprint);
        let mut state = PlannerState {
            x: now.position[0] as f32,
            y: now.position[1] as f32,
            yaw: now.yaw as f32,
            speed: now.speed_mps as f32,
            steer: now.steer as f32,
            lateral: now.lateral_mps as f32,
        };
        if let Some(hit) = hits(&state) {
            return Some(hit);
        }
        // The reaction time: what the actuators do now, they keep doing.
        let held: Control = [state.speed, state.steer, state.lateral];
        let reaction_steps = (c.reaction_s / dt).round() as usize;
        for _ in 0..reaction_steps {
            model.step(&mut state, &held, dt);
            if let Some(hit) = hits(&state) {
                return Some(hit);
            }
        }
        // Each manoeuvre runs until the vehicle could have stopped from here at its acceleration
        // limit (the speed lag twice more for the actuator's approach), and at least a second or
        // `min_lookahead_m` of travel.
        let speed = (state.speed as f64).abs();
        let horizon_s =
            (speed / model.max_accel_mps2 + 2.0 * model.speed_lag_s).max(1.0).max(c.min_lookahead_m / speed.max(1e-3));
        let steps = (horizon_s / dt).ceil() as usize;
        let bound = model.control_bounds()[1];
        // The present course first (the actuators held on), braking on it second, then the
        // steering targets from full left to full right, each at the present speed and braking.
        let mut manoeuvres: Vec<Control> = vec![held, [0.0, held[1], 0.0]];
        for k in 0..c.escape_steers {
            let steer = bound[0] + (bound[1] - bound[0]) * k as f32 / (c.escape_steers - 1) as f32;
            manoeuvres.push([held[0], steer, held[2]]);
            manoeuvres.push([0.0, steer, 0.0]);
        }
        let mut first_hit = None;
        for u in &manoeuvres {
            let mut s = state;
            let mut hit = None;
            for _ in 0..steps {
                model.step(&mut s, u, dt);
                hit = hits(&s);
                if hit.is_some() || (u[0] == 0.0 && s.speed.abs() < 0.05) {
                    break;
                }
            }
            match hit {
                None => return None,
                Some(point) => {
                    first_hit.get_or_insert(point);
                }
            }
        }
        first_hit
    }

    /// The safety driver takes over for another reason (the vehicle is stuck): one intervention,
    /// and a restart on the course past the vehicle's position.
    pub fn take_over(&mut self, truth: &dyn GroundTruth) -> Verdict {
        let (p, yaw) = self.course.pose_at(self.progress);
        let at = self.last_position.unwrap_or(p);
        self.last_hit = None;
        self.intervene(truth, at, yaw)
    }

    fn intervene(&mut self, truth: &dyn GroundTruth, p: [f64; 2], yaw: f64) -> Verdict {
        let c = &self.config;
        self.current.interventions += 1;
        self.sweep_alarm_on = false;
        self.rough_since = None;
        self.counted_this_episode = false;
        match self.course.clear_pose_after(truth, self.progress + 1.0, self.footprint_m, c.restart_clearance_m) {
            Some((s, position, yaw)) => {
                // The set-back is not driving: it adds course progress but neither time nor distance.
                self.progress = s;
                self.last_position = Some(position);
                Verdict::Intervene { position, yaw }
            }
            None => Verdict::Intervene { position: p, yaw },
        }
    }
}

/// Kendall's τ-b between two rankings (ties allowed, as scipy's `kendalltau`); `None` when
/// fewer than two items, or when either side is constant.
pub fn kendall_tau(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let (mut concordant, mut discordant, mut ties_a, mut ties_b) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..a.len() {
        for j in i + 1..a.len() {
            let (da, db) = (a[i] - a[j], b[i] - b[j]);
            if da == 0.0 && db == 0.0 {
                continue;
            } else if da == 0.0 {
                ties_a += 1.0;
            } else if db == 0.0 {
                ties_b += 1.0;
            } else if (da > 0.0) == (db > 0.0) {
                concordant += 1.0;
            } else {
                discordant += 1.0;
            }
        }
    }
    let denominator: f64 = (concordant + discordant + ties_a) * (concordant + discordant + ties_b);
    if denominator <= 0.0 {
        return None;
    }
    Some((concordant - discordant) / denominator.sqrt())
}

/// Spearman's ρ: Pearson's correlation of the two sides' ranks, ties sharing their average
/// rank (as scipy's `spearmanr`); `None` when fewer than two items, or when either side is
/// constant.
pub fn spearman_rho(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let ranks = |v: &[f64]| -> Vec<f64> {
        let mut order: Vec<usize> = (0..v.len()).collect();
        order.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        let mut start = 0;
        while start < order.len() {
            let mut end = start + 1;
            while end < order.len() && v[order[end]] == v[order[start]] {
                end += 1;
            }
            // Ranks start .. end − 1 (1-based: start + 1 ..= end) share their mean.
            let shared = (start + 1 + end) as f64 / 2.0;
            order[start..end].iter().for_each(|&i| r[i] = shared);
            start = end;
        }
        r
    };
    let (ra, rb) = (ranks(a), ranks(b));
    let mean = (a.len() + 1) as f64 / 2.0;
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        ab += (x - mean) * (y - mean);
        aa += (x - mean) * (x - mean);
        bb += (y - mean) * (y - mean);
    }
    (aa > 0.0 && bb > 0.0).then(|| ab / (aa * bb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_rho_is_the_correlation_of_average_ranks() {
        // Ranks with ties, by hand: a → [1, 4.5, 4.5, 6, 3, 2], b → [2, 5, 3.5, 6, 3.5, 1];
        // Σ deviations' products 15.25, each side's Σ squares 17.
        let rho = spearman_rho(&[0.1, 0.4, 0.4, 0.9, 0.3, 0.2], &[1.0, 3.0, 2.0, 8.0, 2.0, 0.5]).unwrap();
        assert!((rho - 15.25 / 17.0).abs() < 1e-12, "{rho}");
        assert_eq!(spearman_rho(&[1.0, 2.0, 3.0, 4.0], &[40.0, 30.0, 20.0, 10.0]), Some(-1.0));
        assert_eq!(spearman_rho(&[1.0, 2.0, 3.0], &[0.1, 0.5, 0.9]), Some(1.0));
        assert_eq!(spearman_rho(&[1.0, 1.0], &[0.0, 2.0]), None);
        assert_eq!(spearman_rho(&[1.0], &[2.0]), None);
    }

    #[test]
    fn kendall_tau_matches_hand_counts() {
        // One swapped pair of six: (5 − 1) / 6.
        assert!((kendall_tau(&[1.0, 2.0, 3.0, 4.0], &[1.0, 3.0, 2.0, 4.0]).unwrap() - 4.0 / 6.0).abs() < 1e-12);
        assert_eq!(kendall_tau(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]), Some(-1.0));
        // With a tie in b: scipy.stats.kendalltau([1, 2, 3, 4], [1, 2, 2, 3]) = 0.9128709291752769.
        assert!(
            (kendall_tau(&[1.0, 2.0, 3.0, 4.0], &[1.0, 2.0, 2.0, 3.0]).unwrap() - 0.9128709291752769).abs() < 1e-12
        );
        assert_eq!(kendall_tau(&[1.0, 1.0], &[1.0, 2.0]), None);
    }

    /// A world with a lethal disc at (20, 0) and a rough strip y ∈ [−1, 1] for x ∈ [40, 60].
    struct Toy;
    impl GroundTruth for Toy {
        fn is_lethal(&self, x: f64, y: f64) -> bool {
            (x - 20.0).hypot(y) < 1.0
        }
        fn roughness(&self, x: f64, y: f64, speed: f64) -> f64 {
            if (40.0..60.0).contains(&x) && y.abs() <= 1.0 {
                0.2 * speed
            } else {
                0.05 * speed
            }
        }
    }

    /// An ATV-like vehicle: 2 m wheelbase, 0.5 rad of steering, 3 m/s² and the plant's lags.
    fn atv() -> MotionModel {
        MotionModel {
            kind: crate::motion::MotionKind::Ackermann,
            wheelbase_m: 2.0,
            max_steer_rad: 0.5,
            max_yaw_rate_rps: 1.5,
            max_speed_mps: 10.0,
            max_reverse_mps: 0.0,
            max_lateral_mps: 0.0,
            max_accel_mps2: 3.0,
            speed_lag_s: 0.5,
            steer_lag_s: 0.2,
        }
    }

    fn judge(config: JudgeConfig, footprint_m: [f64; 4], start: [f64; 2]) -> Judge {
        Judge::new(config, square(), footprint_m, atv(), start).unwrap()
    }

    fn straight(x: f64, y: f64, speed: f64) -> VehicleNow {
        VehicleNow::straight([x, y], 0.0, speed)
    }

    fn square() -> Course {
        // 100 m × 20 m rectangle, counter-clockwise from the origin along +x.
        let mut pts = vec![];
        for i in 0..100 {
            pts.push([i as f64, 0.0]);
        }
        for j in 0..20 {
            pts.push([100.0, j as f64]);
        }
        for i in (1..=100).rev() {
            pts.push([i as f64, 20.0]);
        }
        for j in (1..=20).rev() {
            pts.push([0.0, j as f64]);
        }
        Course::new(pts).unwrap()
    }

    #[test]
    fn course_poses_and_local_projection() {
        let c = square();
        assert!((c.length_m() - 240.0).abs() < 1e-9);
        let (p, yaw) = c.pose_at(105.0);
        assert!(
            (p[0] - 100.0).abs() < 1e-9
                && (p[1] - 5.0).abs() < 1e-9
                && (yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9
        );
        let (s, d) = c.project_near([50.0, 1.0], 45.0, 5.0, 20.0);
        assert!((s - 50.0).abs() < 0.3 && (d - 1.0).abs() < 0.05, "{s} {d}");
    }

    #[test]
    fn waypoints_cut_the_course_into_whole_stretches_and_advance_when_reached() {
        // 240 m at a 50 m spacing: five stretches of 48 m, the first cut at (48, 0).
        let mut judge = judge(JudgeConfig::default(), [-0.5, 1.5, -0.5, 0.5], [0.0, 0.0]);
        assert_eq!(judge.next_waypoint(50.0, 5.0), [48.0, 0.0]);
        for k in 0..=44 {
            judge.step(&Toy, k as f64 * 0.1, &straight(k as f64, -3.0, 1.0));
        }
        // 44 m along: within 5 m of the cut, so the next one (96 m) is the target.
        assert_eq!(judge.next_waypoint(50.0, 5.0), [96.0, 0.0]);
        assert_eq!(judge.next_waypoint(50.0, 3.0), [48.0, 0.0]);
        // The cut past the corner: 144 m is 100 m along x, 20 m up, and 24 m back.
        for k in 45..=92 {
            judge.step(&Toy, k as f64 * 0.1, &straight(k as f64, 0.0, 1.0));
        }
        let w = judge.next_waypoint(50.0, 5.0);
        assert!((w[0] - 76.0).abs() < 1e-9 && (w[1] - 20.0).abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn the_sweeping_safety_driver_stops_before_the_disc_and_restarts_past_it() {
        let sweep = JudgeConfig { rule: TakeOverRule::Sweep, ..JudgeConfig::default() };
        let mut judge = judge(sweep, [-0.5, 1.5, -0.5, 0.5], [0.0, 0.0]);
        let mut verdicts = vec![];
        for k in 0..40 {
            let x = k as f64 * 0.5;
            match judge.step(&Toy, k as f64 * 0.1, &straight(x, 0.0, 5.0)) {
                Verdict::Continue => {}
                v => {
                    verdicts.push((x, v));
                    break;
                }
            }
        }
        // The front, x + 1.5, swept 5 m/s · 1 s ahead, reaches the disc (x ≥ 19 − 6.5).
        let (x, v) = verdicts[0];
        assert!((12.5..=13.0).contains(&x), "intervened at x = {x}");
        let Verdict::Intervene { position, .. } = v else { unreachable!() };
        // Restart with the footprint behind at least 0.5 m past the disc's edge at 21, plus 4 m clear.
        assert!(position[0] >= 21.5 && position[0] < 23.0, "restarted at {position:?}");
        assert_eq!(judge.laps().len(), 0);
        // What it saved the vehicle from: a point of the disc (radius 1 about (20, 0)).
        let hit = judge.last_hit().expect("a collision take-over names its lethal point");
        assert!((hit[0] - 20.0).hypot(hit[1]) < 1.0, "{hit:?}");
        // A take-over of a stuck vehicle names none.
        judge.take_over(&Toy);
        assert_eq!(judge.last_hit(), None);
    }

    /// Drives the ATV model at 5 m/s from the origin along +x towards the disc at (20, 0),
    /// turning to full left lock from `turn_at_x` on (never, if None), and returns the x of the
    /// first take-over, if any, whether the footprint ever touched the disc, and the old rule's
    /// alarms on the way.
    fn drive_at_the_disc(rule: TakeOverRule, turn_at_x: Option<f64>) -> (Option<f64>, bool, usize) {
        let config = JudgeConfig { rule, ..JudgeConfig::default() };
        let footprint = [-0.5, 1.5, -0.5, 0.5];
        let mut judge = judge(config, footprint, [0.0, 0.0]);
        let model = atv();
        let mut s = PlannerState { speed: 5.0, ..PlannerState::default() };
        let mut touched = false;
        for k in 0..60 {
            let steer = if turn_at_x.is_some_and(|x| s.x as f64 >= x) { 0.5 } else { 0.0 };
            let before = s.yaw;
            model.step(&mut s, &[5.0, steer, 0.0], 0.1);
            touched |= footprint_hits(&Toy, [s.x as f64, s.y as f64], s.yaw as f64, footprint);
            let now = VehicleNow {
                position: [s.x as f64, s.y as f64],
                yaw: s.yaw as f64,
                speed_mps: s.speed as f64,
                yaw_rate_rps: (s.yaw - before) as f64 / 0.1,
                steer: s.steer as f64,
                lateral_mps: 0.0,
            };
            if let Verdict::Intervene { .. } = judge.step(&Toy, k as f64 * 0.1, &now) {
                return (Some(s.x as f64), touched, judge.current.sweep_alarms);
            }
        }
        (None, touched, judge.current.sweep_alarms)
    }

    #[test]
    fn the_imminent_rule_lets_a_late_swerve_pass_and_still_stops_a_vehicle_that_keeps_on() {
        // Straight on: the footprint's front (x + 1.5) would touch the disc at x = 17.5. Both
        // rules take over before that; the imminent one later, when no swerve and no braking
        // after 0.3 s would still miss it (a 1.5 m side step on a 3.7 m turning circle, or
        // 4.2 m of braking from 5 m/s at 3 m/s², behind a 0.3 s reaction and the actuator lags).
        let (sweep, touched, alarms) = drive_at_the_disc(TakeOverRule::Sweep, None);
        assert!(!touched);
        assert_eq!(alarms, 1, "under sweep, its one take-over is its one alarm");
        let (imminent, touched, alarms) = drive_at_the_disc(TakeOverRule::Imminent, None);
        assert!(!touched, "the imminent rule let the vehicle touch the disc");
        assert_eq!(alarms, 1, "the old rule's condition came on once on the way in");
        let (sweep, imminent) = (sweep.unwrap(), imminent.expect("driving on into the disc is taken over"));
        assert!((12.0..=13.0).contains(&sweep), "sweep took over at x = {sweep}");
        assert!(imminent > sweep + 0.5 && imminent < 17.5 - 1.5, "imminent took over at x = {imminent}");
        // Turning away at full lock from x = 13, past where the sweep saw the disc dead
        // ahead: the vehicle passes it, so the imminent rule leaves it alone, while the old
        // rule, watched on the same drive, would have taken over once.
        let (sweep_turning, touched, _) = drive_at_the_disc(TakeOverRule::Sweep, Some(13.0));
        assert!(sweep_turning.is_some() && !touched, "{sweep_turning:?} {touched}");
        let (imminent, touched, alarms) = drive_at_the_disc(TakeOverRule::Imminent, Some(13.0));
        assert_eq!(imminent, None);
        assert!(!touched);
        assert_eq!(alarms, 1);
        // Turning away too late is taken over, before contact.
        let (late, touched, _) = drive_at_the_disc(TakeOverRule::Imminent, Some(16.0));
        assert!(late.is_some() && !touched, "{late:?}");
    }

    #[test]
    fn rough_driving_with_a_smooth_side_counts_once_per_episode_and_time_over_budget_is_timed() {
        let mut judge = judge(JudgeConfig::default(), [-0.5, 1.5, -0.5, 0.5], [30.0, 0.0]).with_budget(0.5);
        // 4 m/s along the strip: roughness 0.8 > 0.5, while 0.2 lies 1.5 m aside; 20 m take 5 s.
        let mut t = 0.0;
        for k in 0..=100 {
            judge.step(&Toy, t, &straight(30.0 + k as f64 * 0.4, 0.0, 4.0));
            t += 0.1;
        }
        // Slowly over the same strip (0.2 · 2 = 0.4 < 0.5): nothing.
        for k in 0..=100 {
            judge.step(&Toy, t, &straight(40.0 + k as f64 * 0.2, 0.0, 2.0));
            t += 0.1;
        }
        assert_eq!(judge.current.undesirable, 1);
        // Over budget (0.8 > 0.5) from x = 40 to 60 at 4 m/s: steps k = 26..75 end on the
        // strip, 50 steps of 0.1 s; the slow pass never is (0.4).
        assert!((judge.current.over_budget_s - 5.0).abs() < 1e-9, "{}", judge.current.over_budget_s);
        assert!((judge.current.duration_s - 20.1).abs() < 1e-9, "{}", judge.current.duration_s);
        assert!((judge.current.over_budget_share() - 5.0 / 20.1).abs() < 1e-12);
    }

    #[test]
    fn laps_close_with_their_averages() {
        let course = square();
        let mut judge = Judge::new(JudgeConfig::default(), course.clone(), [-0.5, 0.5, -0.5, 0.5], atv(), [50.0, 10.0])
            .unwrap()
            .with_budget(0.2);
        let mut t = 0.0;
        let mut s = 60.0;
        // Two laps along the course at 2 m/s in 0.1 s steps.
        while judge.laps().len() < 2 && t < 400.0 {
            let (p, yaw) = course.pose_at(s);
            judge.record_roughness(0.3);
            let _ = judge.step(&NoLethal, t, &VehicleNow::straight(p, yaw, 2.0));
            s += 0.2;
            t += 0.1;
        }
        assert_eq!(judge.laps().len(), 2);
        let lap = judge.laps()[1];
        assert!((lap.mean_speed_mps - 2.0).abs() < 0.05, "{}", lap.mean_speed_mps);
        assert!((lap.duration_s - 120.0).abs() < 1.0, "{}", lap.duration_s);
        assert!((lap.mean_roughness - 0.3).abs() < 1e-12);
        assert_eq!(lap.interventions, 0);
        // The truth is 0.1 everywhere, under the budget of 0.2.
        assert_eq!(lap.over_budget_s, 0.0);
    }

    struct NoLethal;
    impl GroundTruth for NoLethal {
        fn is_lethal(&self, _: f64, _: f64) -> bool {
            false
        }
        fn roughness(&self, _: f64, _: f64, _: f64) -> f64 {
            0.1
        }
    }
}
