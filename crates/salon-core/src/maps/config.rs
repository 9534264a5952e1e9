//! The maps' settings: the costmap, speedmap and mask constants ([`MapsConfig`]) and OOD ([`OodConfig`]).

use crate::error::{check_positive, CoreError, Result};
use crate::risk::CvarForm;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapsConfig {
    /// The roughness the user tolerates, for the speedmap (`max_cost`). Reference ATV: 0.25.
    pub r_max: f64,
    /// Speedmap ceiling (m/s). Reference ATV: 6.
    pub max_velocity_mps: f64,
    /// Cost of a cell never observed. Reference: 0.1.
    pub unknown_cost: f64,
    /// Speed limit of a cell never observed (m/s). Reference: 5.
    pub unknown_speed_mps: f64,
    /// Speed limit of known cells while the buffer has fewer than `min_rows_for_speed` data rows. Reference: 4.5.
    pub warmup_speed_mps: f64,
    /// Data rows needed before the cost GP is used. Reference: 5.
    pub min_rows_for_cost: usize,
    /// Data rows needed before the speed GP is used. Reference: 30.
    pub min_rows_for_speed: usize,
    /// α_C of the costmap's CVaR. Reference: 0.03.
    pub cost_alpha: f64,
    /// σ (Gaussian CVaR, default) or σ² (the reference's form).
    pub cvar_form: CvarForm,
    /// The predicted roughness is multiplied by this. The reference halves it (0.5).
    pub cost_scale: f64,
    /// Cost written on out-of-distribution cells.
    pub lethal_cost: f64,
    /// 3 × 3 max-pool of the speedmap over known cells. Reference: on.
    pub maxpool_speedmap: bool,
    /// Added to each column's std when z-scoring the buffer.
    pub normalisation_epsilon: f64,
    /// A known cell is lethal when its highest point stands this far (m) above the lowest point
    /// of the cells around it: a tree trunk or a wall the camera's descriptor does not tell from
    /// the ground (docs/deviations.md). 0 turns the mask off, as in the paper, where only the
    /// click and OOD make cells lethal. Default 2.0: above the tallest ground cover a robot
    /// drives through, below a tree.
    pub obstacle_step_m: f64,
    /// Half-width of the square of cells whose lowest point is the ground for that test
    /// (1: the 3 × 3 around the cell).
    pub obstacle_neighbourhood_cells: usize,
    /// A known cell is lethal when its highest point stands this far (m) above the lowest point
    /// of the cells around it (as for `obstacle_step_m`) and most of the ground on a ring around
    /// it does not: a rock, a log or a pallet on open ground, lower than the tall-obstacle step
    /// and than the ground cover a robot drives through, which covers whole patches
    /// (docs/deviations.md). 0 (the default) turns it off.
    pub small_obstacle_step_m: f64,
    /// The ring around a cell (inner and outer radius, m) whose known cells must be open ground
    /// (none of their points that far above the cells around them) for a small obstacle: wider
    /// than the objects, narrower than a patch of ground cover.
    pub small_obstacle_ring_m: [f64; 2],
    /// The share of the ring's known cells that must be open ground (and at least 8 of them known).
    pub small_obstacle_open_share: f64,
    /// Costs below zero are written as zero: a roughness cannot be negative, and a negative cost
    /// (the GP's mean overshooting between a label row and the data) rewards the planner for
    /// driving there. false keeps the GP's value, as the reference does.
    pub clamp_negative_cost: bool,
}

impl Default for MapsConfig {
    fn default() -> Self {
        MapsConfig {
            r_max: 0.25,
            max_velocity_mps: 6.0,
            unknown_cost: 0.1,
            unknown_speed_mps: 5.0,
            warmup_speed_mps: 4.5,
            min_rows_for_cost: 5,
            min_rows_for_speed: 30,
            cost_alpha: 0.03,
            cvar_form: CvarForm::Sigma,
            cost_scale: 1.0,
            lethal_cost: 1.0,
            maxpool_speedmap: true,
            normalisation_epsilon: 1e-6,
            obstacle_step_m: 2.0,
            obstacle_neighbourhood_cells: 1,
            small_obstacle_step_m: 0.0,
            small_obstacle_ring_m: [1.4, 2.4],
            small_obstacle_open_share: 0.9,
            clamp_negative_cost: true,
        }
    }
}

impl MapsConfig {
    /// A predicted cost as the maps hold it ([`Self::clamp_negative_cost`]).
    pub fn written_cost(&self, cost: f32) -> f32 {
        if self.clamp_negative_cost {
            cost.max(0.0)
        } else {
            cost
        }
    }

    pub fn validate(&self) -> Result<()> {
        check_positive("maps.max_velocity_mps", self.max_velocity_mps)?;
        check_positive("maps.cost_scale", self.cost_scale)?;
        if !(0.0..1.0).contains(&self.cost_alpha) {
            return Err(CoreError::config("maps.cost_alpha", "must lie in [0, 1)"));
        }
        for (f, v) in [
            ("maps.r_max", self.r_max),
            ("maps.unknown_cost", self.unknown_cost),
            ("maps.lethal_cost", self.lethal_cost),
            ("maps.unknown_speed_mps", self.unknown_speed_mps),
            ("maps.warmup_speed_mps", self.warmup_speed_mps),
            ("maps.obstacle_step_m", self.obstacle_step_m),
            ("maps.small_obstacle_step_m", self.small_obstacle_step_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CoreError::config(f, format!("must be a finite number ≥ 0, got {v}")));
            }
        }
        let [inner, outer] = self.small_obstacle_ring_m;
        if !(inner >= 0.0 && outer > inner && outer <= 20.0) {
            return Err(CoreError::config("maps.small_obstacle_ring_m", "needs 0 ≤ inner < outer ≤ 20 m"));
        }
        if !(self.small_obstacle_open_share > 0.0 && self.small_obstacle_open_share <= 1.0) {
            return Err(CoreError::config("maps.small_obstacle_open_share", "must lie in (0, 1]"));
        }
        if self.min_rows_for_cost == 0 {
            return Err(CoreError::config("maps.min_rows_for_cost", "must be at least 1"));
        }
        if !(self.normalisation_epsilon >= 0.0) {
            return Err(CoreError::config("maps.normalisation_epsilon", "must be ≥ 0"));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OodConfig {
    pub enabled: bool,
    /// Descriptor entries are divided by this before thresholding. Reference DINOv2 ViT-B: 26.
    pub residual_max: f64,
    /// A cell is OOD when `min_k d_k / residual_max` exceeds this. Reference: 0.85.
    pub threshold: f64,
    /// Side of the square structuring element (odd, centred); 1 disables the opening.
    pub kernel_cells: usize,
}

impl Default for OodConfig {
    fn default() -> Self {
        OodConfig { enabled: true, residual_max: 26.0, threshold: 0.85, kernel_cells: 3 }
    }
}

impl OodConfig {
    pub fn validate(&self) -> Result<()> {
        check_positive("ood.residual_max", self.residual_max)?;
        if !self.threshold.is_finite() {
            return Err(CoreError::config("ood.threshold", "must be finite"));
        }
        if self.kernel_cells == 0 || self.kernel_cells.is_multiple_of(2) {
            return Err(CoreError::config("ood.kernel_cells", "must be odd (the element is centred)"));
        }
        Ok(())
    }
}
