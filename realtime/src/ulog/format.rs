//! The ULog wire format (PX4 "ULog file format", version 1) and our topic definitions.
//!
//! A file is a 16-byte header (`"ULog"` magic `55 4c 6f 67 01 12 35`, version 1, start timestamp
//! u64 us) followed by messages, each `u16 msg_size` (payload bytes, little endian), `u8 msg_type`,
//! payload. The definitions section (`B` flag bits first, then `F` formats, `I` info, `P`
//! parameters) precedes the data section (`A` add-logged, `D` data, `L` logging, `O` dropout).
//! Payloads are packed little-endian in the order of the format string (no padding needed).
//! Encoders append to a caller-owned `Vec<u8>`, which is reused, so steady-state encoding does not
//! allocate once the buffer has grown to the largest message.

use super::{FailsafeRec, LogLevel, PolylineRec, Record, SetpointRec, TimingRec, TrajectoryRec};
use super::{VehicleStateRec, POLY_MAX_POINTS, TRAJ_MAX_POINTS};

/// The first 7 bytes of every ULog file.
pub const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
/// The format version we write.
pub const VERSION: u8 = 1;

/// Message types used here.
pub mod msg_type {
    /// Flag bits.
    pub const FLAG_BITS: u8 = b'B';
    /// Format definition.
    pub const FORMAT: u8 = b'F';
    /// Information key/value.
    pub const INFO: u8 = b'I';
    /// Parameter.
    pub const PARAMETER: u8 = b'P';
    /// Subscription (add logged message).
    pub const ADD_LOGGED: u8 = b'A';
    /// Data.
    pub const DATA: u8 = b'D';
    /// Logging (text).
    pub const LOGGING: u8 = b'L';
    /// Dropout (lost data).
    pub const DROPOUT: u8 = b'O';
}

/// A topic: its ULog message id (also the `A` msg_id, multi_id 0), name and format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Topic {
    /// Message id used in `A` and `D` messages.
    pub msg_id: u16,
    /// Topic name.
    pub name: &'static str,
    /// Format string body (`type name;...`), first field `uint64_t timestamp`.
    pub fields: &'static str,
}

/// `vehicle_state`.
pub const VEHICLE_STATE: Topic = Topic {
    msg_id: 0,
    name: "vehicle_state",
    fields: "uint64_t timestamp;float[3] p_enu_m;float[3] v_enu_mps;float[4] q_enu_flu_wxyz;",
};
/// `setpoint`.
pub const SETPOINT: Topic = Topic {
    msg_id: 1,
    name: "setpoint",
    fields: "uint64_t timestamp;float[3] p_enu_m;float[3] v_enu_mps;float[3] a_enu_mps2;float yaw_rad;float yaw_rate_radps;uint8_t mode;uint8_t sent;",
};
/// `active_trajectory` (arrays sized by [`TRAJ_MAX_POINTS`] = 32).
pub const ACTIVE_TRAJECTORY: Topic = Topic {
    msg_id: 2,
    name: "active_trajectory",
    fields: "uint64_t timestamp;uint64_t t_start_us;uint32_t trajectory_id;float knot_interval_s;uint16_t total_points;uint16_t offset;uint8_t count;float[32] x_enu_m;float[32] y_enu_m;float[32] z_enu_m;",
};
/// `reference_polyline` (arrays sized by [`POLY_MAX_POINTS`] = 32).
pub const REFERENCE_POLYLINE: Topic = Topic {
    msg_id: 3,
    name: "reference_polyline",
    fields: "uint64_t timestamp;uint32_t polyline_id;uint16_t total_points;uint16_t offset;uint8_t count;float[32] x_enu_m;float[32] y_enu_m;float[32] z_enu_m;",
};
/// `stage_timing` (`stage` is `crate::stats::Stage as u8`).
pub const STAGE_TIMING: Topic = Topic {
    msg_id: 4,
    name: "stage_timing",
    fields: "uint64_t timestamp;float duration_us;uint8_t stage;uint8_t over_budget;",
};
/// `failsafe_event` (`from`/`to` are `FailsafeMode as u8`, `cause` is `FailsafeCause as u8`).
pub const FAILSAFE_EVENT: Topic = Topic {
    msg_id: 5,
    name: "failsafe_event",
    fields: "uint64_t timestamp;uint8_t from;uint8_t to;uint8_t cause;",
};

