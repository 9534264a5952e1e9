//! The learning pipeline on the simulator, shared by `salon drive`, `salon demo` and the
//! benchmarks: a prior codebook from another world, the built-in backbone, lidar points
//! projected into the feature image, and the engine configuration for a simulated vehicle.

use anyhow::Result;
use salon_core::bev::MapConfig;
use salon_core::codebook::{Codebook, KMeansConfig};
use salon_core::roughness::{RoughnessConfig, Signal, Term};
use salon_core::{Label, SalonConfig};
use salon_sim::camera::render_with_classes;
use salon_sim::frame::Frame;
use salon_sim::sim::Simulator;
use salon_sim::vehicle::{VehicleConfig, VehicleState};
use salon_vision::backbone::{Backbone, BuiltinBackbone};
use salon_vision::camera::{project_points, Pinhole, ProjectionConfig};
use salon_vision::image::RgbImage;

pub fn to_rgb(image: salon_sim::camera::Image) -> Result<RgbImage> {
    Ok(RgbImage::new(image.width, image.height, image.rgb)?)
}

/// Pixels to descriptors: the backbone, the codebook, and the OOD normaliser fitted with it.
pub struct Vision {
    pub backbone: BuiltinBackbone,
    pub codebook: Codebook,
    /// The 99.5th percentile of the smallest descriptor entry over the codebook's own frames.
    pub residual_max: f64,
}

impl Vision {
    /// A codebook of `k` centres from camera frames along the course of *another* world
    /// (`prior_seed`): prior data, as the paper's clusters come from other runs. The OOD
    /// normaliser is set from the fitting data, so that OOD means "farther from every centre
    /// than almost all training pixels".
    pub fn prior(world_name: &str, prior_seed: u64, k: usize) -> Result<Vision> {
        let backbone = BuiltinBackbone::new(Default::default())?;
        let (world, vehicle, sensors) = crate::sim_cmd::scenario(world_name, None, prior_seed)?;
        let course = world.course.clone();
        let mut frames = vec![];
        let sim = Simulator::new(world, vehicle, sensors, VehicleState::default(), 0)?;
        for (i, w) in course.iter().enumerate() {
            let next = course[(i + 1) % course.len()];
            let yaw = (next[1] - w[1]).atan2(next[0] - w[0]);
            let g = sim.world.ground_height(w[0], w[1]);
            let pose = Frame::from_ypr(yaw, 0.0, 0.0, [w[0], w[1], g + sim.vehicle.base_height_m])
                .compose(&sim.sensors.camera.robot_from_camera());
            frames.push(to_rgb(salon_sim::camera::render(&sim.world, &sim.sensors.camera, &pose, i as u64))?);
        }
        let codebook = salon_vision::labels::fit_codebook(
            &frames,
            &backbone,
            3000,
            &KMeansConfig { k, seed: prior_seed, ..KMeansConfig::default() },
        )?;
        let mut minima = vec![];
        for f in &frames {
            let features = backbone.features(f)?;
            let d = codebook.descriptors(&features.pixels())?;
            minima.extend(d.chunks_exact(k).map(|r| r.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64));
        }
        minima.sort_by(f64::total_cmp);
        let residual_max = minima[((minima.len() as f64 * 0.995) as usize).min(minima.len() - 1)];
        Ok(Vision { backbone, codebook, residual_max })
    }

    pub fn k(&self) -> usize {
        self.codebook.k
    }

    /// The range scan now, as world points with the descriptor of the feature pixel each lands
    /// on (points outside the camera's view, or hidden, are dropped).
    pub fn described_scan(&self, sim: &Simulator, camera: &Pinhole) -> Result<(Vec<[f64; 3]>, Vec<f32>)> {
        let image = to_rgb(sim.render_camera())?;
        let (features, k_feat) = self.backbone.features_with_intrinsics(&image, camera)?;
        let (points, robot_from_sensor) = sim.range_scan();
        let points: Vec<[f64; 3]> = points.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
        let camera_from_sensor = sim.sensors.camera.robot_from_camera().inverse().compose(&robot_from_sensor);
        let projected =
            project_points(&points, &camera_from_sensor.to_rows(), &k_feat, &features, &ProjectionConfig::default())?;
        let descriptors = self.codebook.descriptors(&projected.features)?;
        let world_from_sensor = sim.world_from_robot().compose(&robot_from_sensor);
        let in_world = projected.indices.iter().map(|&i| world_from_sensor.apply(points[i])).collect();
        Ok((in_world, descriptors))
    }

    /// The descriptor of the first "tree" pixel in the camera now: the one click.
    pub fn click_tree(&self, sim: &Simulator) -> Result<Option<Label>> {
        let Some(tree) = sim.world.config.class_index("tree") else { return Ok(None) };
        let (image, classes) = render_with_classes(&sim.world, &sim.sensors.camera, &sim.world_from_camera(), 0);
        let w = image.width;
        let Some(at) = classes.iter().position(|&c| c as usize == tree) else { return Ok(None) };
        let rgb = to_rgb(image)?;
        let descriptor =
            salon_vision::labels::click_descriptor(&rgb, &self.backbone, &self.codebook, [at % w, at / w], 2)?;
        Ok(Some(Label { name: "tree".into(), descriptor, cost: 1.0 }))
    }
}

/// The vertical-vibration roughness of the simulated vehicles: `az` band power over 2–30 Hz,
/// scaled so that rough gravel at 4 m/s on the ATV is near 1.
pub fn sim_roughness() -> RoughnessConfig {
    RoughnessConfig {
        terms: vec![Term::band(Signal::Az, 1.0, 2.0, 30.0)],
        ..RoughnessConfig::vertical_only(2.0, 30.0, 15.0)
    }
}

/// The engine's configuration for a simulated vehicle.
pub fn learning_config(vehicle: &VehicleConfig, residual_max: f64, r_max: f64) -> SalonConfig {
    let mut config = SalonConfig::default();
    config.map = MapConfig { resolution_m: 0.5, length_m: 50.0 };
    config.roughness = sim_roughness();
    config.robot.tyre_points_m =
        vehicle.contact_points_m.iter().map(|p| [p[0], p[1], -vehicle.base_height_m]).collect();
    config.ood.residual_max = residual_max;
    config.ood.threshold = 1.0;
    config.maps.max_velocity_mps = vehicle.max_speed_mps;
    config.maps.r_max = r_max;
    config.engine.refit_every_updates = 2;
    config
}
