//! Codebooks tied to a backbone, and one-click labels: the descriptor under a
//! clicked pixel, averaged over a small patch, stored in a TOML label file
//! that the engine loads as protected buffer rows.

use crate::backbone::Backbone;
use crate::error::{invalid, Result};
use crate::image::RgbImage;
use salon_core::codebook::{Codebook, KMeansConfig};
use salon_core::rng::SeededRng;
use serde::{Deserialize, Serialize};

/// Refuses a codebook fitted on another backbone (or other settings of this one).
pub fn check_codebook(codebook: &Codebook, backbone: &dyn Backbone) -> Result<()> {
    if codebook.metadata != backbone.id() {
        return Err(invalid(
            "codebook",
            format!("was fitted with backbone `{}`, not `{}`", codebook.metadata, backbone.id()),
        ));
    }
    if codebook.dim != backbone.channels() {
        return Err(invalid(
            "codebook",
            format!("has {}-dimensional centres for a {}-channel backbone", codebook.dim, backbone.channels()),
        ));
    }
    Ok(())
}

/// Fits a codebook on `samples_per_image` seeded random feature pixels of each image.
pub fn fit_codebook(
    images: &[RgbImage],
    backbone: &dyn Backbone,
    samples_per_image: usize,
    kmeans: &KMeansConfig,
) -> Result<Codebook> {
    if images.is_empty() {
        return Err(invalid("images", "no image to fit a codebook on"));
    }
    let mut rng = SeededRng::new(kmeans.seed ^ 0x5A3F);
    let c = backbone.channels();
    let mut points = vec![];
    for image in images {
        let f = backbone.features(image)?;
        let pixels = f.pixels();
        let n = f.width * f.height;
        for _ in 0..samples_per_image.min(n) {
            let i = rng.below(n);
            points.extend_from_slice(&pixels[i * c..(i + 1) * c]);
        }
    }
    Ok(Codebook::fit(&points, c, kmeans, &backbone.id())?)
}

/// The descriptor under input pixel `(x, y)`, averaged over the feature pixels
/// within `radius_px` input pixels of it.
pub fn click_descriptor(
    image: &RgbImage,
    backbone: &dyn Backbone,
    codebook: &Codebook,
    pixel: [usize; 2],
    radius_px: usize,
) -> Result<Vec<f32>> {
    check_codebook(codebook, backbone)?;
    if pixel[0] >= image.width || pixel[1] >= image.height {
        return Err(invalid(
            "pixel",
            format!("({}, {}) is outside the {} × {} image", pixel[0], pixel[1], image.width, image.height),
        ));
    }
    let f = backbone.features(image)?;
    let [sx, sy] = f.stride;
    let (cx, cy) = (pixel[0] as f64 / sx, pixel[1] as f64 / sy);
    let r = (radius_px as f64 / sx.max(sy)).max(0.5);
    let mut sum = vec![0.0f64; codebook.k];
    let mut n = 0;
    let mut d = vec![0.0f32; codebook.k];
    for y in 0..f.height {
        for x in 0..f.width {
            if (x as f64 + 0.5 - cx).hypot(y as f64 + 0.5 - cy) <= r {
                codebook.descriptor_into(&f.at(x, y), &mut d)?;
                sum.iter_mut().zip(&d).for_each(|(a, &b)| *a += b as f64);
                n += 1;
            }
        }
    }
    if n == 0 {
        let (x, y) = ((cx as usize).min(f.width - 1), (cy as usize).min(f.height - 1));
        codebook.descriptor_into(&f.at(x, y), &mut d)?;
        return Ok(d);
    }
    Ok(sum.iter().map(|v| (v / n as f64) as f32).collect())
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelEntry {
    pub name: String,
    /// The cost (roughness) the label stands for, usually 1.0 for lethal terrain.
    pub cost: f64,
    pub descriptor: Vec<f32>,
    /// The backbone id of the codebook the descriptor was computed with.
    pub backbone: String,
    /// Where the click was: image path and pixel.
    pub source: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelFile {
    #[serde(default)]
    pub labels: Vec<LabelEntry>,
}

impl LabelFile {
    /// Engine labels, refusing entries made with another backbone or of another length.
    pub fn engine_labels(&self, backbone_id: &str, k: usize) -> Result<Vec<salon_core::Label>> {
        self.labels
            .iter()
            .map(|e| {
                if e.backbone != backbone_id {
                    return Err(invalid(
                        &format!("label `{}`", e.name),
                        format!("was made with backbone `{}`, not `{backbone_id}`", e.backbone),
                    ));
                }
                if e.descriptor.len() != k {
                    return Err(invalid(
                        &format!("label `{}`", e.name),
                        format!("has {} entries, the codebook {k}", e.descriptor.len()),
                    ));
                }
                Ok(salon_core::Label { name: e.name.clone(), descriptor: e.descriptor.clone(), cost: e.cost })
            })
            .collect()
    }
}
