//! The maps as named layers over one grid (grid_map's habit): every writer, reader and viewer
//! iterates [`Maps::layers`], so a new layer is added where it is computed and nowhere else.

use crate::error::{CoreError, Result};

/// The names of the layers every [`Maps`] has, in this order.
pub mod layer {
    /// The CVaR costmap at [`super::Maps::cost_speed_mps`].
    pub const COST: &str = "cost";
    /// The speed limit (m/s).
    pub const SPEED: &str = "speed";
    /// Out of distribution: lethal whatever the cost.
    pub const OOD: &str = "ood";
    /// A tall obstacle (`MapsConfig::obstacle_step_m`): lethal whatever the cost.
    pub const OBSTACLE: &str = "obstacle";
    /// Observed at least once.
    pub const KNOWN: &str = "known";
    /// The highest lidar point of the cell (m, world frame; NaN where none fell).
    pub const TOP_Z: &str = crate::bev::TOP_LAYER;
    /// The lowest lidar point of the cell (m, world frame; NaN where none fell).
    pub const BOTTOM_Z: &str = crate::bev::BOTTOM_LAYER;
    /// The height spread of one scan's points in the cell, fused over scans (m; NaN where none
    /// fell): relief without the drift `TOP_Z − BOTTOM_Z` gathers.
    pub const SCAN_RELIEF: &str = "scan_relief";
    /// Every layer `predict_maps` makes, in order (a test holds the two together).
    pub const ALL: [&str; 8] = [COST, SPEED, OOD, OBSTACLE, KNOWN, TOP_Z, BOTTOM_Z, SCAN_RELIEF];
}

/// A layer's values, one per cell in map order (row `j` of `size[0]` cells after row `j - 1`).
#[derive(Debug, Clone, PartialEq)]
pub enum LayerValues {
    Scalar(Vec<f32>),
    Mask(Vec<bool>),
}

impl LayerValues {
    pub fn len(&self) -> usize {
        match self {
            LayerValues::Scalar(v) => v.len(),
            LayerValues::Mask(m) => m.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The values as numbers, borrowed for a scalar layer; a mask reads 1 where set and 0
    /// elsewhere.
    pub fn as_f32(&self) -> std::borrow::Cow<'_, [f32]> {
        match self {
            LayerValues::Scalar(v) => std::borrow::Cow::Borrowed(v),
            LayerValues::Mask(m) => m.iter().map(|&b| b as u8 as f32).collect(),
        }
    }
}

/// One named layer.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLayer {
    pub name: String,
    pub values: LayerValues,
}

/// The layers that every map has, handed to [`Maps::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct CoreLayers {
    pub cost: Vec<f32>,
    pub speed_mps: Vec<f32>,
    pub ood: Vec<bool>,
    /// Cells lethal for a tall obstacle ([`super::MapsConfig::obstacle_step_m`]); their costs are
    /// `lethal_cost`, as OOD cells' are.
    pub obstacle: Vec<bool>,
    pub known: Vec<bool>,
}

/// The maps: named layers over one grid geometry, and the conditions they were made at.
#[derive(Debug, Clone, PartialEq)]
pub struct Maps {
    pub size: [usize; 2],
    pub resolution_m: f64,
    /// World position of the lower-left corner of cell [0, 0].
    pub origin_m: [f64; 2],
    /// The five core layers first, in [`layer`]'s order, then any further ones. Private so that
    /// the core layers are always there, each of the grid's size.
    layers: Vec<MapLayer>,
    /// Costmaps at further speeds, when asked for ([`super::predict_maps_at`]): (speed, costmap).
    pub costs_at: Vec<(f64, Vec<f32>)>,
    /// The α_S the speedmap was computed with.
    pub alpha_s: f64,
    /// The speed the costmap is conditioned on.
    pub cost_speed_mps: f64,
}

// Positions of the core layers in `Maps::layers`.
const COST_AT: usize = 0;
const SPEED_AT: usize = 1;
const OOD_AT: usize = 2;
const OBSTACLE_AT: usize = 3;
const KNOWN_AT: usize = 4;

impl Maps {
    /// Maps of `size` cells from their core layers; an error names a layer of the wrong length.
    pub fn new(size: [usize; 2], resolution_m: f64, origin_m: [f64; 2], core: CoreLayers) -> Result<Self> {
        let CoreLayers { cost, speed_mps, ood, obstacle, known } = core;
        let layers = vec![
            MapLayer { name: layer::COST.into(), values: LayerValues::Scalar(cost) },
            MapLayer { name: layer::SPEED.into(), values: LayerValues::Scalar(speed_mps) },
            MapLayer { name: layer::OOD.into(), values: LayerValues::Mask(ood) },
            MapLayer { name: layer::OBSTACLE.into(), values: LayerValues::Mask(obstacle) },
            MapLayer { name: layer::KNOWN.into(), values: LayerValues::Mask(known) },
        ];
        let cells = size[0] * size[1];
        if let Some(wrong) = layers.iter().find(|l| l.values.len() != cells) {
            return Err(CoreError::config(
                "maps.layers",
                format!(
                    "map layer `{}` has {} cells, the grid {} × {} = {cells}",
                    wrong.name,
                    wrong.values.len(),
                    size[0],
                    size[1]
                ),
            ));
        }
        Ok(Maps { size, resolution_m, origin_m, layers, costs_at: Vec::new(), alpha_s: 0.0, cost_speed_mps: 0.0 })
    }

