//! The flight-log records of one executive tick, built the same way by both drivers (`fly` and
//! the lockstep [`crate::stack::Stack`] used by `hil`). Allocation-free: fixed-size records.

use super::logger::LogSink;
use super::{FailsafeRec, Record, SetpointRec, TimingRec, VehicleStateRec};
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
