//! # salon-eval
//!
//! The experiments, as library functions with in-process tests: the closed loop
//! ([`closed_loop`]) in which a method's map drives MPPI past a simulated safety driver,
//! one file per method ([`methods`]) and the rivals' training ([`rivals`]), the simulator's truth ([`truth`]), and the paper's
//! Tables II and III, the adaptation bench and the engine and MPPI benchmarks.

#![forbid(unsafe_code)]

pub mod appearance_bench;
pub mod bench_nav;
pub mod closed_loop;
pub mod config;
pub mod demo;
pub mod engine_bench;
pub mod fuzz;
pub mod label_frames;
pub mod learning_bench;
pub mod methods;
pub mod mppi_bench;
pub mod open_loop;
pub mod parts_bench;
pub mod replay_bench;
pub mod rivals;
pub mod sensing;
pub mod soak;
pub mod training_cache;
pub mod truth;
