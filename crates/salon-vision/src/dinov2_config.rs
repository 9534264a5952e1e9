//! DINOv2's settings (a profile's `[vision.dinov2]`): plain data, so that profiles read them in
//! every build, with or without the `dinov2` feature that runs the model.

use crate::error::{invalid, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Facet {
    /// The block's output tokens.
    Output,
    /// The attention value projection of the block's input (the reference uses block 10's).
    Value,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    Cpu,
    /// CUDA device 0 when built with the `cuda` feature and a GPU is present; otherwise an error.
    Cuda,
}

/// The number format of the CPU forward pass's linear layers (q-k-v, projection, MLP).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// Float32 throughout (the paper's, and the default).
    F32,
    /// Int8 weights (per output channel) and activations (per token), 32-bit integer sums on
    /// the CPU's VNNI instructions (AVX-512 VNNI or AVX-VNNI), else AVX2's (activations in 7
    /// bits); attention, softmax, GELU and LayerNorm stay float32. Refused on a CPU without
    /// AVX2, and on CUDA.
    Int8,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        }
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(text: &str) -> std::result::Result<Precision, String> {
        match text {
            "f32" => Ok(Precision::F32),
            "int8" => Ok(Precision::Int8),
            other => Err(format!("unknown precision `{other}`: f32 or int8")),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// DINOv2's settings: a profile's `[vision.dinov2]`.
pub struct Dinov2Config {
    /// The safetensors file (in a profile: `vision.weights`, so not in this table).
    #[serde(skip)]
    pub weights: PathBuf,
    /// Attention heads; by default from the width (384 → 6, 768 → 12, 1024 → 16, 1536 → 24).
    pub num_heads: Option<usize>,
    /// The image is resized to this (multiples of 14). Reference: 686 × 364.
    pub input_width: usize,
    pub input_height: usize,
    /// ImageNet mean/std normalisation (the reference runs without).
    pub imagenet_normalisation: bool,
    /// Block index whose tokens are used; none means the last. Reference: 10 of ViT-B.
    pub block: Option<usize>,
    pub facet: Facet,
    /// Apply the final LayerNorm (only with the last block's output).
    pub final_norm: bool,
    /// L2-normalise each patch descriptor (reference: yes).
    pub l2_normalise: bool,
    pub layer_norm_eps: f64,
    pub device: DeviceChoice,
    /// CPU attention: query rows per task. Their scores (rows × tokens floats) should fit
    /// the L2 cache: 64 rows × 1 279 tokens is 327 KB.
    pub attention_query_block: usize,
    /// The linear layers' number format on the CPU: `f32` (default) or `int8` (needs AVX2; VNNI for full speed).
    pub precision: Precision,
}

impl Default for Dinov2Config {
    fn default() -> Self {
        Dinov2Config {
            weights: PathBuf::from("model.safetensors"),
            num_heads: None,
            input_width: 686,
            input_height: 364,
            imagenet_normalisation: false,
            block: None,
            facet: Facet::Output,
            final_norm: true,
            l2_normalise: true,
            layer_norm_eps: 1e-6,
            device: DeviceChoice::Cpu,
            attention_query_block: 64,
            precision: Precision::F32,
        }
    }
}

impl Dinov2Config {
    /// Why these settings cannot run, naming the field (None: they can).
    pub fn validate(&self) -> Result<()> {
        let (w, h) = (self.input_width, self.input_height);
        if w == 0 || h == 0 || !w.is_multiple_of(14) || !h.is_multiple_of(14) {
            return Err(invalid("dinov2.input_width", format!("input {w} × {h} must be positive multiples of 14")));
        }
        if self.attention_query_block == 0 {
            return Err(invalid("dinov2.attention_query_block", "must be at least 1"));
        }
        if !(self.layer_norm_eps > 0.0 && self.layer_norm_eps.is_finite()) {
            return Err(invalid("dinov2.layer_norm_eps", "must be a positive number"));
        }
        if self.precision == Precision::Int8 && self.device == DeviceChoice::Cuda {
            return Err(invalid("dinov2.precision", "int8 runs on the CPU only; use f32 with device = \"cuda\""));
        }
        Ok(())
    }
}
