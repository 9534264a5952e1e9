//! Model-predictive path integral control (Williams et al.): sample noisy
//! control sequences around a nominal one, roll each out through the vehicle
//! model on the map, and move the nominal towards the exponentially weighted
//! average of the samples.
//!
//! Per step, a rollout pays for: the mean cost under its footprint points at its
//! speed, per metre driven (so standing still costs no terrain, and a slow
//! crossing of rough ground costs less than a fast one when the map says so); the square of its speed above the lowest speed limit under the
//! footprint (or the limit under its origin, [`MppiConfig::speed_limit_at`]); a lethal penalty for any footprint point on a lethal cell (a hard
//! constraint in effect: such samples get no weight while any sample avoids
//! them); its distance to the target (progress); and the change of its controls
//! (smoothness). The final state pays its distance to the target once more.
//!
//! Deterministic: sample `k` of iteration `n` draws its noise from its own
//! stream seeded by `(seed, n, k)`, and the weighted average is summed in a
//! fixed order over fixed-size chunks, so any thread count gives the same bits.

use crate::error::{config_error, non_negative, positive, Result};
use crate::motion::{Control, Lanes, MotionModel, PlannerState, StepConstants};
use crate::nav_map::NavMap;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostWeights {
    /// Per metre driven, times the mean map cost under the footprint at the sampled speed.
    pub terrain: f64,
    /// Per step, times (speed − lowest speed limit under the footprint)², when positive.
    pub speed_limit: f64,
    /// Per step, times the distance to the target (m).
    pub progress: f64,
    /// Once, times the final distance to the target (m).
    pub terminal_progress: f64,
    /// Per step with any footprint point on a lethal cell.
    pub lethal: f64,
    /// Per step, times the squared change of each control channel (speed, steer, lateral).
    pub smoothness: [f64; 3],
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights {
            terrain: 30.0,
            speed_limit: 10.0,
            progress: 1.0,
            terminal_progress: 5.0,
            lethal: 10_000.0,
            smoothness: [0.5, 5.0, 0.5],
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiConfig {
    /// Rollouts per iteration.
    pub samples: usize,
    /// Steps per rollout.
    pub horizon_steps: usize,
    /// Step length (s).
    pub dt_s: f64,
    /// Temperature, as a fraction of the spread between the best and the median rollout cost:
    /// small values follow the best rollouts, large ones average more of them.
    pub temperature: f64,
    /// Standard deviation of the noise on speed (m/s), steer (rad, or rad/s) and lateral speed (m/s).
    pub noise: [f64; 3],
    /// Correlation of each sample's noise from one step to the next (AR(1), in [0, 1)): 0 is
    /// white noise, which the actuator lags mostly average away; 0.8 explores whole manoeuvres.
    pub noise_correlation: f64,
    /// Footprint rectangle in the robot frame: `[x_min, x_max, y_min, y_max]` (m).
    pub footprint_m: [f64; 4],
    /// Footprint points costed per step: a grid of this many points along x and along y,
    /// spanning the rectangle. `[1, 1]` costs its centre only (a point robot).
    pub footprint_points: [usize; 2],
    pub weights: CostWeights,
    /// Samples after the nominal that drive fixed arcs instead of noise: constant steering
    /// spread evenly over the limits, at `primitive_speed_fraction` of the top speed. They let
    /// the planner find a way around an obstacle from a standstill, where noise about a
    /// stopped nominal rarely does.
    pub primitive_samples: usize,
    pub primitive_speed_fraction: f64,
    /// Where a rollout reads its speed limit: the slowest of its footprint points (`footprint`,
    /// the cautious reading of an estimated map), or the cell under the robot's origin
    /// (`origin`: where the judge measures the roughness a speed causes).
    pub speed_limit_at: SpeedLimitAt,
    pub seed: u64,
}

/// Where a rollout reads the speed limit of the map ([`MppiConfig::speed_limit_at`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedLimitAt {
    Footprint,
    Origin,
}

impl Default for MppiConfig {
    fn default() -> Self {
        MppiConfig {
            samples: 1024,
            horizon_steps: 40,
            dt_s: 0.1,
            temperature: 0.1,
            noise: [1.0, 0.3, 0.3],
            noise_correlation: 0.8,
            footprint_m: [-0.5, 2.5, -0.8, 0.8],
            footprint_points: [4, 3],
            weights: CostWeights::default(),
            primitive_samples: 8,
            primitive_speed_fraction: 0.3,
            speed_limit_at: SpeedLimitAt::Footprint,
            seed: 0,
        }
    }
}

/// The most rollout steps (samples × horizon) one MPPI iteration may hold: 4,096 × 75 is 307,200.
pub const MAX_ROLLOUT_STEPS: usize = 1 << 24;

impl MppiConfig {
    pub fn validate(&self) -> Result<()> {
        if self.samples < 2 {
            return Err(config_error("mppi.samples", "need at least 2 rollouts"));
        }
        if self.horizon_steps == 0 {
            return Err(config_error("mppi.horizon_steps", "must be at least 1"));
        }
        if self.samples.saturating_mul(self.horizon_steps) > MAX_ROLLOUT_STEPS {
            return Err(config_error(
                "mppi.samples",
                format!("samples × horizon_steps may be at most {MAX_ROLLOUT_STEPS} (the rollouts are kept in memory)"),
            ));
        }
        positive("mppi.dt_s", self.dt_s)?;
        positive("mppi.temperature", self.temperature)?;
        if !(0.0..1.0).contains(&self.noise_correlation) {
            return Err(config_error("mppi.noise_correlation", "must lie in [0, 1)"));
        }
        for (i, &n) in self.noise.iter().enumerate() {
            non_negative(&format!("mppi.noise[{i}]"), n)?;
        }
        let [x0, x1, y0, y1] = self.footprint_m;
        if !(x1 >= x0 && y1 >= y0 && [x0, x1, y0, y1].iter().all(|v| v.is_finite())) {
            return Err(config_error("mppi.footprint_m", "need x_min ≤ x_max and y_min ≤ y_max"));
        }
        if self.primitive_samples >= self.samples {
            return Err(config_error("mppi.primitive_samples", "must be fewer than mppi.samples"));
        }
        if !(0.0..=1.0).contains(&self.primitive_speed_fraction) {
            return Err(config_error("mppi.primitive_speed_fraction", "must lie in [0, 1]"));
        }
        if self.footprint_points.contains(&0) {
            return Err(config_error("mppi.footprint_points", "at least one point along each axis"));
        }
        let w = &self.weights;
        for (f, v) in [
            ("mppi.weights.terrain", w.terrain),
            ("mppi.weights.speed_limit", w.speed_limit),
            ("mppi.weights.progress", w.progress),
            ("mppi.weights.terminal_progress", w.terminal_progress),
            ("mppi.weights.lethal", w.lethal),
            ("mppi.weights.smoothness[0]", w.smoothness[0]),
            ("mppi.weights.smoothness[1]", w.smoothness[1]),
            ("mppi.weights.smoothness[2]", w.smoothness[2]),
        ] {
            non_negative(f, v)?;
        }
        Ok(())
    }

    /// The footprint points in the robot frame.
    pub fn footprint_points_m(&self) -> Vec<[f32; 2]> {
        let [x0, x1, y0, y1] = self.footprint_m;
        let along = |n: usize, a: f64, b: f64, i: usize| {
            if n == 1 {
                0.5 * (a + b)
            } else {
                a + (b - a) * i as f64 / (n - 1) as f64
            }
        };
        let [nx, ny] = self.footprint_points;
        let mut points = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            for j in 0..ny {
                points.push([along(nx, x0, x1, i) as f32, along(ny, y0, y1, j) as f32]);
            }
        }
        points
    }
}

