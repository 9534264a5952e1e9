//! The closed loop's settings: one TOML tree (`salon config --nav`), every constant of
//! the loop with its default. The engine's settings are the robot's, not repeated here.

use anyhow::{ensure, Context, Result};
use salon_nav::geometry::GeometryConfig;
use salon_nav::metrics::JudgeConfig;
use salon_nav::mppi::{CostWeights, MppiConfig, SpeedLimitAt};
use serde::{Deserialize, Serialize};

/// Settings of one closed-loop run. Every constant of the loop is here; all but the run's
/// identity (world, seed, laps, time limit) can be set from a TOML file (`salon demo
/// --nav-config FILE`; `salon config --nav` prints the defaults). What belongs to the robot
/// (its vehicle, planner model, codebook size, and the engine's configuration, r_max and
/// the buffer's capacity among it) is in its profile, not here.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    #[serde(skip)]
    pub world: String,
    #[serde(skip)]
    pub seed: u64,
    #[serde(skip)]
    pub laps: usize,
    /// A lap not finished in this many seconds ends the run.
    pub max_lap_s: f64,
    /// The run ends after this much driving in any case (s).
    #[serde(skip)]
    pub max_total_s: f64,
    /// Maps are rebuilt this often (s); the planner runs every `control_period_s`.
    pub map_period_s: f64,
    pub control_period_s: f64,
    /// Camera frames are described on every n-th range scan (the rest of the scans are dropped
    /// by the learned methods, as a slower perception thread would).
    pub vision_every_scans: usize,
    /// Seconds from a camera frame to its points in the map, for every method that sees (SALON,
    /// offline, semantic): the backbone's time per frame on the robot's computer (`salon bench
    /// dinov2` measures it). While a frame is in work, vision takes no other: it takes the
    /// newest frame due when it is free, and the rest of the loop goes on meanwhile. 0: a
    /// frame's points reach the map at the frame's own time (the built-in backbone takes
    /// about 10 ms).
    pub vision_latency_s: f64,
    /// The planner's target is the next waypoint of the course, as in the paper: the course is
    /// cut into stretches of about this length (m), and a waypoint counts as reached when the
    /// vehicle is within `waypoint_reached_m` of it along the course.
    pub waypoint_spacing_m: f64,
    pub waypoint_reached_m: f64,
    /// Cost speeds of the planner's map, as fractions of the top speed.
    pub cost_speed_fractions: [f64; 2],
    /// A learned cell whose low-speed cost reaches this is lethal for the planner.
    pub lethal_cost: f64,
    /// Lethal cells are inflated by half the diagonal between neighbouring footprint points
    /// plus this margin (m), so that no obstacle slips between the points.
    pub inflation_margin_m: f64,
    /// The safety driver also takes over when the vehicle has made less than `stuck_progress_m`
    /// of course progress in the last `stuck_s` seconds.
    pub stuck_progress_m: f64,
    pub stuck_s: f64,
    /// Every method's planner map is raised to at least this speed limit (m/s) on its
    /// non-lethal cells, capped at the top speed: one floor for all, stated in the table's
    /// header (0: none for all). In the loop it is also the geometry baseline's minimum speed
    /// (`geometry.min_speed_mps` is replaced by it) and the semantic baseline's.
    pub speed_floor_mps: f64,
    pub mppi: MppiConfig,
    /// The oracle: its map and its planner's objective.
    pub oracle: OracleConfig,
    pub judge: JudgeConfig,
    pub geometry: GeometryConfig,
    pub semantic: SemanticConfig,
    /// How `offline`, `semantic` and `geometry` are trained beforehand (the same worlds and drives).
    pub training: TrainingConfig,
    /// Debugging only: the odometry is the true pose (no speed scale error, gyro bias or noise:
    /// every method maps and plans in the world's frame), and the planner gets the true state
    /// (actuators included) and the plant's own lags instead of its estimate (measured speed,
    /// its own lag model of the commands) and its profile's `[planner]` model.
    pub perfect_sensing: bool,
    /// Seed of the world the prior codebook is fitted on (and of its k-means), and on whose
    /// frames the benches click the robot's `sim.click_classes`.
    pub prior_seed: u64,
    /// A person's click instead of the benches' automatic one: a frame of a prior run (PNG),
    /// the pixel (x, y) and the label's name (`salon demo --click-image FILE --pixel X,Y`).
    #[serde(skip)]
    pub click: Option<(std::path::PathBuf, [usize; 2], String)>,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig::new("offroad", 0, 5)
    }
}

