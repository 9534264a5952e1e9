//! # salon-sim
//!
//! A world to drive in without a robot.
pub mod error;
pub mod noise;
pub mod profile;
pub mod suspension;
pub mod course;
pub mod world;