    /// Adds a layer after the others; refused if its name is taken or its length is not the
    /// grid's.
    pub fn add_layer(&mut self, name: &str, values: LayerValues) -> Result<()> {
        if self.layer(name).is_some() {
            return Err(CoreError::config("maps.layers", format!("map layer `{name}` exists already")));
        }
        if values.len() != self.cell_count() {
            return Err(CoreError::config(
                "maps.layers",
                format!("map layer `{name}` has {} cells, the grid {}", values.len(), self.cell_count()),
            ));
        }
        self.layers.push(MapLayer { name: name.into(), values });
        Ok(())
    }

    /// Every layer, the core ones first: what writers, bindings and viewers iterate.
    pub fn layers(&self) -> &[MapLayer] {
        &self.layers
    }
    pub fn layer(&self, name: &str) -> Option<&MapLayer> {
        self.layers.iter().find(|l| l.name == name)
    }
    /// A scalar layer's values by name.
    pub fn scalar(&self, name: &str) -> Option<&[f32]> {
        match self.layer(name).map(|l| &l.values) {
            Some(LayerValues::Scalar(v)) => Some(v),
            _ => None,
        }
    }
    /// A mask layer's values by name.
    pub fn mask(&self, name: &str) -> Option<&[bool]> {
        match self.layer(name).map(|l| &l.values) {
            Some(LayerValues::Mask(m)) => Some(m),
            _ => None,
        }
    }

    fn core_scalar(&self, at: usize) -> &[f32] {
        match &self.layers[at].values {
            LayerValues::Scalar(v) => v,
            LayerValues::Mask(_) => &[],
        }
    }
    fn core_scalar_mut(&mut self, at: usize) -> &mut [f32] {
        match &mut self.layers[at].values {
            LayerValues::Scalar(v) => v,
            LayerValues::Mask(_) => &mut [],
        }
    }
    fn core_mask(&self, at: usize) -> &[bool] {
        match &self.layers[at].values {
            LayerValues::Mask(m) => m,
            LayerValues::Scalar(_) => &[],
        }
    }
    fn core_mask_mut(&mut self, at: usize) -> &mut [bool] {
        match &mut self.layers[at].values {
            LayerValues::Mask(m) => m,
            LayerValues::Scalar(_) => &mut [],
        }
    }

    pub fn cost(&self) -> &[f32] {
        self.core_scalar(COST_AT)
    }
    pub fn cost_mut(&mut self) -> &mut [f32] {
        self.core_scalar_mut(COST_AT)
    }
    pub fn speed_mps(&self) -> &[f32] {
        self.core_scalar(SPEED_AT)
    }
    pub fn speed_mps_mut(&mut self) -> &mut [f32] {
        self.core_scalar_mut(SPEED_AT)
    }
    pub fn ood(&self) -> &[bool] {
        self.core_mask(OOD_AT)
    }
    pub fn ood_mut(&mut self) -> &mut [bool] {
        self.core_mask_mut(OOD_AT)
    }
    pub fn obstacle(&self) -> &[bool] {
        self.core_mask(OBSTACLE_AT)
    }
    pub fn obstacle_mut(&mut self) -> &mut [bool] {
        self.core_mask_mut(OBSTACLE_AT)
    }
    pub fn known(&self) -> &[bool] {
        self.core_mask(KNOWN_AT)
    }
    pub fn known_mut(&mut self) -> &mut [bool] {
        self.core_mask_mut(KNOWN_AT)
    }

    /// Whether a cell is lethal by a mask, whatever its cost: out of distribution, or a tall
    /// obstacle.
    pub fn masked_lethal(&self, idx: usize) -> bool {
        self.ood()[idx] || self.obstacle()[idx]
    }

    pub fn cell_count(&self) -> usize {
        self.size[0] * self.size[1]
    }
    pub fn index(&self, cell: [usize; 2]) -> usize {
        cell[1] * self.size[0] + cell[0]
    }
    pub fn cell_of(&self, position: [f64; 2]) -> Option<[usize; 2]> {
        crate::grid_map::cell_containing(self.origin_m, self.resolution_m, self.size, position)
    }
    /// The world position of a cell's centre.
    pub fn cell_centre_m(&self, cell: [usize; 2]) -> [f64; 2] {
        crate::grid_map::cell_centre_m(self.origin_m, self.resolution_m, cell)
    }
}