/// The outcome of one planning iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The control to apply now.
    pub control: Control,
    /// Cost of the best rollout.
    pub best_cost: f64,
    /// Fraction of the rollouts that touched a lethal cell.
    pub lethal_fraction: f64,
}

/// Equiprobable levels of the inverse-CDF noise table.
const NOISE_LEVELS: usize = 4096;

/// Standard normal noise by table lookup: level `i` of [`NOISE_LEVELS`] is Φ⁻¹((i + ½) / N), so each
/// 12-bit draw is one equiprobable quantile. It truncates at ±3.5 σ (variance 0.9985), and costs a
/// fraction of Box–Muller's logarithm, root and sine: the noise was 40 % of an iteration before.
pub(crate) fn noise_table() -> Vec<f32> {
    (0..NOISE_LEVELS).map(|i| salon_core::risk::normal_ppf((i as f64 + 0.5) / NOISE_LEVELS as f64) as f32).collect()
}

/// A small, fast generator (SplitMix64) for the rollout noise: one stream per sample, one
/// 64-bit draw per step, whose 12-bit fields index the noise table (one per control channel).
struct NoiseStream<'a> {
    state: u64,
    table: &'a [f32],
}

impl NoiseStream<'_> {
    fn mix(mut z: u64) -> u64 {
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn new(seed: u64, iteration: u64, sample: u64, table: &[f32]) -> NoiseStream<'_> {
        let state = Self::mix(seed ^ Self::mix(iteration.wrapping_add(0x9e37_79b9_7f4a_7c15) ^ Self::mix(sample)));
        NoiseStream { state, table }
    }

    /// Three independent standard normal draws.
    #[inline]
    fn normals(&mut self) -> [f32; 3] {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let bits = Self::mix(self.state);
        let mask = NOISE_LEVELS as u64 - 1;
        [
            self.table[(bits & mask) as usize],
            self.table[((bits >> 12) & mask) as usize],
            self.table[((bits >> 24) & mask) as usize],
        ]
    }
}