impl LoopConfig {
    /// Reads the tunable part from TOML; an unknown key is refused with its name and line.
    pub fn parse_toml(text: &str, origin: &str) -> Result<LoopConfig> {
        let config: LoopConfig = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        config.mppi.validate().with_context(|| origin.to_string())?;
        config.judge.validate().with_context(|| origin.to_string())?;
        config.geometry.validate().with_context(|| origin.to_string())?;
        config.training.validate().with_context(|| origin.to_string())?;
        config.oracle.validate().with_context(|| origin.to_string())?;
        anyhow::ensure!(
            config.speed_floor_mps >= 0.0 && config.speed_floor_mps.is_finite(),
            "{origin}: speed_floor_mps must be a non-negative number"
        );
        anyhow::ensure!(
            config.map_period_s > 0.0 && config.control_period_s > 0.0,
            "{origin}: periods must be positive"
        );
        anyhow::ensure!(
            config.waypoint_spacing_m > 0.0 && config.waypoint_reached_m >= 0.0,
            "{origin}: waypoint_spacing_m must be positive and waypoint_reached_m not negative"
        );
        Ok(config)
    }

    /// The defaults, or the file's settings.
    pub fn load(path: Option<&std::path::Path>) -> Result<LoopConfig> {
        match path {
            None => Ok(LoopConfig::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
                LoopConfig::parse_toml(&text, &p.display().to_string())
            }
        }
    }

    /// The labels SALON (and `offline`) start with: the person's click of `click`, or else the
    /// benches' automatic clicks on the prior world's frames (the robot's `sim.click_classes`).
    pub fn clicks(
        &self,
        robot: &salon_pipeline::profile::Profile,
        describer: &salon_pipeline::describe::Describer,
    ) -> Result<Vec<salon_core::Label>> {
        match &self.click {
            Some((path, pixel, name)) => {
                let image = salon_io::image::read_png(path)?;
                Ok(vec![salon_pipeline::sim_source::click_on_image(describer, &image, *pixel, name)
                    .with_context(|| format!("the click on {}", path.display()))?])
            }
            None => salon_pipeline::sim_source::prior_clicks(&self.world, self.prior_seed, robot, describer),
        }
    }

    /// The geometry baseline's settings before its search, with the loop's speed floor as its
    /// minimum speed.
    pub fn geometry_base(&self) -> GeometryConfig {
        GeometryConfig { min_speed_mps: self.speed_floor_mps, ..self.geometry.clone() }
    }

    /// This configuration for another run.
    pub fn for_run(&self, world: &str, seed: u64, laps: usize) -> LoopConfig {
        LoopConfig { world: world.to_string(), seed, laps, ..self.clone() }
    }

    pub fn new(world: &str, seed: u64, laps: usize) -> LoopConfig {
        LoopConfig {
            world: world.to_string(),
            seed,
            laps,
            max_lap_s: 400.0,
            max_total_s: f64::INFINITY,
            map_period_s: 1.0,
            control_period_s: 0.1,
            vision_every_scans: 2,
            vision_latency_s: 0.0,
            waypoint_spacing_m: 50.0,
            waypoint_reached_m: 10.0,
            cost_speed_fractions: [0.3, 0.8],
            lethal_cost: 0.95,
            inflation_margin_m: 0.5,
            stuck_progress_m: 2.0,
            stuck_s: 10.0,
            speed_floor_mps: 1.0,
            mppi: MppiConfig::default(),
            oracle: OracleConfig::default(),
            judge: JudgeConfig::default(),
            geometry: GeometryConfig::default(),
            semantic: SemanticConfig::default(),
            training: TrainingConfig::default(),
            perfect_sensing: false,
            prior_seed: 1000,
            click: None,
        }
    }
}

/// The semantic baseline (for GANav): what is not learned. Its segmenter and its per-class
/// roughness lines are trained on other worlds (`crate::rivals`, `[training]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SemanticConfig {
    /// Cost and speed limit of a class the training drives did not measure often enough
    /// (`training.min_windows`), and of cells the camera has not seen.
    pub default_cost: f64,
    pub default_speed_mps: f64,
}

impl Default for SemanticConfig {
    fn default() -> Self {
        SemanticConfig { default_cost: 0.3, default_speed_mps: 3.0 }
    }
}

/// The oracle ([`crate::methods::oracle`]): the truth over a map that covers its planner's
/// reach, and an objective that asks for the fastest progress within the budget.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OracleConfig {
    /// Side of its square map (m), centred on the robot: at least twice the planner's reach at
    /// top speed (10 m/s × 4 s for the ATV) plus the footprint, so it never plans past the edge.
    pub map_length_m: f64,
    /// Its speed limits are the exact speeds at which each cell reaches R_max × (1 − margin):
    /// room for the speed actuator's lag.
    pub budget_margin: f64,
    /// Its planner's weights, in place of `[mppi.weights]`: the terrain term prices the time a
    /// cell's limit costs (its map's cost is the seconds per metre lost against top speed), and
    /// a steep price per (m/s)² over the limits holds the budget.
    pub weights: CostWeights,
    /// Where its planner reads a speed limit: `origin`, the cell under the point where the judge
    /// measures the truth (the learned methods read the slowest cell under the footprint).
    pub speed_limit_at: SpeedLimitAt,
}

impl Default for OracleConfig {
    fn default() -> Self {
        OracleConfig {
            map_length_m: 100.0,
            budget_margin: 0.0,
            speed_limit_at: SpeedLimitAt::Origin,
            weights: CostWeights { terrain: 30.0, speed_limit: 200.0, ..CostWeights::default() },
        }
    }
}

