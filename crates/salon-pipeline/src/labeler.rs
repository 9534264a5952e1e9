//! The click-labeler's session (`salon label --serve`): camera frames, the engine that learned
//! from the driving they come from, and the labels file a click appends to.
//!
//! Every frame is put through the backbone and the codebook once, when the session starts: each
//! feature pixel gets the descriptor a map cell seeing it would get. The overlay is what the
//! engine's model makes of those descriptors now (the cost a cell of that look would have at
//! the viewing speed, magenta where it is out of distribution). A click's descriptor (the
//! patch around the pixel, as `salon label --image` takes it) is written to the labels file
//! first; only once the file is safely replaced does the engine take the label and refit, so
//! that the overlays show the label's effect on every frame at once.

use crate::describe::Describer;
use crate::picture::overlay::TINT;
use crate::picture::{colour, figure::OUT_OF_DISTRIBUTION, COST_COLD, COST_HOT};
use anyhow::{bail, Context, Result};
use salon_core::image::RgbImage;
use salon_core::{DescriptorCosts, Salon};
use salon_vision::labels::{click_descriptor, LabelEntry, LabelFile};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One camera frame to label.
pub struct Frame {
    /// A short name, unique in the session (file stem of its PNG).
    pub name: String,
    /// Seconds into the drive or recording.
    pub time_s: f64,
    pub image: RgbImage,
    /// Simulator frames only: for each terrain class that the frame shows clearly, the pixel a
    /// person would click (the benches' rule, [`crate::sim_source::click_pixel`]).
    pub truth: BTreeMap<String, [usize; 2]>,
}

/// How the labeler shows and takes clicks.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelerSettings {
    /// The speed (m/s) the overlay's costs are computed at.
    pub view_speed_mps: f64,
    /// Radius (input pixels) of the patch averaged around a clicked pixel.
    pub click_radius_px: usize,
}

/// A frame's feature pixels as descriptors.
struct FrameDescriptors {
    width: usize,
    height: usize,
    stride: [f64; 2],
    /// `k` entries per feature pixel, row by row.
    values: Vec<f32>,
}

pub struct LabelSession {
    describer: Describer,
    engine: Salon,
    frames: Vec<Frame>,
    descriptors: Vec<FrameDescriptors>,
    labels: LabelFile,
    labels_path: PathBuf,
    settings: LabelerSettings,
    /// Bumped with every label taken: overlays drawn at an older version are stale.
    version: u64,
}

impl LabelSession {
    /// A session over `frames`, with `engine` (what was learned from the driving, or a fresh
    /// engine) and the labels already in `labels_path` (which need not exist yet): they are
    /// checked against the describer's backbone and codebook and given to the engine.
    pub fn new(
        describer: Describer,
        mut engine: Salon,
        frames: Vec<Frame>,
        labels_path: &Path,
        settings: LabelerSettings,
    ) -> Result<LabelSession> {
        if frames.is_empty() {
            bail!("no camera frame to label");
        }
        if !(settings.view_speed_mps.is_finite() && settings.view_speed_mps >= 0.0) {
            bail!("the viewing speed must be 0 m/s or more, not {}", settings.view_speed_mps);
        }
        if engine.bev().descriptor_len() != describer.k() {
            bail!(
                "the engine takes descriptors of {} entries, the codebook makes {}",
                engine.bev().descriptor_len(),
                describer.k()
            );
        }
        let labels = load_labels(labels_path)?;
        for label in labels.engine_labels(&describer.backbone.id(), describer.k())? {
            engine.add_label(&label)?;
        }
        engine.refit()?;
        let descriptors = frames
            .iter()
            .map(|frame| {
                let f = describer.backbone.features(&frame.image)?;
                let values = describer.codebook.descriptors(&pixel_major(&f.data, f.channels))?;
                Ok(FrameDescriptors { width: f.width, height: f.height, stride: f.stride, values })
            })
            .collect::<Result<Vec<_>>>()
            .context("the frames through the backbone")?;
        Ok(LabelSession {
            describer,
            engine,
            frames,
            descriptors,
            labels,
            labels_path: labels_path.to_path_buf(),
            settings,
            version: 0,
        })
    }

    /// The backbone and codebook the frames and clicks are described with.
    pub fn describer(&self) -> &Describer {
        &self.describer
    }

    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    pub fn labels(&self) -> &[LabelEntry] {
        &self.labels.labels
    }

    pub fn labels_path(&self) -> &Path {
        &self.labels_path
    }

    pub fn settings(&self) -> &LabelerSettings {
        &self.settings
    }

    /// Bumped with every label taken.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Rows of experience the engine learned from (labels not counted).
    pub fn experience_rows(&self) -> usize {
        self.engine.buffer().data_count()
    }

    fn frame_index(&self, name: &str) -> Result<usize> {
        self.frames.iter().position(|f| f.name == name).with_context(|| format!("no frame named `{name}`"))
    }