/// Every data topic, in msg_id order.
pub const TOPICS: [Topic; 6] = [
    VEHICLE_STATE,
    SETPOINT,
    ACTIVE_TRAJECTORY,
    REFERENCE_POLYLINE,
    STAGE_TIMING,
    FAILSAFE_EVENT,
];

// The array sizes in the format strings are literal; keep them tied to the constants.
const _: () = assert!(TRAJ_MAX_POINTS == 32 && POLY_MAX_POINTS == 32);

/// The 16-byte file header.
pub fn header(start_timestamp_us: u64) -> [u8; 16] {
    let mut h = [0u8; 16];
    h[..7].copy_from_slice(&MAGIC);
    h[7] = VERSION;
    h[8..].copy_from_slice(&start_timestamp_us.to_le_bytes());
    h
}

/// Start a message of `kind`; returns the offset of its size field (for [`end_msg`]).
fn begin_msg(out: &mut Vec<u8>, kind: u8) -> usize {
    let at = out.len();
    out.extend_from_slice(&[0, 0, kind]);
    at
}

/// Patch the size of the message begun at `at`. A payload over `u16::MAX` bytes is impossible
/// for our fixed topics; longer text (info, logging) is cut by the callers.
fn end_msg(out: &mut [u8], at: usize) {
    let size = (out.len() - at - 3).min(u16::MAX as usize) as u16;
    out[at..at + 2].copy_from_slice(&size.to_le_bytes());
}

fn cut(s: &str, max: usize) -> &[u8] {
    let mut n = s.len().min(max);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    &s.as_bytes()[..n]
}

/// `B`: flag bits, all zero (no appended data, nothing incompatible).
pub fn flag_bits(out: &mut Vec<u8>) {
    let at = begin_msg(out, msg_type::FLAG_BITS);
    out.extend_from_slice(&[0u8; 40]);
    end_msg(out, at);
}

/// `F`: `name:fields`.
pub fn format(out: &mut Vec<u8>, topic: &Topic) {
    let at = begin_msg(out, msg_type::FORMAT);
    out.extend_from_slice(topic.name.as_bytes());
    out.push(b':');
    out.extend_from_slice(topic.fields.as_bytes());
    end_msg(out, at);
}

/// `I`: a string info `char[len] key` = value (value cut to 1000 bytes, key to 200).
pub fn info_str(out: &mut Vec<u8>, key: &str, value: &str) {
    let v = cut(value, 1000);
    let k = format!(
        "char[{}] {}",
        v.len(),
        String::from_utf8_lossy(cut(key, 200))
    );
    let at = begin_msg(out, msg_type::INFO);
    out.push(k.len() as u8);
    out.extend_from_slice(k.as_bytes());
    out.extend_from_slice(v);
    end_msg(out, at);
}

/// `P`: a float parameter `float key` = value (key cut to 200 bytes).
pub fn param_f32(out: &mut Vec<u8>, key: &str, value: f32) {
    let k = format!("float {}", String::from_utf8_lossy(cut(key, 200)));
    let at = begin_msg(out, msg_type::PARAMETER);
    out.push(k.len() as u8);
    out.extend_from_slice(k.as_bytes());
    out.extend_from_slice(&value.to_le_bytes());
    end_msg(out, at);
}

