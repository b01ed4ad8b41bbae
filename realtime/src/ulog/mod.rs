//! The flight log in PX4's ULog format.
//!
//! ## Overview
//! - [`Record`]: what producers log — fixed-size `Copy` values, so logging never allocates.
//! - [`format`]: the ULog wire format (header, flag bits, format/info/parameter/add-logged/data/
//!   logging/dropout messages) and the topic definitions of the records.
//! - [`writer::UlogWriter`]: writes a ULog file to any `io::Write`.
//! - [`read`]: the reader (framing, formats, the PX4 topics the replay uses), on the same
//!   format definition ([`format::MAGIC`], [`format::msg_type`]).
//! - [`logger::FlightLogger`] / [`logger::LogSink`]: the logger thread and its producer handle.
//!   Producers push into a bounded lock-free queue and never block (full: the record is dropped
//!   and counted); the thread writes and flushes at least every `flush_interval`, so a `kill -9`
//!   loses at most that much. See `docs/flight_log.md`.
//!
//! ## Topics
//! | topic | record | content |
//! | --- | --- | --- |
//! | `vehicle_state` | [`VehicleStateRec`] | position/velocity ENU, attitude quaternion ENU<-FLU (w, x, y, z) |
//! | `setpoint` | [`SetpointRec`] | position/velocity/acceleration ENU, yaw, yaw rate, failsafe mode |
//! | `active_trajectory` | [`TrajectoryRec`] | B-spline control points, chunked by [`TRAJ_MAX_POINTS`] |
//! | `reference_polyline` | [`PolylineRec`] | polyline points, chunked by [`POLY_MAX_POINTS`] |
//! | `stage_timing` | [`TimingRec`] | one measured duration of a [`crate::stats::Stage`] |
//! | `failsafe_event` | [`FailsafeRec`] | a failsafe mode change and its cause |
//! | logging messages (`L`) | [`LogRec`] | text with a syslog level |
//!
//! All timestamps are microseconds on the executive's clock (`CLOCK_MONOTONIC` in flight).

pub mod format;
pub mod logger;
pub mod read;
pub mod tick;
pub mod writer;

use crate::failsafe::FailsafeEvent;
use crate::stats::Stage;

/// Control points per `active_trajectory` message (longer trajectories span several messages).
pub const TRAJ_MAX_POINTS: usize = 32;
/// Points per `reference_polyline` message (longer polylines span several messages).
pub const POLY_MAX_POINTS: usize = 32;
/// Bytes of text a [`LogRec`] carries (longer text is cut at a character boundary).
pub const LOG_TEXT_MAX: usize = 120;

/// Vehicle state (odometry), world ENU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleStateRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// Position ENU, m.
    pub p_enu_m: [f32; 3],
    /// Velocity ENU, m/s.
    pub v_enu_mps: [f32; 3],
    /// Attitude, rotation body FLU -> world ENU, (w, x, y, z).
    pub q_enu_flu_wxyz: [f32; 4],
}

/// A setpoint sent (or due) to PX4, world ENU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetpointRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// Position ENU, m.
    pub p_enu_m: [f32; 3],
    /// Velocity ENU, m/s.
    pub v_enu_mps: [f32; 3],
    /// Acceleration ENU, m/s^2.
    pub a_enu_mps2: [f32; 3],
    /// Yaw (ENU, from east, counter-clockwise), rad.
    pub yaw_rad: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f32,
    /// Failsafe mode when it was produced (`FailsafeMode as u8`).
    pub mode: u8,
    /// 1 when it was sent to PX4, 0 when commanding was off.
    pub sent: u8,
}

/// A chunk of the active trajectory's control points (uniform cubic B-spline).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// Start time of the spline on the executive clock, us.
    pub t_start_us: u64,
    /// Identifier of the trajectory (replan counter).
    pub trajectory_id: u32,
    /// Knot interval, s.
    pub knot_interval_s: f32,
    /// Control points of the whole trajectory.
    pub total_points: u16,
    /// Index of this chunk's first point in the whole trajectory.
    pub offset: u16,
    /// Valid points in this chunk.
    pub count: u8,
    /// Control points ENU, m (first `count` valid, the rest zero).
    pub points_enu_m: [[f32; 3]; TRAJ_MAX_POINTS],
}

/// A chunk of a reference polyline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolylineRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// Identifier of the polyline.
    pub polyline_id: u32,
    /// Points of the whole polyline.
    pub total_points: u16,
    /// Index of this chunk's first point in the whole polyline.
    pub offset: u16,
    /// Valid points in this chunk.
    pub count: u8,
    /// Points ENU, m (first `count` valid, the rest zero).
    pub points_enu_m: [[f32; 3]; POLY_MAX_POINTS],
}

/// One measured duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingRec {
    /// Timestamp (end of the measured interval), us.
    pub timestamp_us: u64,
    /// Duration, us.
    pub duration_us: f32,
    /// The stage.
    pub stage: Stage,
    /// 1 when the stage exceeded its budget or deadline.
    pub over_budget: u8,
}

