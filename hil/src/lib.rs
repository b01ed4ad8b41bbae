//! # hil — hardware-in-the-loop
//!
//! ## Overview
//! A simulated PX4 that speaks real MAVLink, closed-loop scenarios, replay of real PX4 ULog logs,
//! metrics, reports and latency benches. Also home of the `imagineuav` binary.
#![warn(missing_docs)]
pub mod bench;
pub mod faults;
pub mod figures;
pub mod metrics;
pub mod plot;
pub mod px4sim;
pub mod replay;
pub mod report;
pub mod scenario;
pub mod sensors;
pub mod sim;
pub mod uavflow;
pub mod world;
