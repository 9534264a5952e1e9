//! `salon-io`: recordings in and maps out.
//!
//! - [`recording::Recording`] reads ROS 1 bags (v2.0; bz2, LZ4) and ROS 2 MCAP
//!   (CDR; zstd, LZ4; with or without a summary) as one stream of raw messages,
//!   each decodable from the schema the file carries ([`msgdef`], [`wire`]).
//! - [`messages`] turns decoded values into the sensor types the pipeline needs,
//!   and builds the messages we write.
//! - [`mcap::McapWriter`] writes MCAP that Foxglove opens without plugins.
//! - [`tf::TransformBuffer`] looks transforms up between frames at any time.
//! - [`image`] decodes PNG to the shared image type.
//! - [`atomic`] saves files so that a crash mid-save loses nothing.

#![forbid(unsafe_code)]

pub mod atomic;
pub mod bag;
mod bytes;
pub mod channel;
pub mod error;
pub mod image;
pub mod mcap;
pub mod messages;
pub mod msgdef;
pub mod progress;
pub mod recording;
pub mod schemas;
pub mod tf;
pub mod value;
pub mod wire;

pub use bytes::Compression;
pub use channel::{Channel, RawMessage};
pub use error::{IoError, Result};
pub use recording::Recording;
pub use value::Value;
