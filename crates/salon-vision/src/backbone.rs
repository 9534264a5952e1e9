//! The `Backbone` trait: an RGB image in; a C × h × w feature image with its stride,
//! and the intrinsics rescaled to feature pixels, out. The backbones themselves are one
//! file each: `builtin.rs`, `dinov2.rs` (feature `dinov2`); `spec.rs` names them.

use crate::error::Result;
pub use crate::features::FeatureImage;
use salon_core::camera::Pinhole;
use salon_core::image::RgbImage;

pub trait Backbone: Send + Sync {
    /// A name with the settings that change the features (codebooks record it).
    fn id(&self) -> String;
    fn channels(&self) -> usize;
    fn features(&self, image: &RgbImage) -> Result<FeatureImage>;

    /// Features plus the camera's intrinsics in feature-pixel units.
    fn features_with_intrinsics(&self, image: &RgbImage, camera: &Pinhole) -> Result<(FeatureImage, Pinhole)> {
        let f = self.features(image)?;
        let k = camera.rescaled(image.width, image.height, f.width, f.height);
        Ok((f, k))
    }
}
