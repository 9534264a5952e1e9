//! The semantic baseline (the stand-in for GANav): a segmenter trained on other worlds'
//! class-id frames labels what the camera sees (on the same backbone features SALON uses), and
//! each class gets the cost and speed limit measured on it in training ([`crate::rivals`]).

use super::MapMethod;
use crate::config::SemanticConfig;
use crate::rivals::SemanticModel;
use anyhow::{ensure, Context, Result};
use salon_core::grid_map::GridMap;
use salon_core::Maps;
use salon_nav::nav_map::{CellValue, NavMap};
use salon_pipeline::describe::Describer;
use salon_sim::sim::Simulator;
use salon_vision::camera::project_points;

pub struct Semantic<'d> {
    labels: GridMap,
    model: &'d SemanticModel,
    describer: &'d Describer,
    config: SemanticConfig,
    /// What the planner gets for a cell never seen: the robot's own unknown cell, as SALON's.
    unknown: CellValue,
    /// The robot's tolerated roughness and top speed.
    r_max: f64,
    top_speed_mps: f64,
    scans: usize,
    /// Camera frames are segmented on every n-th range scan, as the learned methods describe them.
    vision_every_scans: usize,
}

impl<'d> Semantic<'d> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        resolution_m: f64,
        cells: usize,
        start: [f64; 2],
        model: &'d SemanticModel,
        world_classes: &[salon_sim::world::TerrainClass],
        describer: &'d Describer,
        config: SemanticConfig,
        unknown: CellValue,
        r_max: f64,
        top_speed_mps: f64,
        vision_every_scans: usize,
    ) -> Result<Semantic<'d>> {
        let mut labels = GridMap::new(resolution_m, cells, cells, start)?;
        labels.add_layer("class", -1.0);
        ensure!(
            world_classes.iter().map(|c| &c.name).eq(model.classes.iter()),
            "the segmenter was trained on another class list than this world's"
        );
        ensure!(
            model.segmenter.channels() == describer.backbone.channels(),
            "the segmenter was trained on {} feature channels, the backbone gives {}",
            model.segmenter.channels(),
            describer.backbone.channels()
        );
        Ok(Semantic { labels, model, describer, config, unknown, r_max, top_speed_mps, scans: 0, vision_every_scans })
    }
}

impl MapMethod for Semantic<'_> {
    fn on_scan(&mut self, sim: &Simulator, _stamp_ns: i64) -> Result<()> {
        self.scans += 1;
        if !self.scans.is_multiple_of(self.vision_every_scans.max(1)) {
            return Ok(());
        }
        // The camera frame segmented, and each range point the camera sees labelled with the
        // class of the feature it lands on, placed where the odometry puts the robot.
        let image = sim.render_camera();
        let features = self.describer.features(&image, &sim.sensors.camera.intrinsics())?;
        let (points, robot_from_sensor) = sim.range_scan();
        let points: Vec<[f64; 3]> = points.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
        let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
        let projected = project_points(
            &points,
            &camera_from_sensor,
            &features.camera,
            &features.image,
            &self.describer.projection,
        )?;
        let odometry_from_sensor = sim.odometry_pose().compose(&robot_from_sensor);
        let labels = &mut self.labels;
        let [x, y, _] = sim.odometry_planar();
        labels.move_to([x, y])?;
        let layer = labels.layer_index("class").context("semantic layer")?;
        let channels = features.image.channels;
        for (k, &i) in projected.indices.iter().enumerate() {
            let o = odometry_from_sensor.apply(points[i]);
            let Some(cell) = labels.cell_of([o[0], o[1]]) else { continue };
            let class = self.model.segmenter.classify(&projected.features[k * channels..(k + 1) * channels]);
            labels.set(layer, cell, class as f32);
        }
        Ok(())
    }

    fn build_map(&mut self, sim: &Simulator, _now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        let labels = &mut self.labels;
        let [x, y, _] = sim.odometry_planar();
        labels.move_to([x, y])?;
        let layer = labels.layer_index("class").context("semantic layer")?;
        let (s, unknown) = (&self.config, self.unknown);
        let values: Vec<CellValue> = (0..self.model.classes.len())
            .map(|c| self.model.cell_value(c, cost_speeds, self.r_max, self.top_speed_mps, s))
            .collect();
        let size = labels.size();
        let mut nav = NavMap::new(size, labels.resolution_m(), labels.origin_m(), cost_speeds, unknown, unknown)?;
        for j in 0..size[1] {
            for i in 0..size[0] {
                let c = labels.get(layer, [i, j]);
                if c >= 0.0 {
                    nav.set([i, j], values[c as usize])?;
                }
            }
        }
        Ok((nav, None))
    }
}
