//! From the descriptor map and the experience buffer to the costmap, the
//! speedmap and the out-of-distribution mask (paper §III-D/E, reference §5, §7).
//!
//! * cost GP: `p(R | O, S)` at one speed for every known cell, risk-adjusted by CVaR at α_C;
//! * speed GP: `p(S | O, R = R_max)`, risk-adjusted by CVaR at the adaptive α_S,
//!   then (optionally) max-pooled 3 × 3 over known cells;
//! * OOD: a known cell whose smallest descriptor entry, over `residual_max`,
//!   exceeds `threshold` is far from every cluster; the mask is opened (centred
//!   erosion, then dilation) to remove speckle, and OOD cells are lethal.
//!
//! The files, one concern each: `config` (the constants), `layers` ([`Maps`], named layers over
//! one grid), `model` (the two GPs), `predict` (BEV map + model → maps), `masks` (OOD and tall
//! obstacles), `morphology` (opening, max-pool), `descriptors_file` (a descriptor map on disk).

mod config;
mod descriptors_file;
mod layers;
mod masks;
mod model;
mod morphology;
mod predict;
#[cfg(test)]
mod tests;

pub use config::{MapsConfig, OodConfig};
pub use descriptors_file::{descriptors_from_bytes, descriptors_to_bytes};
pub use layers::{layer, CoreLayers, LayerValues, MapLayer, Maps};
pub use masks::{obstacle_mask, ood_mask, small_obstacle_mask};
pub use model::TraversabilityModel;
pub use morphology::{maxpool_known, morphology};
pub use predict::{predict_maps, predict_maps_at};