impl OracleConfig {
    pub fn validate(&self) -> Result<()> {
        ensure!(
            self.map_length_m > 0.0 && self.map_length_m.is_finite(),
            "oracle.map_length_m must be a positive number"
        );
        ensure!((0.0..1.0).contains(&self.budget_margin), "oracle.budget_margin must be in [0, 1)");
        Ok(())
    }
}

/// How the methods trained beforehand (`offline`, `semantic`, `geometry`) gather their data:
/// the same worlds, the same drives.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// The training worlds are seeds `first_seed`, `first_seed + 1`, … (never a test seed).
    pub first_seed: u64,
    /// The follower's speed sweeps between these fractions of the top speed and back every
    /// `speed_period_s` (each world starting at another phase), so that every terrain is driven
    /// at many speeds.
    pub speed_fractions: [f64; 2],
    pub speed_period_s: f64,
    /// The segmenter learns from a camera frame every this many seconds.
    pub frame_every_s: f64,
    /// The segmenter's pooled covariance is shrunk by this fraction towards its mean variance.
    pub shrinkage: f64,
    /// A class needs this many roughness windows for its own roughness line; with fewer it gets
    /// `semantic.default_cost` and `semantic.default_speed_mps`.
    pub min_windows: usize,
    /// The geometry search samples the height map every this many seconds, every n-th cell
    /// along each side.
    pub geometry_every_s: f64,
    pub geometry_cell_stride: usize,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        TrainingConfig {
            first_seed: 2000,
            speed_fractions: [0.3, 0.8],
            speed_period_s: 60.0,
            frame_every_s: 2.0,
            shrinkage: 0.05,
            min_windows: 10,
            geometry_every_s: 5.0,
            geometry_cell_stride: 3,
        }
    }
}

impl TrainingConfig {
    /// The follower's speed fraction on training world `w` of `worlds`, `t` seconds in: a
    /// triangle wave from the first fraction to the second and back, world `w` a `w / worlds`
    /// period ahead.
    pub fn speed_fraction(&self, w: usize, worlds: usize, t: f64) -> f64 {
        let [a, b] = self.speed_fractions;
        let phase = (t / self.speed_period_s + w as f64 / worlds.max(1) as f64).fract();
        a + (b - a) * (1.0 - (2.0 * phase - 1.0).abs())
    }

    pub fn validate(&self) -> Result<()> {
        let [a, b] = self.speed_fractions;
        ensure!(a > 0.0 && b >= a && b <= 1.0, "training.speed_fractions must satisfy 0 < first ≤ second ≤ 1");
        ensure!(
            self.frame_every_s > 0.0 && self.geometry_every_s > 0.0 && self.speed_period_s > 0.0,
            "training: intervals and the speed period must be positive"
        );
        ensure!((0.0..1.0).contains(&self.shrinkage), "training.shrinkage must be in [0, 1)");
        ensure!(self.geometry_cell_stride > 0, "training.geometry_cell_stride must be at least 1");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_settings_round_trip_through_toml_and_refuse_unknown_keys() {
        let text = toml::to_string(&LoopConfig::default()).unwrap();
        let back = LoopConfig::parse_toml(&text, "defaults").unwrap();
        assert_eq!(toml::to_string(&back).unwrap(), text);
        let e =
            LoopConfig::parse_toml("max_lap_s = 200.0\n[mppi]\nsampels = 10\n", "nav.toml").unwrap_err().to_string();
        assert!(e.contains("sampels") && e.contains("line 3"), "{e}");
        let e = format!("{:#}", LoopConfig::parse_toml("[mppi]\nsamples = 1\n", "nav.toml").unwrap_err());
        assert!(e.contains("mppi.samples"), "{e}");
        let c = LoopConfig::parse_toml("max_lap_s = 200.0\n[judge]\nroughness_threshold = 0.4\n", "nav.toml").unwrap();
        assert_eq!((c.max_lap_s, c.judge.roughness_threshold, c.mppi.samples), (200.0, 0.4, 1024));
        // r_max is the robot's (its profile's `salon.maps.r_max`), not the loop's.
        let e = LoopConfig::parse_toml("r_max = 0.2\n", "nav.toml").unwrap_err().to_string();
        assert!(e.contains("r_max"), "{e}");
    }

    #[test]
    fn docs_configuration_shows_the_current_loop_defaults() {
        let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/configuration.md")).unwrap();
        let start = doc.find("```toml nav\n").expect("the closed-loop block") + 12;
        let end = start + doc[start..].find("```").unwrap();
        let parsed = LoopConfig::parse_toml(&doc[start..end], "docs/configuration.md").unwrap();
        assert_eq!(
            toml::to_string(&parsed).unwrap(),
            toml::to_string(&LoopConfig::default()).unwrap(),
            "regenerate with `salon config --nav`"
        );
    }
}
