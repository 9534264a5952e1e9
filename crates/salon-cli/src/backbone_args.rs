//! `--backbone NAME [--weights FILE]`, the same on every command that sees.

use anyhow::Result;
use salon_vision::builtin::BuiltinConfig;
use salon_vision::dinov2_config::{Dinov2Config, Precision};
use salon_vision::spec::BackboneSpec;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct BackboneArgs {
    /// Feature backbone: builtin (colour and texture, any machine) or dinov2 (cargo feature
    /// `dinov2`, with --weights).
    #[arg(long, default_value = "builtin")]
    pub backbone: String,
    /// DINOv2 weights: a Hugging Face `model.safetensors`, or `hf:facebook/dinov2-small` with the
    /// cargo feature `hub`.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// DINOv2's linear layers in `f32` or `int8` (AVX2; VNNI for full speed); overrides `[vision.dinov2] precision`.
    #[arg(long)]
    pub precision: Option<Precision>,
}

impl BackboneArgs {
    pub fn spec(&self) -> Result<BackboneSpec> {
        let dinov2 = Dinov2Config { precision: self.precision.unwrap_or(Precision::F32), ..Dinov2Config::default() };
        Ok(BackboneSpec::from_name(&self.backbone, &BuiltinConfig::default(), &dinov2, self.weights.as_deref())?)
    }

    /// The spec with a robot profile's `[vision.builtin]` and `[vision.dinov2]` settings (input
    /// size, block, facet, …); `--backbone` and `--weights` still name the backbone and its file.
    pub fn spec_in(&self, vision: &salon_pipeline::profile::VisionSettings) -> Result<BackboneSpec> {
        let dinov2 =
            Dinov2Config { precision: self.precision.unwrap_or(vision.dinov2.precision), ..vision.dinov2.clone() };
        Ok(BackboneSpec::from_name(&self.backbone, &vision.builtin, &dinov2, self.weights.as_deref())?)
    }
}
