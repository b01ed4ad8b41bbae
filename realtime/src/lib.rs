//! # realtime — the executive
//!
//! ## Overview
//! Wires the link, the planner loop, mapping, inference and the flight logger into threads with
//! priorities, an injected clock, latest-value slots and bounded queues, and runs the failsafe
//! state machine.
//!
//! ## What the planner loop must never do
//! Block on a lock held by a lower-priority thread, allocate in steady state, or wait for inference.
#![warn(missing_docs)]

pub mod clock;
pub mod config;
pub mod control;
pub mod executive;
pub mod failsafe;
pub mod fly;
pub mod loop_core;
pub mod mapping;
pub mod mission;
pub mod params;
pub mod paths;
pub mod preflight;
pub mod reference;
pub mod sched;
pub mod slot;
pub mod stack;
pub mod stats;
pub mod status;
pub mod summary;
pub mod ulog;
