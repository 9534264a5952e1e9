//! # salon-vision
//!
//! Pixels to features: the [`backbone::Backbone`] trait and the built-in
//! colour-and-texture backbone, the pinhole camera and projection of points
//! into feature images, and helpers for codebooks and one-click labels.
//! DINOv2 on candle is behind the cargo feature `dinov2`.

#![forbid(unsafe_code)]

pub mod backbone;
pub mod builtin;
pub mod camera;
#[cfg(feature = "dinov2")]
pub mod dinov2;
pub mod error;
pub mod features;
pub mod labels;
pub mod spec;
