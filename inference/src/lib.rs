//! # inference — imagined reference polylines from ONNX models
//!
//! ## Overview
//! Runs the world model (text encoder -> DiT denoiser x m -> VAE decoder) and the action extractor
//! through ONNX Runtime (TensorRT -> CUDA -> CPU) and turns (camera frame, instruction, pose at
//! capture) into a world-frame ENU reference polyline.
//!
//! - [`runtime`]: finding and starting ONNX Runtime; [`session`]: providers, threads, loading;
//!   [`config`]: settings from the deployment config's `[inference]` keys;
//! - [`contract`]: the model contract of `docs/models.md`, checked at load;
//! - [`sampler`], [`tokenizer`], [`pipeline`]: the world model and the stages;
//! - [`extract`], [`polyline`]: windows, SE(3) composition, anchoring, validation;
//! - [`frames`], [`recorded`]: frame sources and recorded imagination;
//! - [`worker`]: the low-priority inference thread, newest-wins publication, watchdog;
//! - `bench` (feature `bench`): per-stage timings and the overhead over bare `session.run`.
//!
//! ## What this crate must never do
//! Block the planner: it runs on the lowest-priority thread and publishes newest-wins.
#![warn(missing_docs)]

#[cfg(feature = "bench")]
pub mod bench;
pub mod config;
pub mod contract;
pub mod error;
pub mod extract;
pub mod frames;
pub mod pipeline;
pub mod polyline;
pub mod recorded;
pub mod runtime;
pub mod sampler;
pub mod session;
mod stage;
pub mod tokenizer;
pub mod worker;

pub use error::InferenceError;
