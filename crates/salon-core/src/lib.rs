//! # salon-core
//!
//! Everything SALON learns and predicts, in pure Rust with no I/O: the
//! codebook that turns per-pixel features into k distances to k-means centres,
//! the circular-buffer grid map and BEV fusion, the roughness signal from IMU
//! band power, the experience buffer, Gaussian-process regression, and the
//! risk-aware costmap and speedmap. [`engine::Salon`] ties them together.

#![deny(unsafe_code)] // one exception: the run-time-dispatched SIMD loops in `simd`

pub mod bev;
pub mod buffer;
mod bytes;
pub mod camera;
pub mod codebook;
pub mod config;
pub mod engine;
pub mod error;
pub mod gp;
pub mod gp_low_rank;
pub mod grid_map;
pub mod image;
pub mod maps;
pub mod optimise;
pub mod pose;
pub mod risk;
pub mod rng;
pub mod roughness;
pub mod simd;
pub mod transform;
pub mod vecmath;

pub use bytes::crc32;
pub use config::SalonConfig;
pub use engine::{DescriptorCosts, ImuSample, Label, MapUpdate, OfferedExperience, Salon};
pub use error::{CoreError, Result};
pub use maps::{CoreLayers, LayerValues, MapLayer, Maps};
pub use pose::Odometry;