/// `P`: an integer parameter `int32_t key` = value (key cut to 200 bytes).
pub fn param_i32(out: &mut Vec<u8>, key: &str, value: i32) {
    let k = format!("int32_t {}", String::from_utf8_lossy(cut(key, 200)));
    let at = begin_msg(out, msg_type::PARAMETER);
    out.push(k.len() as u8);
    out.extend_from_slice(k.as_bytes());
    out.extend_from_slice(&value.to_le_bytes());
    end_msg(out, at);
}

/// `A`: subscribe `topic` as multi_id 0 with msg_id `topic.msg_id`.
pub fn add_logged(out: &mut Vec<u8>, topic: &Topic) {
    let at = begin_msg(out, msg_type::ADD_LOGGED);
    out.push(0);
    out.extend_from_slice(&topic.msg_id.to_le_bytes());
    out.extend_from_slice(topic.name.as_bytes());
    end_msg(out, at);
}

/// `L`: a text message; ULog stores the level as ASCII `'0' + level`. Text cut to 2000 bytes.
pub fn logging(out: &mut Vec<u8>, level: LogLevel, timestamp_us: u64, text: &str) {
    let at = begin_msg(out, msg_type::LOGGING);
    out.push(b'0' + level as u8);
    out.extend_from_slice(&timestamp_us.to_le_bytes());
    out.extend_from_slice(cut(text, 2000));
    end_msg(out, at);
}

/// `O`: `duration_ms` of data lost.
pub fn dropout(out: &mut Vec<u8>, duration_ms: u16) {
    let at = begin_msg(out, msg_type::DROPOUT);
    out.extend_from_slice(&duration_ms.to_le_bytes());
    end_msg(out, at);
}

fn f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn xyz_arrays<const N: usize>(out: &mut Vec<u8>, pts: &[[f32; 3]; N]) {
    for axis in 0..3 {
        for p in pts.iter() {
            out.extend_from_slice(&p[axis].to_le_bytes());
        }
    }
}

