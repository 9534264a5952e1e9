//! Feature pixels sampled from a recording's camera frames, for one codebook over many
//! recordings (`python -m salon.fleet codebook`): each recording gives its sample on its own
//! (seeded by the caller), and the samples are merged in a fixed order before k-means, so the
//! codebook does not depend on which machine sampled what.

use crate::profile::Profile;
use anyhow::{ensure, Context, Result};
use salon_core::rng::SeededRng;
use std::path::Path;

/// Which frames, and how many pixels of each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleSettings {
    /// A frame at least this much log time after the one taken before it.
    pub every_s: f64,
    /// At most this many frames from one recording.
    pub max_frames: usize,
    pub pixels_per_frame: usize,
    pub seed: u64,
}

/// One recording's sample: `pixels` rows of `dim` float32 features, one after another.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureSample {
    pub features: Vec<f32>,
    pub dim: usize,
    pub frames: usize,
    /// The backbone's id, which a codebook fitted on the sample carries (a replay refuses a
    /// codebook of another backbone).
    pub backbone: String,
}

/// The profile's backbone over the camera frames of `profile.topics.image` in `bag`.
pub fn sample_features(bag: &Path, profile: &Profile, settings: &SampleSettings) -> Result<FeatureSample> {
    ensure!(
        settings.every_s.is_finite() && settings.every_s >= 0.0,
        "every_s must be a number of seconds (0 or more), not {}",
        settings.every_s
    );
    ensure!(
        !profile.topics.image.is_empty(),
        "the profile names no image topic (topics.image) to sample features from"
    );
    let backbone = profile.vision.backbone_spec()?.build()?;
    let images = crate::recording::camera_frames(bag, &profile.topics.image, settings.every_s, settings.max_frames)
        .with_context(|| format!("cannot read {}", bag.display()))?;
    let unmasked: Vec<_> = images.iter().map(|i| (i, None)).collect();
    let mut rng = SeededRng::new(settings.seed);
    let features =
        salon_vision::labels::sample_features(&unmasked, backbone.as_ref(), settings.pixels_per_frame, &mut rng)?;
    Ok(FeatureSample { features, dim: backbone.channels(), frames: images.len(), backbone: backbone.id() })
}
