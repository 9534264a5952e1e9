//! The semantic baseline (the stand-in for GANav): a segmenter trained on other worlds'
//! class-id frames labels what the camera sees (on the same backbone features SALON uses), and
//! each class gets the cost and speed limit measured on it in training ([`crate::rivals`]).

use super::{MapMethod, MethodContext, Needs, VisionSchedule, VisionStats};
use crate::config::SemanticConfig;
use crate::rivals::SemanticModel;
use anyhow::{ensure, Context, Result};
use salon_core::grid_map::GridMap;
use salon_core::Maps;
use salon_nav::nav_map::{CellValue, NavMap};
use salon_pipeline::describe::Describer;
use salon_sim::sim::Simulator;
use salon_vision::camera::project_points;

/// Needs the backbone (it segments its features) and its segmenter and roughness lines trained
/// on other worlds.
pub const NEEDS: Needs = Needs { describer: true, offline_training: false, rival_training: true };

/// The segmenter on the robot's grid, with the robot's unknown cell, R_max and top speed, as
/// SALON has them, seeing on the loop's vision schedule.
pub fn build<'a>(c: &MethodContext<'a, '_>) -> Result<Box<dyn MapMethod + 'a>> {
    let rivals = c.rivals("semantic")?;
    let describer =
        c.describer.context("semantic segments the backbone's features: it needs the describer")?;
    let m = &c.robot.salon.maps;
    let (res, cells) = c.grid;
    let v_max = c.top_speed_mps;
    Ok(Box::new(Semantic::new(
        res,
        cells,
        c.start,
        &rivals.semantic,
        &c.sim.world.config.classes,
        describer,
        c.config.semantic.clone(),
        CellValue::flat(m.unknown_cost, m.unknown_speed_mps.min(v_max)),
        m.r_max,
        v_max,
        VisionSchedule::new(c.config.vision_every_scans, c.config.vision_latency_s)?,
    )?))
}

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
    /// Which scans' frames are segmented (as the learned methods describe them), and when
    /// their labelled points, `(x, y)` in the odometry frame and class, reach the grid.
    vision: VisionSchedule<Vec<([f64; 2], f32)>>,
    vision_stats: VisionStats,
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
        vision: VisionSchedule<Vec<([f64; 2], f32)>>,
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
        let vision_stats = VisionStats::default();
        Ok(Semantic { labels, model, describer, config, unknown, r_max, top_speed_mps, vision, vision_stats })
    }

    /// Writes labelled points into the grid, moved to where the odometry puts the robot now.
    fn apply(&mut self, sim: &Simulator, labelled: Vec<([f64; 2], f32)>) -> Result<()> {
        let labels = &mut self.labels;
        let [x, y, _] = sim.odometry_planar();
        labels.move_to([x, y])?;
        let layer = labels.layer_index("class").context("semantic layer")?;
        for (xy, class) in labelled {
            if let Some(cell) = labels.cell_of(xy) {
                labels.set(layer, cell, class);
            }
        }
        Ok(())
    }

    /// The camera frame segmented, and each range point the camera sees labelled with the
    /// class of the feature it lands on, placed where the odometry puts the robot.
    fn label_frame(&self, sim: &Simulator) -> Result<Vec<([f64; 2], f32)>> {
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
        let channels = features.image.channels;
        let labelled = projected
            .indices
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let o = odometry_from_sensor.apply(points[i]);
                let class = self.model.segmenter.classify(&projected.features[k * channels..(k + 1) * channels]);
                ([o[0], o[1]], class as f32)
            })
            .collect();
        Ok(labelled)
    }
}

impl MapMethod for Semantic<'_> {
    fn vision_stats(&self) -> VisionStats {
        self.vision_stats
    }

    fn on_scan(&mut self, sim: &Simulator, stamp_ns: i64) -> Result<()> {
        if let Some(labelled) = self.vision.ready(stamp_ns) {
            self.apply(sim, labelled)?;
        }
        if !self.vision.takes_frame() {
            return Ok(());
        }
        let mut stats = self.vision_stats;
        let labelled = stats.time(|| self.label_frame(sim))?;
        self.vision_stats = stats;
        match self.vision.hold(stamp_ns, labelled) {
            Some(now) => self.apply(sim, now),
            None => Ok(()),
        }
    }

    fn build_map(&mut self, sim: &Simulator, now_ns: i64, cost_speeds: [f64; 2]) -> Result<(NavMap, Option<Maps>)> {
        if let Some(labelled) = self.vision.ready(now_ns) {
            self.apply(sim, labelled)?;
        }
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
