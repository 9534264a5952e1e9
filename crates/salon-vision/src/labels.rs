//! Codebooks tied to a backbone, and one-click labels: the descriptor under a
//! clicked pixel, averaged over a small patch, stored in a TOML label file
//! that the engine loads as protected buffer rows.

use crate::backbone::Backbone;
use crate::error::{invalid, Result};
use salon_core::codebook::{Codebook, KMeansConfig};
use salon_core::image::RgbImage;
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
    let all: Vec<(&RgbImage, Option<Vec<bool>>)> = images.iter().map(|i| (i, None)).collect();
    fit_codebook_masked(&all, backbone, samples_per_image, kmeans)
}

/// As [`fit_codebook`], but where an image comes with a mask (one flag per feature pixel,
/// row-major), only flagged pixels are sampled: the pixels hit by lidar points, as the
/// reference fits its centres on patches that points fall on.
pub fn fit_codebook_masked(
    images: &[(&RgbImage, Option<Vec<bool>>)],
    backbone: &dyn Backbone,
    samples_per_image: usize,
    kmeans: &KMeansConfig,
) -> Result<Codebook> {
    if images.is_empty() {
        return Err(invalid("images", "no image to fit a codebook on"));
    }
    let mut rng = SeededRng::new(kmeans.seed ^ 0x5A3F);
    let points = sample_features(images, backbone, samples_per_image, &mut rng)?;
    let c = backbone.channels();
    Ok(Codebook::fit(&points, c, kmeans, &backbone.id())?)
}

/// `samples_per_image` feature pixels drawn from each image with `rng` (with replacement; only
/// flagged pixels where an image comes with a mask), one after another, `backbone.channels()`
/// values each: what a codebook is fitted on.
pub fn sample_features(
    images: &[(&RgbImage, Option<Vec<bool>>)],
    backbone: &dyn Backbone,
    samples_per_image: usize,
    rng: &mut SeededRng,
) -> Result<Vec<f32>> {
    let c = backbone.channels();
    let mut points = vec![];
    for (image, mask) in images {
        let f = backbone.features(image)?;
        let pixels = f.pixels();
        let n = f.width * f.height;
        let allowed: Vec<usize> = match mask {
            Some(m) if m.len() == n => (0..n).filter(|&i| m[i]).collect(),
            Some(m) => return Err(invalid("pixel mask", format!("{} flags for {n} feature pixels", m.len()))),
            None => (0..n).collect(),
        };
        if allowed.is_empty() {
            continue;
        }
        for _ in 0..samples_per_image.min(allowed.len()) {
            let i = allowed[rng.below(allowed.len())];
            points.extend_from_slice(&pixels[i * c..(i + 1) * c]);
        }
    }
    Ok(points)
}

/// Feature pixels hit by at least one projected point (see [`crate::camera::project_points`]).
pub fn hit_mask(projected: &crate::camera::ProjectedPoints, width: usize, height: usize) -> Vec<bool> {
    let mut mask = vec![false; width * height];
    for uv in &projected.pixels {
        let (x, y) =
            ((uv[0].round().max(0.0) as usize).min(width - 1), (uv[1].round().max(0.0) as usize).min(height - 1));
        mask[y * width + x] = true;
    }
    mask
}

/// The calibration `salon codebook fit --points` reads: intrinsics of the full-size image and
/// `camera_from_sensor` (row-major 4 × 4), and how many float32 values each point record holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointCalibration {
    pub camera: crate::camera::Pinhole,
    pub camera_from_sensor: [[f64; 4]; 4],
    /// 3 for x, y, z; 4 for KITTI's x, y, z, reflectance.
    pub floats_per_point: usize,
}

/// Reads float32 little-endian point records, keeping x, y, z.
pub fn parse_points(bytes: &[u8], floats_per_point: usize, what: &str) -> Result<Vec<[f64; 3]>> {
    if floats_per_point < 3 {
        return Err(invalid("floats_per_point", "need at least x, y and z"));
    }
    let record = 4 * floats_per_point;
    if !bytes.len().is_multiple_of(record) {
        return Err(invalid(what, format!("{} bytes are not a whole number of {record}-byte points", bytes.len())));
    }
    Ok(bytes
        .chunks_exact(record)
        .map(|c| {
            std::array::from_fn(|k| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]) as f64)
        })
        .collect())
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
    /// `crc32:XXXXXXXX` of the labels as salon writes them: a file cut off between two labels,
    /// or changed by a flipped digit, is refused. Delete the line after editing the file by hand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<String>,
    #[serde(default)]
    pub labels: Vec<LabelEntry>,
}

impl LabelFile {
    /// The labels as TOML, sealed with their checksum.
    pub fn to_toml(&self) -> Result<String> {
        let body = Self::labels_toml(&self.labels)?;
        Ok(format!("checksum = \"crc32:{:08x}\"\n{body}", salon_core::crc32(body.as_bytes())))
    }

    /// Reads a label file (`what` names it in errors); a checksum, where the file has one, must
    /// match its labels.
    pub fn from_toml(text: &str, what: &str) -> Result<LabelFile> {
        let file: LabelFile = toml::from_str(text).map_err(|e| invalid(what, e.to_string()))?;
        if let Some(stored) = &file.checksum {
            let computed = format!("crc32:{:08x}", salon_core::crc32(Self::labels_toml(&file.labels)?.as_bytes()));
            if *stored != computed {
                return Err(invalid(
                    what,
                    format!(
                        "checksum {stored} does not match its {} labels ({computed}): the file is cut off or \
                         corrupt (after editing it by hand, delete the checksum line)",
                        file.labels.len()
                    ),
                ));
            }
        }
        Ok(file)
    }

    fn labels_toml(labels: &[LabelEntry]) -> Result<String> {
        let file = LabelFile { checksum: None, labels: labels.to_vec() };
        toml::to_string(&file).map_err(|e| invalid("label file", e.to_string()))
    }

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
