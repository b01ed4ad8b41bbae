//! # firmware_io — the MAVLink 2 link to PX4
//!
//! ## Overview
//! Owns the connection to the autopilot (serial on the vehicle computer, UDP for SITL), the OFFBOARD
//! protocol as PX4 implements it, telemetry decode into a typed vehicle state, and message signing.
//!
//! - [`Link`] (`link.rs`): open a [`LinkConfig`], `poll` telemetry into a [`VehicleState`], send
//!   setpoints, heartbeats and commands. Transports in `url.rs`, framing and signing in `codec.rs`.
//! - [`Offboard`] (`offboard.rs`): the pure OFFBOARD state machine (prestream, set mode, arm,
//!   active, loss detection, land).
//! - [`Setpoint`] (`setpoint.rs`), [`VehicleState`] (`state.rs`), decode in `telemetry.rs`,
//!   the UDP peer rule in `peer.rs`, frame conversions in `frames.rs`, heartbeat/health in `heartbeat.rs`, `.tlog` reading in `tlog.rs`.
//!
//! ## Frames
//! Everything that leaves this crate is ENU (world) / FLU (body). PX4's NED/FRD exists only inside
//! this crate, at the wire.
//!
//! ## What this crate must never do
//! Plan, read a wall clock inside protocol logic (time is handed in), or allocate per message in
//! steady state.
#![warn(missing_docs)]

#[cfg(feature = "bench")]
pub mod bench_api;
pub mod codec;
pub mod config;
pub mod error;
pub mod frames;
pub mod heartbeat;
pub mod link;
pub mod offboard;
pub mod peer;
pub mod setpoint;
pub mod state;
pub mod telemetry;
pub mod time;
pub mod tlog;
pub mod url;

pub use config::{load_signing_key, LinkConfig, SigningSetup};
pub use error::LinkError;
pub use frames::Vec3;
pub use heartbeat::Health;
pub use link::{Link, LinkStats};
/// The MAVLink common dialect this crate speaks (re-exported for callers that build messages).
pub use mavlink::dialects::common;
pub use offboard::{
    Command, FailReason, LostReason, Offboard, OffboardConfig, Output as OffboardOutput, Phase,
};
pub use setpoint::Setpoint;
pub use state::{LandedState, Px4Mode, VehicleState};
pub use url::LinkUrl;