    /// A click on `pixel` of frame `frame`: the label `name` with `cost`, written to the labels
    /// file, then taken by the engine. Nothing changes when anything is refused.
    pub fn click(&mut self, frame: &str, pixel: [usize; 2], name: &str, cost: f64) -> Result<LabelEntry> {
        let name = name.trim();
        if name.is_empty() || name.len() > 64 || name.chars().any(char::is_control) {
            bail!("a label's name must be 1 to 64 printable characters, not {name:?}");
        }
        if !(cost.is_finite() && (0.0..=1.0).contains(&cost)) {
            bail!("a label's cost must be a number from 0 to 1 (1: lethal), not {cost}");
        }
        let index = self.frame_index(frame)?;
        let image = &self.frames[index].image;
        let backbone = self.describer.backbone.as_ref();
        let descriptor =
            click_descriptor(image, backbone, &self.describer.codebook, pixel, self.settings.click_radius_px)?;
        let entry = LabelEntry {
            name: name.to_string(),
            cost,
            descriptor,
            backbone: backbone.id(),
            source: format!("frame {frame} ({:.1} s) pixel {},{}", self.frames[index].time_s, pixel[0], pixel[1]),
        };
        let engine_label =
            salon_core::Label { name: entry.name.clone(), descriptor: entry.descriptor.clone(), cost: entry.cost };
        let mut file = self.labels.clone();
        file.labels.push(entry.clone());
        salon_io::atomic::write(&self.labels_path, file.to_toml()?)
            .with_context(|| format!("cannot write {}", self.labels_path.display()))?;
        self.labels = file;
        self.engine.add_label(&engine_label)?;
        self.engine.refit()?;
        self.version += 1;
        Ok(entry)
    }

    /// What the engine makes of each feature pixel of frame `index` now.
    fn feature_costs(&self, index: usize) -> Result<DescriptorCosts> {
        Ok(self.engine.describe_descriptors(&self.descriptors[index].values, self.settings.view_speed_mps)?)
    }

    /// The cost at input pixel `pixel` of frame `frame` (the feature pixel it falls in), and
    /// whether that pixel is out of distribution.
    pub fn cost_at(&self, frame: &str, pixel: [usize; 2]) -> Result<(Option<f32>, bool)> {
        let index = self.frame_index(frame)?;
        let image = &self.frames[index].image;
        if pixel[0] >= image.width || pixel[1] >= image.height {
            bail!("pixel ({}, {}) is outside the {} × {} frame", pixel[0], pixel[1], image.width, image.height);
        }
        let d = &self.descriptors[index];
        let k = self.describer.k();
        let at = feature_index(d, pixel);
        let costs = self.engine.describe_descriptors(&d.values[at * k..(at + 1) * k], self.settings.view_speed_mps)?;
        Ok((costs.cost.map(|c| c[0]), costs.ood[0]))
    }

    /// Frame `frame` with what the engine makes of each pixel drawn on it: the cost ramp of the
    /// costmap pictures, magenta where out of distribution, the image alone while there is no
    /// model.
    pub fn overlay(&self, frame: &str) -> Result<RgbImage> {
        let index = self.frame_index(frame)?;
        let DescriptorCosts { cost, ood } = self.feature_costs(index)?;
        let d = &self.descriptors[index];
        let mut out = self.frames[index].image.clone();
        for y in 0..out.height {
            for x in 0..out.width {
                let at = feature_index(d, [x, y]);
                let tint = if ood[at] {
                    OUT_OF_DISTRIBUTION
                } else if let Some(cost) = &cost {
                    colour(cost[at] as f64, COST_COLD, COST_HOT)
                } else {
                    continue;
                };
                let p = (y * out.width + x) * 3;
                for (v, t) in out.rgb[p..p + 3].iter_mut().zip(tint) {
                    *v = ((1.0 - TINT) * *v as f64 + TINT * t as f64).round() as u8;
                }
            }
        }
        Ok(out)
    }
}

/// The feature pixel an input pixel falls in.
fn feature_index(d: &FrameDescriptors, pixel: [usize; 2]) -> usize {
    let x = ((pixel[0] as f64 + 0.5) / d.stride[0]) as usize;
    let y = ((pixel[1] as f64 + 0.5) / d.stride[1]) as usize;
    y.min(d.height - 1) * d.width + x.min(d.width - 1)
}

/// Channel-major feature planes (`channels × pixels`) as one feature vector per pixel.
fn pixel_major(planes: &[f32], channels: usize) -> Vec<f32> {
    let pixels = planes.len() / channels.max(1);
    let mut out = vec![0.0f32; planes.len()];
    for c in 0..channels {
        for (p, &v) in planes[c * pixels..(c + 1) * pixels].iter().enumerate() {
            out[p * channels + c] = v;
        }
    }
    out
}

/// The labels file at `path`, or none yet when there is no file.
pub fn load_labels(path: &Path) -> Result<LabelFile> {
    if !path.exists() {
        return Ok(LabelFile::default());
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(LabelFile::from_toml(&text, &path.display().to_string())?)
}