/// Everything a rollout reads, shared by all samples of one iteration.
struct RolloutContext<'a> {
    map: &'a NavMap,
    constants: StepConstants,
    bounds: [[f32; 2]; 3],
    /// Noise σ per channel; zero for channels the model does not use.
    noise: [f32; 3],
    correlation: f32,
    innovation: f32,
    primitives: usize,
    primitive_speed: f32,
    footprint: &'a [[f32; 2]],
    noise_table: &'a [f32],
    target: [f32; 2],
    start: PlannerState,
    previous: Control,
    weights: [f32; 5],
    dt: f32,
    smoothness: [f32; 3],
    limit_at_origin: bool,
    seed: u64,
    iteration: u64,
}

impl RolloutContext<'_> {
    fn noise_stream(&self, k: usize) -> NoiseStream<'_> {
        NoiseStream::new(self.seed, self.iteration, k as u64, self.noise_table)
    }

    /// The control of sample `k` at one step: the nominal plus its noise (none for sample 0),
    /// clamped to the model's limits. The rollout and the weighted average both draw the
    /// controls this way, from the same stream, so they need not be stored.
    #[inline]
    fn perturb(&self, k: usize, rng: &mut NoiseStream, state: &mut [f32; 3], mut u: Control) -> Control {
        let fresh = rng.normals();
        if k >= 1 && k <= self.primitives {
            // Arc `k` of `primitives`: steering from −max to +max.
            let t = if self.primitives > 1 { (k - 1) as f32 / (self.primitives - 1) as f32 } else { 0.5 };
            let steer = self.bounds[1][0] + (self.bounds[1][1] - self.bounds[1][0]) * t;
            return [self.primitive_speed, steer, 0.0];
        }
        if k != 0 {
            for c in 0..3 {
                // AR(1): ε_t = a·ε_{t−1} + √(1 − a²)·n_t keeps the variance at σ² while the
                // actuator lags would otherwise average independent noise away.
                state[c] = self.correlation * state[c] + self.innovation * fresh[c];
                u[c] += self.noise[c] * state[c];
            }
        }
        for c in 0..3 {
            // max/min rather than clamp: no NaN handling or bound check in the inner loop.
            u[c] = u[c].max(self.bounds[c][0]).min(self.bounds[c][1]);
        }
        u
    }

    /// Rolls out samples `first .. first + LANES` together (sample 0 is the nominal itself);
    /// writes the cost of each and whether it touched a lethal cell.
    fn rollout_lanes(&self, first: usize, nominal: &[Control], costs: &mut [f32], lethal_out: &mut [bool]) {
        let [w_terrain, w_limit, w_progress, w_terminal, w_lethal] = self.weights;
        let mut rngs: [NoiseStream; LANES] = std::array::from_fn(|l| self.noise_stream(first + l));
        let mut noise_state = [[0.0f32; 3]; LANES];
        let mut s = Lanes::<LANES>::splat(&self.start);
        let mut previous = [[0.0f32; LANES]; 3];
        for (c, p) in previous.iter_mut().enumerate() {
            *p = [self.previous[c]; LANES];
        }
        let mut cost = [0.0f32; LANES];
        let mut lethal_steps = [0.0f32; LANES];
        let inv_points = 1.0 / self.footprint.len() as f32;
        let mut u = [[0.0f32; LANES]; 3];
        for &nominal_u in nominal {
            for (l, (rng, state)) in rngs.iter_mut().zip(&mut noise_state).enumerate() {
                let v = self.perturb(first + l, rng, state, nominal_u);
                for c in 0..3 {
                    u[c][l] = v[c];
                }
            }
            self.constants.step_lanes(&mut s, &u);
            // Sums of the low-speed cost and of the high − low difference, blended once per step.
            let mut low = [0.0f32; LANES];
            let mut rise = [0.0f32; LANES];
            let mut limit = [f32::INFINITY; LANES];
            let mut lethal = [0.0f32; LANES];
            let cells = self.map.packed_cells();
            for p in self.footprint {
                let mut index = [0usize; LANES];
                for l in 0..LANES {
                    let px = s.x[l] + s.cs[l] * p[0] - s.sn[l] * p[1];
                    let py = s.y[l] + s.sn[l] * p[0] + s.cs[l] * p[1];
                    index[l] = self.map.index_of(px, py);
                }
                for l in 0..LANES {
                    let cell = &cells[index[l]];
                    low[l] += cell[0];
                    rise[l] += cell[1] - cell[0];
                    limit[l] = limit[l].min(cell[2]);
                    lethal[l] = lethal[l].max(cell[3]);
                }
            }
            if self.limit_at_origin {
                for l in 0..LANES {
                    limit[l] = cells[self.map.index_of(s.x[l], s.y[l])][2];
                }
            }
            for l in 0..LANES {
                let speed = s.speed[l].abs();
                let terrain = (low[l] + rise[l] * self.map.speed_blend(speed)) * inv_points * speed * self.dt;
                let excess = (speed - limit[l]).max(0.0);
                let (dx, dy) = (s.x[l] - self.target[0], s.y[l] - self.target[1]);
                let distance = (dx * dx + dy * dy).sqrt();
                let du = [u[0][l] - previous[0][l], u[1][l] - previous[1][l], u[2][l] - previous[2][l]];
                cost[l] += w_terrain * terrain
                    + w_limit * excess * excess
                    + w_progress * distance
                    + self.smoothness[0] * du[0] * du[0]
                    + self.smoothness[1] * du[1] * du[1]
                    + self.smoothness[2] * du[2] * du[2];
                lethal_steps[l] += lethal[l];
            }
            previous = u;
        }
        for l in 0..costs.len() {
            let (dx, dy) = (s.x[l] - self.target[0], s.y[l] - self.target[1]);
            costs[l] = cost[l] + w_terminal * (dx * dx + dy * dy).sqrt() + w_lethal * lethal_steps[l];
            lethal_out[l] = lethal_steps[l] > 0.0;
        }
    }
}

