//! # salon-pipeline
//!
//! One pipeline, many sources. A source yields what a robot senses: camera frames,
//! range scans, IMU, shock, odometry, the commanded twist, calibration and TF. Two are
//! built in, the simulator ([`sim_source`], [`scenario`]) and recordings ([`replay`]:
//! ROS 1 bags, ROS 2 MCAP, read by salon-io); both go through one [`describe::Describer`]
//! (backbone + codebook + projection with a depth test) into the engine.
//!
//! A robot is one [`profile::Profile`] file: its topics, frames, calibration, shape,
//! backbone and engine configuration.

#![deny(unsafe_code)] // one exception: `ros2::udp_sockets_receive_buffers` borrows RustDDS's socket descriptors

pub mod config_file;
pub mod describe;
pub mod engine_feed;
pub mod feature_sample;
pub mod imu_csv;
pub mod label_server;
pub mod labeler;
pub mod picture;
pub mod profile;
pub mod recording;
pub mod replay;
pub mod robots;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod scenario;
pub mod sim_recording;
pub mod sim_source;
pub mod view;
