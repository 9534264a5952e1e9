//! # salon-vision
//!
//! Pixels to features: the [`backbone::Backbone`] trait and the built-in
//! colour-and-texture backbone, the pinhole camera and projection of points
//! into feature images, and helpers for codebooks and one-click labels.
//! DINOv2 (feature `dinov2`) is not written yet.

pub mod backbone;
pub mod camera;
pub mod error;
pub mod image;
pub mod labels;