/// A failsafe mode change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FailsafeRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// The event.
    pub event: FailsafeEvent,
}

/// Syslog-style levels of logging messages (ULog stores them as ASCII '0'..'7').
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum LogLevel {
    /// System unusable.
    Emergency = 0,
    /// Immediate action needed.
    Alert = 1,
    /// Critical.
    Critical = 2,
    /// Error.
    Error = 3,
    /// Warning.
    Warning = 4,
    /// Notice.
    Notice = 5,
    /// Information.
    Info = 6,
    /// Debug.
    Debug = 7,
}

/// A text message with a fixed-size buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRec {
    /// Timestamp, us.
    pub timestamp_us: u64,
    /// Level.
    pub level: LogLevel,
    len: u8,
    text: [u8; LOG_TEXT_MAX],
}

impl LogRec {
    /// A message; text longer than [`LOG_TEXT_MAX`] bytes is cut at a character boundary.
    /// Never allocates.
    pub fn new(timestamp_us: u64, level: LogLevel, text: &str) -> Self {
        let mut n = text.len().min(LOG_TEXT_MAX);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        let mut buf = [0u8; LOG_TEXT_MAX];
        buf[..n].copy_from_slice(&text.as_bytes()[..n]);
        LogRec {
            timestamp_us,
            level,
            len: n as u8,
            text: buf,
        }
    }

    /// The text.
    pub fn text(&self) -> &str {
        std::str::from_utf8(&self.text[..self.len as usize]).unwrap_or("")
    }
}

/// Anything the flight log records. Fixed size and `Copy`: pushing one never allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    /// `vehicle_state`.
    VehicleState(VehicleStateRec),
    /// `setpoint`.
    Setpoint(SetpointRec),
    /// `active_trajectory` (one chunk).
    Trajectory(TrajectoryRec),
    /// `reference_polyline` (one chunk).
    Polyline(PolylineRec),
    /// `stage_timing`.
    Timing(TimingRec),
    /// `failsafe_event`.
    Failsafe(FailsafeRec),
    /// A logging message.
    Log(LogRec),
}

impl Record {
    /// The record's timestamp, us.
    pub fn timestamp_us(&self) -> u64 {
        match self {
            Record::VehicleState(r) => r.timestamp_us,
            Record::Setpoint(r) => r.timestamp_us,
            Record::Trajectory(r) => r.timestamp_us,
            Record::Polyline(r) => r.timestamp_us,
            Record::Timing(r) => r.timestamp_us,
            Record::Failsafe(r) => r.timestamp_us,
            Record::Log(r) => r.timestamp_us,
        }
    }
}

impl From<FailsafeEvent> for Record {
    /// A `failsafe_event` record stamped with the event's time.
    fn from(event: FailsafeEvent) -> Self {
        Record::Failsafe(FailsafeRec {
            timestamp_us: event.at_ns / 1000,
            event,
        })
    }
}

/// Chunks of `points` as `reference_polyline` records ([`POLY_MAX_POINTS`] points each, at most
/// `u16::MAX` points in all). Never allocates.
pub fn polyline_chunks(
    timestamp_us: u64,
    polyline_id: u32,
    points_enu_m: &[[f32; 3]],
) -> impl Iterator<Item = PolylineRec> + '_ {
    let pts = &points_enu_m[..points_enu_m.len().min(u16::MAX as usize)];
    let total = pts.len() as u16;
    pts.chunks(POLY_MAX_POINTS).enumerate().map(move |(k, c)| {
        let mut p = [[0.0f32; 3]; POLY_MAX_POINTS];
        p[..c.len()].copy_from_slice(c);
        PolylineRec {
            timestamp_us,
            polyline_id,
            total_points: total,
            offset: (k * POLY_MAX_POINTS) as u16,
            count: c.len() as u8,
            points_enu_m: p,
        }
    })
}

/// Chunks of a trajectory's control points as `active_trajectory` records ([`TRAJ_MAX_POINTS`]
/// points each, at most `u16::MAX` points in all). Never allocates.
pub fn trajectory_chunks(
    timestamp_us: u64,
    trajectory_id: u32,
    t_start_us: u64,
    knot_interval_s: f32,
    control_points_enu_m: &[[f32; 3]],
) -> impl Iterator<Item = TrajectoryRec> + '_ {
    let pts = &control_points_enu_m[..control_points_enu_m.len().min(u16::MAX as usize)];
    let total = pts.len() as u16;
    pts.chunks(TRAJ_MAX_POINTS).enumerate().map(move |(k, c)| {
        let mut p = [[0.0f32; 3]; TRAJ_MAX_POINTS];
        p[..c.len()].copy_from_slice(c);
        TrajectoryRec {
            timestamp_us,
            t_start_us,
            trajectory_id,
            knot_interval_s,
            total_points: total,
            offset: (k * TRAJ_MAX_POINTS) as u16,
            count: c.len() as u8,
            points_enu_m: p,
        }
    })
}
