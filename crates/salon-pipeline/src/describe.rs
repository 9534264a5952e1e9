//! Pixels, points and pose into world descriptors: the one describer every source
//! goes through (the simulator, recordings, later a live robot).
//!
//! A camera image becomes a feature image (the backbone); each range point is
//! projected into it with a depth test (salon-vision's `project_points`); the
//! feature under each visible point becomes its descriptor (k distances to the
//! codebook's centres); the point is moved into the world frame.

use anyhow::Result;
use salon_core::camera::Pinhole;
use salon_core::codebook::Codebook;
use salon_core::image::RgbImage;
use salon_core::transform::Rigid;
use salon_vision::backbone::{Backbone, FeatureImage};
use salon_vision::camera::{project_points, ProjectionConfig};

/// The backbone, the codebook, and the OOD normaliser fitted with it.
pub struct Describer {
    pub backbone: Box<dyn Backbone>,
    pub codebook: Codebook,
    /// The quantile of the smallest descriptor entry over the codebook's own frames
    /// (`salon.ood.residual_max`), when the codebook was fitted here.
    pub residual_max: Option<f64>,
    pub projection: ProjectionConfig,
}

/// A camera frame through the backbone: its features, and the camera in feature pixels.
pub struct Features {
    pub image: FeatureImage,
    pub camera: Pinhole,
}

/// The visible points of one scan with their descriptors.
pub struct Described {
    /// World-frame points, one per descriptor.
    pub points_world: Vec<[f64; 3]>,
    /// `k` entries per point.
    pub descriptors: Vec<f32>,
    /// Where each point landed, in feature pixels.
    pub feature_pixels: Vec<[f64; 2]>,
    /// The camera in feature pixels (to map `feature_pixels` back to the image).
    pub feature_camera: Pinhole,
}

impl Describer {
    pub fn k(&self) -> usize {
        self.codebook.k
    }

    /// The backbone's features of an image taken by `camera` (full-resolution pixels).
    pub fn features(&self, image: &RgbImage, camera: &Pinhole) -> Result<Features> {
        let (image, camera) = self.backbone.features_with_intrinsics(image, camera)?;
        Ok(Features { image, camera })
    }

    /// The points of one scan (in their sensor's frame) that the camera sees, with the
    /// descriptor of the feature each lands on, moved into the world.
    pub fn describe(
        &self,
        features: &Features,
        points: &[[f64; 3]],
        camera_from_points: &Rigid,
        world_from_points: &Rigid,
    ) -> Result<Described> {
        let projected =
            project_points(points, camera_from_points, &features.camera, &features.image, &self.projection)?;
        let descriptors = self.codebook.descriptors(&projected.features)?;
        let points_world = projected.indices.iter().map(|&i| world_from_points.apply(points[i])).collect();
        Ok(Described { points_world, descriptors, feature_pixels: projected.pixels, feature_camera: features.camera })
    }
}

/// The OOD normaliser of a codebook: the `quantile` of the smallest descriptor entry over
/// every feature pixel of `frames` (the images it was fitted on), so that OOD means
/// "farther from every centre than almost all fitting pixels".
pub fn ood_normaliser(frames: &[RgbImage], backbone: &dyn Backbone, codebook: &Codebook, quantile: f64) -> Result<f64> {
    let mut minima = vec![];
    for f in frames {
        let features = backbone.features(f)?;
        let d = codebook.descriptors(&features.pixels())?;
        minima.extend(d.chunks_exact(codebook.k).map(|r| r.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64));
    }
    anyhow::ensure!(!minima.is_empty(), "no feature pixels to set the OOD normaliser from");
    minima.sort_by(f64::total_cmp);
    Ok(minima[((minima.len() as f64 * quantile) as usize).min(minima.len() - 1)])
}
