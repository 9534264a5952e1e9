//! The pinhole camera and the projection of points (lidar or depth) into a
//! feature image, with an optional depth test so that an occluded point does
//! not take the feature of what hides it (the reference has none).

use crate::error::{invalid, Result};
use crate::features::FeatureImage;
pub use salon_core::camera::Pinhole;
use salon_core::transform::Rigid;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProjectionConfig {
    /// Points nearer than this (m, along the optical axis) are dropped.
    pub min_depth_m: f64,
    /// Keep only the nearest points of each feature pixel (occlusion test).
    pub depth_test: bool,
    /// A point is occluded if it is farther than the pixel's nearest point by more than
    /// `depth_tolerance_m + depth_tolerance_ratio · depth`.
    pub depth_tolerance_m: f64,
    pub depth_tolerance_ratio: f64,
}

impl Default for ProjectionConfig {
    fn default() -> Self {
        ProjectionConfig { min_depth_m: 0.3, depth_test: true, depth_tolerance_m: 0.5, depth_tolerance_ratio: 0.05 }
    }
}

/// The points that see the image and their features.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedPoints {
    /// Indices into the input points.
    pub indices: Vec<usize>,
    /// Feature-image pixel coordinates of each kept point.
    pub pixels: Vec<[f64; 2]>,
    /// `indices.len() × channels`, bilinearly sampled.
    pub features: Vec<f32>,
}

/// Projects `points_in_sensor` through `camera_from_sensor` and the feature
/// image's intrinsics `k` (already in feature pixels).
pub fn project_points(
    points_in_sensor: &[[f64; 3]],
    camera_from_sensor: &Rigid,
    k: &Pinhole,
    features: &FeatureImage,
    config: &ProjectionConfig,
) -> Result<ProjectedPoints> {
    k.validate()?;
    if k.width != features.width || k.height != features.height {
        return Err(invalid(
            "intrinsics",
            format!(
                "are for {} × {} but the feature image is {} × {}",
                k.width, k.height, features.width, features.height
            ),
        ));
    }
    let mut candidates = vec![];
    for (i, p) in points_in_sensor.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let c = camera_from_sensor.apply(*p);
        if c[2] < config.min_depth_m {
            continue;
        }
        if let Some(uv) = k.project(c) {
            if k.contains(uv) {
                candidates.push((i, uv, c[2]));
            }
        }
    }
    let mut nearest = vec![f64::INFINITY; k.width * k.height];
    let pixel_of = |uv: [f64; 2]| {
        (uv[1].round().max(0.0) as usize).min(k.height - 1) * k.width
            + (uv[0].round().max(0.0) as usize).min(k.width - 1)
    };
    if config.depth_test {
        for &(_, uv, z) in &candidates {
            let p = pixel_of(uv);
            nearest[p] = nearest[p].min(z);
        }
    }
    let mut out = ProjectedPoints { indices: vec![], pixels: vec![], features: vec![] };
    let mut f = vec![0.0f32; features.channels];
    for (i, uv, z) in candidates {
        if config.depth_test && z > nearest[pixel_of(uv)] + config.depth_tolerance_m + config.depth_tolerance_ratio * z
        {
            continue;
        }
        features.sample(uv[0], uv[1], &mut f);
        out.indices.push(i);
        out.pixels.push(uv);
        out.features.extend_from_slice(&f);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(w: usize, h: usize, value: impl Fn(usize, usize) -> f32) -> FeatureImage {
        let data = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| value(x, y)).collect();
        FeatureImage { channels: 1, height: h, width: w, stride: [1.0, 1.0], data }
    }

    const IDENTITY: Rigid = Rigid::IDENTITY;

    #[test]
    fn projection_and_bilinear_sampling() {
        let k = Pinhole { fx: 10.0, fy: 10.0, cx: 4.5, cy: 4.5, width: 10, height: 10 };
        let f = flat(10, 10, |x, _| x as f32);
        let pts = [[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.0, 0.0, -1.0], [100.0, 0.0, 1.0]];
        let p = project_points(&pts, &IDENTITY, &k, &f, &ProjectionConfig::default()).unwrap();
        assert_eq!(p.indices, vec![0, 1]);
        assert_eq!(p.pixels[1], [5.0, 4.5]);
        assert!((p.features[0] - 4.5).abs() < 1e-6 && (p.features[1] - 5.0).abs() < 1e-6);
    }

    #[test]
    fn the_depth_test_drops_points_behind_a_nearer_surface() {
        let k = Pinhole { fx: 10.0, fy: 10.0, cx: 4.5, cy: 4.5, width: 10, height: 10 };
        let f = flat(10, 10, |_, _| 1.0);
        let pts = [[0.0, 0.0, 2.0], [0.0, 0.0, 8.0], [0.05, 0.0, 2.05]];
        let with = project_points(&pts, &IDENTITY, &k, &f, &ProjectionConfig::default()).unwrap();
        assert_eq!(with.indices, vec![0, 2]);
        let without =
            project_points(&pts, &IDENTITY, &k, &f, &ProjectionConfig { depth_test: false, ..Default::default() })
                .unwrap();
        assert_eq!(without.indices, vec![0, 1, 2]);
        let wrong = Pinhole { width: 5, ..k };
        assert!(project_points(&pts, &IDENTITY, &wrong, &f, &ProjectionConfig::default()).is_err());
    }
}
