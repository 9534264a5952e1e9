//! The semantic baseline (the stand-in for GANav): the true class of what the camera sees,
//! wrong on whole blobs at a fixed rate, mapped through hand-tuned cost and speed tables.

use super::MapMethod;
use crate::config::SemanticConfig;
use anyhow::{Context, Result};
use salon_core::grid_map::GridMap;
use salon_core::Maps;
use salon_nav::nav_map::{CellValue, NavMap};
use salon_sim::sim::Simulator;
use salon_sim::world::TerrainClass;

pub struct Semantic {
    labels: GridMap,
    config: SemanticConfig,
    /// The run's seed: which blobs are confused.
    seed: u64,
}

impl Semantic {
    pub fn new(
        resolution_m: f64,
        cells: usize,
        start: [f64; 2],
        config: SemanticConfig,
        seed: u64,
    ) -> Result<Semantic> {
        let mut labels = GridMap::new(resolution_m, cells, cells, start)?;
        labels.add_layer("class", -1.0);
        Ok(Semantic { labels, config, seed })
    }
}

impl MapMethod for Semantic {
    fn on_scan(&mut self, sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        // What the camera sees: range points inside its image, labelled with their true class,
        // or a wrong one on confused blobs.
        let (points, robot_from_sensor) = sim.range_scan();
        let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
        let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
        let k = sim.sensors.camera.intrinsics();
        let labels = &mut self.labels;
        labels.move_to([sim.state.x, sim.state.y])?;
        let layer = labels.layer_index("class").context("semantic layer")?;
        let classes = &sim.world.config.classes;
        for p in &points {
            let p = [p[0] as f64, p[1] as f64, p[2] as f64];
            let c = camera_from_sensor.apply(p);
            if c[2] <= 0.1 {
                continue;
            }
            // Pixel corners at integers here: u ∈ [0, width) is inside.
            let (u, v) = (k.fx * c[0] / c[2] + (k.cx + 0.5), k.fy * c[1] / c[2] + (k.cy + 0.5));
            if !(u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64) {
                continue;
            }
            let w = world_from_sensor.apply(p);
            let Some(cell) = labels.cell_of([w[0], w[1]]) else { continue };
            let truth = sim.world.class_at(w[0], w[1]);
            let class = confused_class(truth, classes, w, &self.config, self.seed);
            labels.set(layer, cell, class as f32);
        }
        Ok(())
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let classes = &sim.world.config.classes;
        let labels = &mut self.labels;
        labels.move_to([sim.state.x, sim.state.y])?;
        let layer = labels.layer_index("class").context("semantic layer")?;
        let s = &self.config;
        let unknown = CellValue::flat(s.default_cost, s.default_speed_mps);
        let size = labels.size();
        let mut nav = NavMap::new(size, labels.resolution_m(), labels.origin_m(), cost_speeds, unknown, unknown)?;
        for j in 0..size[1] {
            for i in 0..size[0] {
                let c = labels.get(layer, [i, j]);
                if c < 0.0 {
                    continue;
                }
                let class = &classes[c as usize];
                let (cost, speed) = s
                    .table
                    .iter()
                    .find(|(n, _, _)| *n == class.name)
                    .map_or((s.default_cost, s.default_speed_mps), |(_, c, v)| (*c, *v));
                nav.set([i, j], CellValue { lethal: class.lethal, ..CellValue::flat(cost, speed) })?;
            }
        }
        Ok((nav, None))
    }
}

/// The segmenter's class at a world point: the truth, except on blobs picked (by a hash of the
/// blob and the run's seed) at `confusion_rate`, where it is a ground (non-lethal) class other
/// than the truth, picked the same way: terrains are confused with each other, and obstacles
/// are sometimes missed, but ground is never taken for an obstacle.
fn confused_class(truth: usize, classes: &[TerrainClass], p: [f64; 3], s: &SemanticConfig, seed: u64) -> usize {
    let (bx, by) = ((p[0] / s.blob_m).floor() as i64, (p[1] / s.blob_m).floor() as i64);
    let mut h = seed ^ 0x5e3a_971c_u64;
    for v in [bx as u64, by as u64] {
        h = (h ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        h ^= h >> 29;
    }
    let u = (h >> 11) as f64 / (1u64 << 53) as f64;
    let ground: Vec<usize> = (0..classes.len()).filter(|&c| !classes[c].lethal && c != truth).collect();
    if u >= s.confusion_rate || ground.is_empty() {
        return truth;
    }
    ground[(h as usize) % ground.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confusions_stay_on_the_ground_and_come_in_blobs() {
        let world = salon_sim::world::WorldConfig::offroad();
        let config = crate::config::LoopConfig::default();
        let tree = world.class_index("tree").unwrap();
        let blob = config.semantic.blob_m;
        let (mut confused, mut missed, mut total) = (0, 0, 0);
        for bx in 0..100 {
            for by in 0..100 {
                let centre = [(bx as f64 + 0.5) * blob, (by as f64 + 0.5) * blob, 0.0];
                let c = confused_class(0, &world.classes, centre, &config.semantic, config.seed);
                assert!(!world.classes[c].lethal, "ground was taken for an obstacle");
                // Anywhere inside the blob, the same answer.
                let inside = [centre[0] + 0.3 * blob, centre[1] - 0.4 * blob, 0.0];
                assert_eq!(c, confused_class(0, &world.classes, inside, &config.semantic, config.seed));
                confused += (c != 0) as usize;
                // An obstacle is either seen or missed for ground, never turned into another obstacle.
                let t = confused_class(tree, &world.classes, centre, &config.semantic, config.seed);
                assert!(t == tree || !world.classes[t].lethal);
                missed += (t != tree) as usize;
                total += 1;
            }
        }
        for rate in [confused as f64 / total as f64, missed as f64 / total as f64] {
            assert!((rate - config.semantic.confusion_rate).abs() < 0.02, "confusion rate {rate}");
        }
    }
}
