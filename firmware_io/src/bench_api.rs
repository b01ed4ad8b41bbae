//! Entry points for throughput measurement (`benches/link.rs`, `imagineuav bench link`).

use crate::codec::{Encoder, FrameParser, Parsed};
use crate::frames::Vec3;
use crate::setpoint::Setpoint;
use crate::state::VehicleState;
use crate::telemetry::apply_message;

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

/// The setpoint used by the encode benchmark (pos + vel + acc + yaw).
pub fn bench_setpoint(i: u32) -> Setpoint {
    let t = f64::from(i) * 0.02;
    Setpoint {
        p_enu_m: Vec3::new(3.0 * t.cos(), 3.0 * t.sin(), 3.0),
        v_enu_mps: Some(Vec3::new(-1.5 * t.sin(), 1.5 * t.cos(), 0.0)),
        a_enu_mps2: Some(Vec3::new(-0.75 * t.cos(), -0.75 * t.sin(), 0.0)),
        yaw_enu_rad: Some(t),
        yaw_rate_enu_radps: None,
    }
}

/// Encodes `n` setpoints with `enc`; returns the total bytes produced.
pub fn encode_setpoints(enc: &mut Encoder, n: u32) -> usize {
    let mut total = 0;
    for i in 0..n {
        let msg = bench_setpoint(i).to_message(i, 1, 1);
        total += enc.encode(&msg, u64::from(i)).len();
    }
    total
}
