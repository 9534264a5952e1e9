//! # salon-vision
//!
//! Pixels to features: the [`backbone::Backbone`] trait and the built-in
//! colour-and-texture backbone, the pinhole camera and projection of points
//! into feature images, and helpers for codebooks and one-click labels.
//! DINOv2 is behind the cargo feature `dinov2`.

#![deny(unsafe_code)] // two exceptions: `vit`'s calls into the `gemm` crate, `int8`'s VNNI intrinsics

pub mod backbone;
pub mod builtin;
pub mod camera;
#[cfg(feature = "dinov2")]
pub mod dinov2;
#[cfg(feature = "dinov2")]
pub mod dinov2_bench;
pub mod dinov2_config;
pub mod error;
pub mod features;
#[cfg(feature = "dinov2")]
pub mod int8;
pub mod labels;
pub mod spec;
#[cfg(feature = "dinov2")]
pub mod vit;
