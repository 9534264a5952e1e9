//! The closed loop's settings: one TOML tree (`salon config --nav`), every constant of
//! the loop with its default. The engine's settings are the robot's, not repeated here.

use anyhow::{Context, Result};
use salon_nav::geometry::GeometryConfig;
use salon_nav::metrics::JudgeConfig;
use salon_nav::mppi::MppiConfig;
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
    /// The planner's target lies this many seconds at top speed ahead on the course
    /// (at least `min_lookahead_m`).
    pub lookahead_s: f64,
    pub min_lookahead_m: f64,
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
    pub mppi: MppiConfig,
    pub judge: JudgeConfig,
    pub geometry: GeometryConfig,
    pub semantic: SemanticConfig,
    /// Debugging only: the planner gets the true state (actuators included) and the plant's own
    /// lags instead of its estimate (measured speed, its own lag model of the commands) and its
    /// profile's `[planner]` model.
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
        anyhow::ensure!(
            config.map_period_s > 0.0 && config.control_period_s > 0.0,
            "{origin}: periods must be positive"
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
                Ok(vec![salon_pipeline::sim_drive::click_on_image(describer, &image, *pixel, name)
                    .with_context(|| format!("the click on {}", path.display()))?])
            }
            None => salon_pipeline::sim_drive::prior_clicks(&self.world, self.prior_seed, robot, describer),
        }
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
            lookahead_s: 2.0,
            min_lookahead_m: 4.0,
            cost_speed_fractions: [0.3, 0.8],
            lethal_cost: 0.95,
            inflation_margin_m: 0.5,
            stuck_progress_m: 2.0,
            stuck_s: 10.0,
            mppi: MppiConfig::default(),
            judge: JudgeConfig::default(),
            geometry: GeometryConfig::default(),
            semantic: SemanticConfig::default(),
            perfect_sensing: false,
            prior_seed: 1000,
            click: None,
        }
    }
}

/// The stand-in for a semantic segmentation network (GANav): the true class of what the camera
/// sees, wrong on whole blobs at a fixed rate, mapped through hand-tuned tables.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SemanticConfig {
    /// Fraction of blobs given a wrong class.
    pub confusion_rate: f64,
    /// Side of a confusion blob (m).
    pub blob_m: f64,
    /// (class name, cost, speed limit m/s): the hand-tuned tables. Lethal classes are lethal.
    pub table: Vec<(String, f64, f64)>,
    /// Cost and speed of a class missing from the table.
    pub default_cost: f64,
    pub default_speed_mps: f64,
}

impl Default for SemanticConfig {
    fn default() -> Self {
        let t = |n: &str, c: f64, s: f64| (n.to_string(), c, s);
        SemanticConfig {
            confusion_rate: 0.1,
            blob_m: 2.0,
            // A segmenter sees shape and colour, not vibration: gravel passes for trail.
            table: vec![
                t("trail", 0.1, 6.0),
                t("short_grass", 0.2, 5.0),
                // Look-alikes get their twin's entry: a segmenter cannot tell them apart.
                t("rutted_grass", 0.2, 5.0),
                t("tall_vegetation", 0.6, 2.5),
                t("packed_gravel", 0.25, 5.0),
                t("rough_gravel", 0.25, 5.0),
                t("mud", 0.35, 3.5),
                t("sidewalk", 0.1, 1.5),
                t("cobblestone", 0.3, 1.2),
                t("grass", 0.3, 1.0),
                t("dirt_path", 0.15, 1.5),
                t("gravel", 0.3, 1.2),
                t("pavement", 0.1, 1.5),
            ],
            default_cost: 0.3,
            default_speed_mps: 3.0,
        }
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
