//! # salon-sim
//!
//! A world to drive in without a robot.
#![forbid(unsafe_code)]

pub mod camera;
pub mod course;
pub mod error;
pub mod lidar;
pub mod noise;
pub mod road_profile;
pub mod sim;
pub mod suspension;
pub mod textures;
pub mod vehicle;
pub mod world;