/// Samples whose normalised weight is below this are left out of the average: all of them
/// together move it by less than `samples × 1e-9` of the control range.
const NEGLIGIBLE_WEIGHT: f64 = 1e-9;

/// Rollouts stepped together in one lane group.
const LANES: usize = 8;

/// Samples per chunk of the parallel loops: fixed, so that the reduction order is too.
const CHUNK: usize = 64;

pub struct Mppi {
    config: MppiConfig,
    model: MotionModel,
    footprint: Vec<[f32; 2]>,
    noise_table: Vec<f32>,
    nominal: Vec<Control>,
    /// Last control sent (for the smoothness cost of the first step).
    previous: Control,
    costs: Vec<f32>,
    lethal: Vec<bool>,
    iteration: u64,
}

impl Mppi {
    pub fn new(config: MppiConfig, model: MotionModel) -> Result<Mppi> {
        config.validate()?;
        model.validate()?;
        let footprint = config.footprint_points_m();
        let (n, h) = (config.samples, config.horizon_steps);
        Ok(Mppi {
            footprint,
            noise_table: noise_table(),
            nominal: vec![[0.0; 3]; h],
            previous: [0.0; 3],
            costs: vec![0.0; n],
            lethal: vec![false; n],
            iteration: 0,
            config,
            model,
        })
    }

    pub fn config(&self) -> &MppiConfig {
        &self.config
    }

    pub fn model(&self) -> &MotionModel {
        &self.model
    }

    /// Forgets the nominal sequence (after the vehicle was moved by hand): it restarts at `speed`, straight.
    pub fn reset(&mut self, speed_mps: f32) {
        self.nominal.iter_mut().for_each(|u| *u = [speed_mps, 0.0, 0.0]);
        self.previous = [speed_mps, 0.0, 0.0];
    }

    /// The nominal control sequence.
    pub fn nominal(&self) -> &[Control] {
        &self.nominal
    }

