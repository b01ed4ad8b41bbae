//! # px4sim — a simulated PX4 that speaks real MAVLink
//!
//! ## Overview
//! The peer the stack flies against in `hil`: a quadrotor rigid body ([`dynamics`]) under a
//! PX4-like cascaded controller ([`controller`]) with PX4's commander rules ([`commander`]:
//! OFFBOARD only after a setpoint stream, take-off ramp, AUTO_LAND, the offboard-loss failsafe,
//! AUTO_RTL in [`rtl`]), PX4's EVENT messages ([`events`]),
//! GPS-like seeded estimate noise ([`noise`]), and PX4's MAVLink behaviour ([`core`]: heartbeat
//! with custom_mode, COMMAND_ACKs, telemetry at PX4's rates, latency). [`mavlink_peer`] puts it on
//! a wire (UDP with PX4 SITL's ports, or a pty/serial device), in lockstep or in real time
//! ([`realtime_runner`]: late start, kill and reboot).
//! [`response`] replays the setpoint schedule of a real PX4 SITL flight and computes the same
//! step-response figures, for calibration.
//!
//! ## Why
//! Everything runs on a simulated clock handed in by the caller (`step(dt_s)`), so a flight is
//! deterministic (same seed -> byte-identical telemetry) and runs faster than real time.
//!
//! ## Frames
//! This module models PX4 itself: world NED, body FRD, exactly as on the wire.

pub mod commander;
pub mod controller;
pub mod core;
pub mod dynamics;
pub mod events;
pub mod mavlink_peer;
pub mod noise;
pub mod realtime_runner;
pub mod response;
pub mod response_data;
pub mod rtl;
pub mod svg_overlay;

pub use self::commander::{
    CommandOutcome, CommanderParams, LandedState, NavMode, OffboardLossAction, SimPx4,
    SystemStatus, TakeoffState, VehicleSimConfig,
};
pub use self::controller::{ControllerParams, Setpoint};
pub use self::core::{SimPx4Config, SimPx4Core, SimPx4Stats, TelemetryRates};
pub use self::dynamics::VehicleParams;
pub use self::events::Px4Event;
pub use self::mavlink_peer::{is_position_telemetry, LinkError, SimPx4Link, Transport};
pub use self::noise::NoiseConfig;
pub use self::realtime_runner::{spawn_realtime, RealtimeConfig, RealtimeHandle, RealtimeStatus};
pub use self::response::{calibrate, response_figures, Calibration, ResponseFigures};
pub use self::rtl::{RtlParams, RtlPhase};