/// `D` for a record (a [`Record::Log`] becomes an `L` message instead).
pub fn record(out: &mut Vec<u8>, r: &Record) {
    let data = |out: &mut Vec<u8>, t: &Topic| {
        let at = begin_msg(out, msg_type::DATA);
        out.extend_from_slice(&t.msg_id.to_le_bytes());
        at
    };
    match r {
        Record::VehicleState(VehicleStateRec {
            timestamp_us,
            p_enu_m,
            v_enu_mps,
            q_enu_flu_wxyz,
        }) => {
            let at = data(out, &VEHICLE_STATE);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            f32s(out, p_enu_m);
            f32s(out, v_enu_mps);
            f32s(out, q_enu_flu_wxyz);
            end_msg(out, at);
        }
        Record::Setpoint(s) => {
            let SetpointRec {
                timestamp_us,
                p_enu_m,
                v_enu_mps,
                a_enu_mps2,
                yaw_rad,
                yaw_rate_radps,
                mode,
                sent,
            } = s;
            let at = data(out, &SETPOINT);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            f32s(out, p_enu_m);
            f32s(out, v_enu_mps);
            f32s(out, a_enu_mps2);
            f32s(out, &[*yaw_rad, *yaw_rate_radps]);
            out.extend_from_slice(&[*mode, *sent]);
            end_msg(out, at);
        }
        Record::Trajectory(t) => {
            let TrajectoryRec {
                timestamp_us,
                t_start_us,
                trajectory_id,
                knot_interval_s,
                total_points,
                offset,
                count,
                points_enu_m,
            } = t;
            let at = data(out, &ACTIVE_TRAJECTORY);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            out.extend_from_slice(&t_start_us.to_le_bytes());
            out.extend_from_slice(&trajectory_id.to_le_bytes());
            out.extend_from_slice(&knot_interval_s.to_le_bytes());
            out.extend_from_slice(&total_points.to_le_bytes());
            out.extend_from_slice(&offset.to_le_bytes());
            out.push(*count);
            xyz_arrays(out, points_enu_m);
            end_msg(out, at);
        }
        Record::Polyline(p) => {
            let PolylineRec {
                timestamp_us,
                polyline_id,
                total_points,
                offset,
                count,
                points_enu_m,
            } = p;
            let at = data(out, &REFERENCE_POLYLINE);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            out.extend_from_slice(&polyline_id.to_le_bytes());
            out.extend_from_slice(&total_points.to_le_bytes());
            out.extend_from_slice(&offset.to_le_bytes());
            out.push(*count);
            xyz_arrays(out, points_enu_m);
            end_msg(out, at);
        }
        Record::Timing(TimingRec {
            timestamp_us,
            duration_us,
            stage,
            over_budget,
        }) => {
            let at = data(out, &STAGE_TIMING);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            out.extend_from_slice(&duration_us.to_le_bytes());
            out.extend_from_slice(&[*stage as u8, *over_budget]);
            end_msg(out, at);
        }
        Record::Failsafe(FailsafeRec {
            timestamp_us,
            event,
        }) => {
            let at = data(out, &FAILSAFE_EVENT);
            out.extend_from_slice(&timestamp_us.to_le_bytes());
            out.extend_from_slice(&[event.from as u8, event.to as u8, event.cause as u8]);
            end_msg(out, at);
        }
        Record::Log(l) => logging(out, l.level, l.timestamp_us, l.text()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes a format string declares (basic types only).
    fn declared_size(fields: &str) -> usize {
        fields
            .split(';')
            .filter(|f| !f.is_empty())
            .map(|f| {
                let ty = f.split(' ').next().unwrap_or("");
                let (base, n) = match ty.find('[') {
                    Some(i) => (&ty[..i], ty[i + 1..ty.len() - 1].parse::<usize>().unwrap()),
                    None => (ty, 1),
                };
                let sz = match base {
                    "uint64_t" | "int64_t" | "double" => 8,
                    "uint32_t" | "int32_t" | "float" => 4,
                    "uint16_t" | "int16_t" => 2,
                    _ => 1,
                };
                sz * n
            })
            .sum()
    }

    #[test]
    fn payload_sizes_match_formats() {
        use crate::failsafe::{FailsafeCause, FailsafeEvent, FailsafeMode};
        let ev = FailsafeEvent {
            at_ns: 0,
            from: FailsafeMode::Nominal,
            to: FailsafeMode::Hold,
            cause: FailsafeCause::InferenceDead,
        };
        let recs = [
            Record::VehicleState(VehicleStateRec::default()),
            Record::Setpoint(SetpointRec::default()),
            Record::Trajectory(
                super::super::trajectory_chunks(1, 2, 3, 0.5, &[[1.0; 3]])
                    .next()
                    .unwrap(),
            ),
            Record::Polyline(
                super::super::polyline_chunks(1, 2, &[[1.0; 3]])
                    .next()
                    .unwrap(),
            ),
            Record::Timing(TimingRec {
                timestamp_us: 1,
                duration_us: 2.0,
                stage: crate::stats::Stage::Tick,
                over_budget: 0,
            }),
            Record::Failsafe(FailsafeRec {
                timestamp_us: 1,
                event: ev,
            }),
        ];
        for (r, t) in recs.iter().zip(TOPICS.iter()) {
            let mut out = Vec::new();
            record(&mut out, r);
            let size = u16::from_le_bytes([out[0], out[1]]) as usize;
            assert_eq!(out[2], b'D');
            assert_eq!(size, out.len() - 3);
            assert_eq!(size - 2, declared_size(t.fields), "topic {}", t.name);
            assert_eq!(u16::from_le_bytes([out[3], out[4]]), t.msg_id);
        }
    }

    #[test]
    fn header_bytes() {
        let h = header(0x0102);
        assert_eq!(&h[..8], &[0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 0x01]);
        assert_eq!(u64::from_le_bytes(h[8..].try_into().unwrap()), 0x0102);
    }
}
