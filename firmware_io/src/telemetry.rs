//! Telemetry decode: one decoded MAVLink message -> updates of [`VehicleState`] (ENU/FLU).
//!
//! Pure: the receive time is handed in. Only the messages the stack uses are decoded; the rest
//! return `false` from [`apply_message`].

use mavlink::dialects::common::{MavFrame, MavLandedState, MavMessage, MavModeFlag};
use nalgebra::{Quaternion, UnitQuaternion};

use crate::codec::{FrameParser, Parsed};
use crate::frames::{frd_to_flu, ned_to_enu, q_ned_frd_to_enu_flu, Vec3};
use crate::state::{CommandAck, LandedState, Px4Mode, VehicleState};

/// Applies one autopilot message to `state`; returns whether it was a message this crate decodes.
/// `our_system_id` filters COMMAND_ACKs meant for someone else.
pub fn apply_message(
    state: &mut VehicleState,
    msg: &MavMessage,
    rx_ns: u64,
    our_system_id: u8,
) -> bool {
    match msg {
        MavMessage::HEARTBEAT(h) => {
            let hb = &mut state.heartbeat;
            hb.rx_ns = Some(rx_ns);
            hb.armed = h
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            hb.custom_mode = h.custom_mode;
            hb.mode = Px4Mode::from_custom_mode(h.custom_mode);
            hb.system_status = h.system_status as u8;
            hb.count = hb.count.wrapping_add(1);
        }
        MavMessage::LOCAL_POSITION_NED(m) => {
            let k = &mut state.local_position;
            k.time_boot_ms = m.time_boot_ms;
            k.rx_ns = Some(rx_ns);
            k.p_enu_m = ned_to_enu(&Vec3::new(f64::from(m.x), f64::from(m.y), f64::from(m.z)));
            k.v_enu_mps = ned_to_enu(&Vec3::new(
                f64::from(m.vx),
                f64::from(m.vy),
                f64::from(m.vz),
            ));
        }
        MavMessage::ATTITUDE_QUATERNION(m) => {
            let a = &mut state.attitude;
            a.time_boot_ms = m.time_boot_ms;
            a.rx_ns = Some(rx_ns);
            a.q_enu_flu = q_ned_frd_to_enu_flu(
                f64::from(m.q1),
                f64::from(m.q2),
                f64::from(m.q3),
                f64::from(m.q4),
            );
            a.w_flu_radps = frd_to_flu(&Vec3::new(
                f64::from(m.rollspeed),
                f64::from(m.pitchspeed),
                f64::from(m.yawspeed),
            ));
        }
        MavMessage::ODOMETRY(m) => {
            let time_boot_ms = (m.time_usec / 1000) as u32;
            let q = m.q.map(f64::from);
            let q_ned_frd =
                UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
            let v = Vec3::new(f64::from(m.vx), f64::from(m.vy), f64::from(m.vz));
            // MAVLink: velocity is in child_frame_id; PX4 sends BODY_FRD.
            let v_ned = match m.child_frame_id {
                MavFrame::MAV_FRAME_BODY_FRD => q_ned_frd * v,
                _ => v,
            };
            let k = &mut state.odometry;
            k.time_boot_ms = time_boot_ms;
            k.rx_ns = Some(rx_ns);
            k.p_enu_m = ned_to_enu(&Vec3::new(f64::from(m.x), f64::from(m.y), f64::from(m.z)));
            k.v_enu_mps = ned_to_enu(&v_ned);
            let a = &mut state.odometry_attitude;
            a.time_boot_ms = time_boot_ms;
            a.rx_ns = Some(rx_ns);
            a.q_enu_flu = q_ned_frd_to_enu_flu(q[0], q[1], q[2], q[3]);
            a.w_flu_radps = frd_to_flu(&Vec3::new(
                f64::from(m.rollspeed),
                f64::from(m.pitchspeed),
                f64::from(m.yawspeed),
            ));
        }
        MavMessage::EXTENDED_SYS_STATE(m) => {
            state.landed = match m.landed_state {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND => LandedState::OnGround,
                MavLandedState::MAV_LANDED_STATE_IN_AIR => LandedState::InAir,
                MavLandedState::MAV_LANDED_STATE_TAKEOFF => LandedState::Takeoff,
                MavLandedState::MAV_LANDED_STATE_LANDING => LandedState::Landing,
                _ => LandedState::Undefined,
            };
        }
        MavMessage::SYS_STATUS(m) => {
            let b = &mut state.battery;
            b.rx_ns = Some(rx_ns);
            b.voltage_v =
                (m.voltage_battery != u16::MAX).then(|| f64::from(m.voltage_battery) / 1000.0);
            b.current_a = (m.current_battery >= 0).then(|| f64::from(m.current_battery) / 100.0);
            b.remaining_pct = u8::try_from(m.battery_remaining).ok();
        }
        MavMessage::COMMAND_ACK(m) => {
            if m.target_system != 0 && m.target_system != our_system_id {
                return false;
            }
            state.last_ack = Some(CommandAck {
                rx_ns,
                command: m.command as u32 as u16,
                result: m.result as u8,
            });
        }
        _ => return false,
    }
    true
}

/// What [`decode_stream`] saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeSummary {
    /// Frames with a valid CRC.
    pub frames: u64,
    /// Frames applied to the state.
    pub applied: u64,
    /// Bytes or start bytes dropped.
    pub skipped: u64,
}

/// Parses a raw MAVLink byte stream (concatenated frames, e.g. the payload of a UDP capture) with
/// the link's parser and decodes every frame of `autopilot` = (sysid, compid) into `state`,
/// exactly as [`crate::Link::poll`] does after receive.
pub fn decode_stream(
    bytes: &[u8],
    parser: &mut FrameParser,
    state: &mut VehicleState,
    autopilot: (u8, u8),
) -> DecodeSummary {
    let mut s = DecodeSummary::default();
    let mut off = 0;
    while off < bytes.len() {
        off += parser.push(&bytes[off..]);
        while let Some(p) = parser.next_frame() {
            match p {
                Parsed::Frame(f) => {
                    s.frames += 1;
                    if (f.system_id(), f.component_id()) == autopilot {
                        if let Ok(msg) = f.decode() {
                            if apply_message(state, &msg, 0, 255) {
                                s.applied += 1;
                            }
                        }
                    }
                }
                Parsed::Skipped { .. } => s.skipped += 1,
            }
        }
    }
    s
}