    /// One MPPI iteration from `state` towards `target`; returns the control to apply and
    /// shifts the nominal sequence by one step.
    pub fn plan(&mut self, state: &PlannerState, map: &NavMap, target: [f64; 2]) -> Plan {
        let c = &self.config;
        let w = &c.weights;
        let context = RolloutContext {
            map,
            constants: StepConstants::new(&self.model, c.dt_s as f32),
            bounds: self.model.control_bounds(),
            noise: std::array::from_fn(|ch| if ch < self.model.channels() { c.noise[ch] as f32 } else { 0.0 }),
            correlation: c.noise_correlation as f32,
            primitives: c.primitive_samples,
            primitive_speed: (c.primitive_speed_fraction * self.model.max_speed_mps) as f32,
            innovation: (1.0 - c.noise_correlation * c.noise_correlation).sqrt() as f32,
            footprint: &self.footprint,
            noise_table: &self.noise_table,
            target: [target[0] as f32, target[1] as f32],
            start: *state,
            previous: self.previous,
            weights: [w.terrain, w.speed_limit, w.progress, w.terminal_progress, w.lethal].map(|v| v as f32),
            dt: c.dt_s as f32,
            smoothness: w.smoothness.map(|v| v as f32),
            limit_at_origin: c.speed_limit_at == SpeedLimitAt::Origin,
            seed: c.seed,
            iteration: self.iteration,
        };
        let h = c.horizon_steps;
        let nominal = &self.nominal;
        self.costs.par_chunks_mut(CHUNK).zip(self.lethal.par_chunks_mut(CHUNK)).enumerate().for_each(
            |(chunk, (costs, lethal))| {
                for (group, (costs, lethal)) in costs.chunks_mut(LANES).zip(lethal.chunks_mut(LANES)).enumerate() {
                    context.rollout_lanes(chunk * CHUNK + group * LANES, nominal, costs, lethal);
                }
            },
        );
        let weights = self.weights();
        // Weighted average of the regenerated controls, summed chunk by chunk in a fixed order:
        // f32 within a chunk (64 terms), f64 across chunks.
        let partials: Vec<Vec<[f32; 3]>> = weights
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(chunk, weights)| {
                let mut sum = vec![[0.0f32; 3]; h];
                for (i, &wk) in weights.iter().enumerate() {
                    if wk < NEGLIGIBLE_WEIGHT {
                        continue;
                    }
                    let k = chunk * CHUNK + i;
                    let mut rng = context.noise_stream(k);
                    let mut noise_state = [0.0f32; 3];
                    let wk = wk as f32;
                    for (acc, &nominal_u) in sum.iter_mut().zip(nominal) {
                        let u = context.perturb(k, &mut rng, &mut noise_state, nominal_u);
                        for ch in 0..3 {
                            acc[ch] += wk * u[ch];
                        }
                    }
                }
                sum
            })
            .collect();
        let mut average = vec![[0.0f64; 3]; h];
        for p in &partials {
            for (a, v) in average.iter_mut().zip(p) {
                for ch in 0..3 {
                    a[ch] += v[ch] as f64;
                }
            }
        }
        for (u, a) in self.nominal.iter_mut().zip(&average) {
            *u = a.map(|v| v as f32);
        }
        let control = self.nominal[0];
        self.nominal.rotate_left(1);
        if h >= 2 {
            self.nominal[h - 1] = self.nominal[h - 2];
        }
        self.previous = control;
        self.iteration += 1;
        let best_cost = self.costs.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
        let lethal_fraction = self.lethal.iter().filter(|&&l| l).count() as f64 / self.lethal.len() as f64;
        Plan { control, best_cost, lethal_fraction }
    }

    /// Normalised sample weights `exp(−(S − S_min) / λ)`, λ = temperature × (median − min).
    fn weights(&self) -> Vec<f64> {
        let min = self.costs.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
        // The median by selection: the same element a full sort would put there.
        let mut scratch = self.costs.clone();
        let middle = scratch.len() / 2;
        let median = *scratch.select_nth_unstable_by(middle, f32::total_cmp).1 as f64;
        let lambda = self.config.temperature * (median - min).max(1e-6);
        let mut w: Vec<f64> = self.costs.iter().map(|&s| (-(s as f64 - min) / lambda).exp()).collect();
        let total: f64 = w.iter().sum();
        w.iter_mut().for_each(|v| *v /= total);
        w
    }

    /// The nominal sequence rolled out from `state`: the path the planner intends.
    pub fn predicted_path(&self, state: &PlannerState) -> Vec<PlannerState> {
        let k = StepConstants::new(&self.model, self.config.dt_s as f32);
        let mut s = Lanes::<1>::splat(state);
        self.nominal
            .iter()
            .map(|u| {
                k.step(&mut s, u);
                s.lane(0)
            })
            .collect()
    }
}
