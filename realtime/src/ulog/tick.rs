//! The flight-log records of one executive tick, pushed by the tick core
//! ([`crate::loop_core::LoopCore`]) that both drivers run (`fly` and the lockstep
//! [`crate::stack::Stack`] used by `hil`). Allocation-free: fixed-size records.

use super::logger::LogSink;
use super::{
    FailsafeRec, PolylineRec, Record, SetpointRec, TimingRec, TrajectoryRec, VehicleStateRec,
    POLY_MAX_POINTS, TRAJ_MAX_POINTS,
};
use crate::executive::backend::PlanResult;
use crate::executive::{ReplanReport, TickOutput, VehicleSnapshot};
use crate::stats::Stage;
use planner::Vec3;

fn f3(v: &Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The vehicle state as received (attitude from its yaw: the snapshot carries no roll/pitch).
pub fn push_vehicle_state(sink: &LogSink, s: &VehicleSnapshot) {
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, s.yaw_enu_rad);
    sink.push(Record::VehicleState(VehicleStateRec {
        timestamp_us: s.stamp_ns / 1000,
        p_enu_m: f3(&s.p_enu_m),
        v_enu_mps: f3(&s.v_enu_mps),
        q_enu_flu_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
    }));
}

/// The duration of a replan (flagged when it missed its budget).
pub fn push_replan_timing(sink: &LogSink, timestamp_us: u64, r: &ReplanReport) {
    sink.push(Record::Timing(TimingRec {
        timestamp_us,
        duration_us: r.duration_ns as f32 / 1000.0,
        stage: Stage::Replan,
        over_budget: u8::from(r.result == PlanResult::OverBudget),
    }));
}

/// The tick's setpoint (with `sent`: whether it went to PX4 this tick) and its failsafe event.
pub fn push_setpoint_and_event(sink: &LogSink, timestamp_us: u64, out: &TickOutput, sent: bool) {
    if let Some(sp) = out.setpoint {
        sink.push(Record::Setpoint(SetpointRec {
            timestamp_us,
            p_enu_m: f3(&sp.p_enu_m),
            v_enu_mps: f3(&sp.v_enu_mps),
            a_enu_mps2: f3(&sp.a_enu_mps2),
            yaw_rad: sp.yaw_enu_rad as f32,
            yaw_rate_radps: 0.0,
            mode: out.failsafe.mode as u8,
            sent: u8::from(sent),
        }));
    }
    if let Some(event) = out.failsafe.event {
        sink.push(Record::Failsafe(FailsafeRec {
            timestamp_us,
            event,
        }));
    }
}

/// The accepted trajectory `trajectory_id` (uniform cubic B-spline begun at `t_start_us` with
/// knot span `knot_interval_s`) as `active_trajectory` chunks of [`TRAJ_MAX_POINTS`] control
/// points. Converts chunk by chunk on the stack: no allocation.
pub fn push_trajectory(
    sink: &LogSink,
    timestamp_us: u64,
    trajectory_id: u32,
    t_start_us: u64,
    knot_interval_s: f64,
    control_points_enu_m: &[Vec3],
) {
    let pts = &control_points_enu_m[..control_points_enu_m.len().min(u16::MAX as usize)];
    for (k, c) in pts.chunks(TRAJ_MAX_POINTS).enumerate() {
        sink.push(Record::Trajectory(TrajectoryRec {
            timestamp_us,
            t_start_us,
            trajectory_id,
            knot_interval_s: knot_interval_s as f32,
            total_points: pts.len() as u16,
            offset: (k * TRAJ_MAX_POINTS) as u16,
            count: c.len() as u8,
            points_enu_m: padded(c),
        }));
    }
}

/// The chunk as f32 points, zero-padded to `N` (on the stack).
fn padded<const N: usize>(chunk: &[Vec3]) -> [[f32; 3]; N] {
    let mut p = [[0.0f32; 3]; N];
    for (d, v) in p.iter_mut().zip(chunk) {
        *d = f3(v);
    }
    p
}

/// A reference polyline taken in by the executive as `reference_polyline` chunks of
/// [`POLY_MAX_POINTS`] points. No allocation.
pub fn push_reference(sink: &LogSink, timestamp_us: u64, polyline_id: u32, points_enu_m: &[Vec3]) {
    let pts = &points_enu_m[..points_enu_m.len().min(u16::MAX as usize)];
    for (k, c) in pts.chunks(POLY_MAX_POINTS).enumerate() {
        sink.push(Record::Polyline(PolylineRec {
            timestamp_us,
            polyline_id,
            total_points: pts.len() as u16,
            offset: (k * POLY_MAX_POINTS) as u16,
            count: c.len() as u8,
            points_enu_m: padded(c),
        }));
    }
}
