//! # ulog_read — reading real PX4 ULog flight logs
//!
//! ## Overview
//! Reads a PX4 `.ulg` file into the time-ordered streams the replay needs:
//! `vehicle_local_position` (position, velocity, acceleration, heading, validity flags),
//! `vehicle_attitude` (quaternion) and `vehicle_status.nav_state`, plus a few header facts.
//! [`state_stream`] merges them into an ENU/FLU state stream.
//!
//! ## Why our own reader
//! The `px4-ulog` crate parses these logs correctly and quickly, but it reports neither the byte
//! offset of a failure nor does it promise not to panic on garbage (it asserts on internal
//! buffer invariants). The house rule is that bad input gives an error naming the byte offset, so
//! the framing and the few payloads we need are decoded here, every access bounds-checked; the
//! `px4-ulog` crate stays the independent check in the tests (same message counts and values).
//!
//! ## Frames
//! PX4 logs NED positions and FRD->NED quaternions. The raw samples keep PX4's frame (the field
//! names say `_ned`); [`state_stream`] is the one place that converts to ENU/FLU:
//! `x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned`, `yaw_enu = pi/2 - heading_ned`.

mod format;
mod framing;
mod stream;

pub use format::{parse_format, FieldDef};
pub use framing::{parse_header, FileHeader, MAGIC};
pub use stream::{ned_to_enu, q_ned_frd_to_enu_flu, state_stream, StateSample};

/// The topic the state stream is built from (instance 0): a log without samples of it has no
/// state to replay.
pub const STATE_TOPIC: &str = "vehicle_local_position";

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use format::{FieldSlot, Formats};
use framing::{le_u16, MessageIter};

/// Why a log could not be read. Every variant that concerns the file's content names the byte
/// offset where the problem was found.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UlogError {
    /// The file could not be opened or read.
    #[error("cannot read ULog {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file ends in the middle of a message.
    #[error("ULog truncated at byte offset {offset}: the {what} needs {needed} bytes, only {available} left")]
    Truncated {
        /// Offset of the message (or header) that is cut off.
        offset: u64,
        /// Bytes that message needs, header included.
        needed: u64,
        /// Bytes left in the file from `offset`.
        available: u64,
        /// What was being read.
        what: &'static str,
    },
    /// The bytes at `offset` are not a valid ULog message.
    #[error("ULog corrupt at byte offset {offset}: {what}")]
    Corrupt {
        /// Offset of the offending message header.
        offset: u64,
        /// What is wrong.
        what: String,
    },
}

impl UlogError {
    /// The byte offset the error refers to, when it concerns the file content.
    pub fn offset(&self) -> Option<u64> {
        match self {
            Self::Io { .. } => None,
            Self::Truncated { offset, .. } | Self::Corrupt { offset, .. } => Some(*offset),
        }
    }
}

/// How [`read_file`]/[`read_bytes`] treat a log whose tail is cut off or corrupt.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// `false` (default): any framing error is returned as an error. `true`: an error after the
    /// header ends the read and the samples before it are returned, with [`LogEnd::Partial`]
    /// naming the byte offset of the first message that could not be read (a message cut off by
    /// the end of the file, or the first invalid one); every message before it is kept. A bad
    /// file header (shorter than 16 bytes, wrong magic) and I/O errors are errors either way.
    pub keep_partial: bool,
}

/// How the read ended.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum LogEnd {
    /// Every byte was a valid message.
    #[default]
    Complete,
    /// The read stopped at `offset` (only with [`ReadOptions::keep_partial`]).
    Partial {
        /// Byte offset where reading stopped.
        offset: u64,
        /// The error text.
        reason: String,
    },
}

/// One `vehicle_local_position` sample, in PX4's local NED frame (m, m/s, m/s^2, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPositionNed {
    /// PX4 timestamp, µs since boot.
    pub t_us: u64,
    /// Position north, east, down (m).
    pub p_ned_m: [f64; 3],
    /// Velocity NED (m/s), where logged.
    pub v_ned_mps: Option<[f64; 3]>,
    /// Acceleration NED (m/s^2), where logged.
    pub a_ned_mps2: Option<[f64; 3]>,
    /// Heading (yaw from north, clockwise, rad), `heading` or the older `yaw` field.
    pub heading_ned_rad: Option<f64>,
    /// `xy_valid` where logged.
    pub xy_valid: Option<bool>,
    /// `z_valid` where logged.
    pub z_valid: Option<bool>,
    /// `v_xy_valid` where logged.
    pub v_xy_valid: Option<bool>,
}

/// One `vehicle_attitude` sample: rotation body FRD -> world NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeNed {
    /// PX4 timestamp, µs since boot.
    pub t_us: u64,
    /// Quaternion (w, x, y, z), FRD -> NED, as logged (not renormalised).
    pub q_wxyz: [f64; 4],
}

/// One `vehicle_status` sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NavStateSample {
    /// PX4 timestamp, µs since boot.
    pub t_us: u64,
    /// PX4 `nav_state` (14 OFFBOARD, 17 AUTO_TAKEOFF, 18 AUTO_LAND, ...).
    pub nav_state: u8,
}

/// What [`read_file`] extracts from a log. Streams are sorted by timestamp (stable).
#[derive(Debug, Clone, Default)]
pub struct UlogStreams {
    /// File format version byte.
    pub version: u8,
    /// Logging start time, µs.
    pub start_timestamp_us: u64,
    /// `vehicle_local_position` instance 0.
    pub local_position: Vec<LocalPositionNed>,
    /// Whether the log subscribes [`STATE_TOPIC`] instance 0 at all (an add-logged message for
    /// it was read), whether or not any sample of it follows.
    pub local_position_subscribed: bool,
    /// `vehicle_attitude` instance 0.
    pub attitude: Vec<AttitudeNed>,
    /// `vehicle_status` instance 0.
    pub nav_state: Vec<NavStateSample>,
    /// Every message framed, all types.
    pub message_count: u64,
    /// Data messages, all topics.
    pub data_message_count: u64,
    /// Dropout messages and their total duration (ms).
    pub dropouts: (u32, u64),
    /// Largest timestamp seen in any data or logging message, µs.
    pub last_timestamp_us: u64,
    /// String-valued info messages (`sys_name`, `ver_hw`, ...), sorted by key.
    pub info: BTreeMap<String, String>,
    /// How the read ended.
    pub end: LogEnd,
}

/// Reads and decodes a ULog file. The whole file is read into memory once (the largest log here
/// is 23 MB) and decoded in one pass.
///
/// # Errors
/// [`UlogError::Io`] naming the path; [`UlogError::Truncated`] / [`UlogError::Corrupt`] with the
/// byte offset, unless [`ReadOptions::keep_partial`] turns a failure after the header into a
/// partial read.
pub fn read_file(path: &Path, opts: ReadOptions) -> Result<UlogStreams, UlogError> {
    let bytes = std::fs::read(path).map_err(|source| UlogError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_bytes(&bytes, opts)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Topic {
    LocalPosition,
    Attitude,
    Status,
}

/// The slots of the fields we read from one subscribed topic.
#[derive(Debug, Clone)]
struct Sub {
    topic: Topic,
    timestamp: FieldSlot,
    fields: Vec<Option<FieldSlot>>,
}

const LPOS_FIELDS: [&str; 14] = [
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "ax",
    "ay",
    "az",
    "heading",
    "yaw",
    "xy_valid",
    "z_valid",
    "v_xy_valid",
];

fn subscribe(formats: &Formats, name: &str, offset: u64) -> Result<Option<Sub>, UlogError> {
    let topic = match name {
        STATE_TOPIC => Topic::LocalPosition,
        "vehicle_attitude" => Topic::Attitude,
        "vehicle_status" => Topic::Status,
        _ => return Ok(None),
    };
    let corrupt = |what: String| UlogError::Corrupt { offset, what };
    let slots = formats
        .slots(name)
        .map_err(|e| corrupt(format!("subscription to {name}: {e}")))?;
    let need = |f: &str| {
        slots
            .get(f)
            .copied()
            .ok_or_else(|| corrupt(format!("topic {name} has no field '{f}'")))
    };
    let timestamp = need("timestamp")?;
    let fields = match topic {
        Topic::LocalPosition => {
            for f in ["x", "y", "z"] {
                need(f)?;
            }
            LPOS_FIELDS.iter().map(|f| slots.get(*f).copied()).collect()
        }
        Topic::Attitude => {
            let q = need("q")?;
            if q.array_len != 4 {
                return Err(corrupt(format!("topic {name}: field 'q' is not float[4]")));
            }
            vec![Some(q)]
        }
        Topic::Status => vec![Some(need("nav_state")?)],
    };
    Ok(Some(Sub {
        topic,
        timestamp,
        fields,
    }))
}

fn decode_data(
    sub: &Sub,
    data: &[u8],
    offset: u64,
    out: &mut UlogStreams,
) -> Result<u64, UlogError> {
    let short = || UlogError::Corrupt {
        offset,
        what: format!("data message of {:?} is shorter than its format", sub.topic),
    };
    let t_us = sub.timestamp.read_u64(data).ok_or_else(short)?;
    let get = |i: usize, k: usize| -> Result<Option<f64>, UlogError> {
        match sub.fields.get(i).copied().flatten() {
            Some(slot) => slot.read_f64(data, k).map(Some).ok_or_else(short),
            None => Ok(None),
        }
    };
    match sub.topic {
        Topic::LocalPosition => {
            let v3 = |i: usize| -> Result<Option<[f64; 3]>, UlogError> {
                Ok(match (get(i, 0)?, get(i + 1, 0)?, get(i + 2, 0)?) {
                    (Some(a), Some(b), Some(c)) => Some([a, b, c]),
                    _ => None,
                })
            };
            let flag = |i: usize| get(i, 0).map(|v| v.map(|v| v != 0.0));
            out.local_position.push(LocalPositionNed {
                t_us,
                p_ned_m: v3(0)?.ok_or_else(short)?,
                v_ned_mps: v3(3)?,
                a_ned_mps2: v3(6)?,
                heading_ned_rad: get(9, 0)?.or(get(10, 0)?),
                xy_valid: flag(11)?,
                z_valid: flag(12)?,
                v_xy_valid: flag(13)?,
            });
        }
        Topic::Attitude => {
            let mut q = [0.0; 4];
            for (k, qk) in q.iter_mut().enumerate() {
                *qk = get(0, k)?.ok_or_else(short)?;
            }
            out.attitude.push(AttitudeNed { t_us, q_wxyz: q });
        }
        Topic::Status => {
            let v = get(0, 0)?.ok_or_else(short)?;
            out.nav_state.push(NavStateSample {
                t_us,
                nav_state: v as u8,
            });
        }
    }
    Ok(t_us)
}

/// Decodes a ULog file held in memory. See [`read_file`].
///
/// # Errors
/// As [`read_file`], without the I/O variant.
pub fn read_bytes(bytes: &[u8], opts: ReadOptions) -> Result<UlogStreams, UlogError> {
    let header = parse_header(bytes)?;
    let mut out = UlogStreams {
        version: header.version,
        start_timestamp_us: header.start_timestamp_us,
        ..UlogStreams::default()
    };
    let mut formats = Formats::default();
    // msg_id -> subscription of interest; `Some(None)` for subscribed topics we skip.
    let mut subs: Vec<Option<Option<Sub>>> = Vec::new();
    let mut iter = MessageIter::new(bytes);
    let mut result = Ok(());
    for msg in iter.by_ref() {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                result = Err(e);
                break;
            }
        };
        out.message_count += 1;
        if let Err(e) = handle_message(&msg, &mut formats, &mut subs, &mut out) {
            result = Err(e);
            break;
        }
    }
    if let Err(e) = result {
        if !opts.keep_partial {
            return Err(e);
        }
        out.end = LogEnd::Partial {
            offset: e.offset().unwrap_or(0),
            reason: e.to_string(),
        };
    }
    out.local_position.sort_by_key(|s| s.t_us);
    out.attitude.sort_by_key(|s| s.t_us);
    out.nav_state.sort_by_key(|s| s.t_us);
    Ok(out)
}

fn handle_message(
    msg: &framing::RawMessage<'_>,
    formats: &mut Formats,
    subs: &mut Vec<Option<Option<Sub>>>,
    out: &mut UlogStreams,
) -> Result<(), UlogError> {
    let offset = msg.offset;
    let corrupt = |what: String| UlogError::Corrupt { offset, what };
    let p = msg.payload;
    match msg.msg_type {
        b'F' => {
            let (name, fields) = parse_format(p).map_err(corrupt)?;
            formats.insert(name, fields);
        }
        b'A' => {
            // multi_id u8, msg_id u16, message name.
            let multi_id = *p
                .first()
                .ok_or_else(|| corrupt("empty add-logged message".into()))?;
            let msg_id =
                le_u16(p, 1).ok_or_else(|| corrupt("add-logged message too short".into()))?;
            let name = std::str::from_utf8(p.get(3..).unwrap_or(&[]))
                .map_err(|_| corrupt("add-logged message name is not UTF-8".into()))?;
            if !formats.contains(name) {
                return Err(corrupt(format!(
                    "add-logged message for {name}, which has no format"
                )));
            }
            let sub = if multi_id == 0 {
                subscribe(formats, name, offset)?
            } else {
                None
            };
            if sub
                .as_ref()
                .is_some_and(|s| s.topic == Topic::LocalPosition)
            {
                out.local_position_subscribed = true;
            }
            let idx = usize::from(msg_id);
            if subs.len() <= idx {
                subs.resize(idx + 1, None);
            }
            subs[idx] = Some(sub);
        }
        b'R' => {
            let msg_id =
                le_u16(p, 0).ok_or_else(|| corrupt("remove-logged message too short".into()))?;
            if let Some(slot) = subs.get_mut(usize::from(msg_id)) {
                *slot = None;
            }
        }
        b'D' => {
            out.data_message_count += 1;
            let msg_id = le_u16(p, 0).ok_or_else(|| corrupt("data message too short".into()))?;
            match subs.get(usize::from(msg_id)) {
                Some(Some(Some(sub))) => {
                    let t = decode_data(sub, &p[2..], offset, out)?;
                    out.last_timestamp_us = out.last_timestamp_us.max(t);
                }
                Some(Some(None)) => {
                    if let Some(t) = framing::le_u64(p, 2) {
                        out.last_timestamp_us = out.last_timestamp_us.max(t);
                    }
                }
                _ => {
                    return Err(corrupt(format!(
                        "data message for msg_id {msg_id}, which no add-logged message subscribed"
                    )))
                }
            }
        }
        b'I' => {
            // key_len u8, key "type name", value.
            let key_len = usize::from(
                *p.first()
                    .ok_or_else(|| corrupt("empty info message".into()))?,
            );
            let key = p
                .get(1..1 + key_len)
                .and_then(|k| std::str::from_utf8(k).ok())
                .ok_or_else(|| corrupt("info message key out of bounds or not UTF-8".into()))?;
            if let Some((ty, name)) = key.split_once(' ') {
                if ty.starts_with("char[") {
                    let value = String::from_utf8_lossy(p.get(1 + key_len..).unwrap_or(&[]));
                    out.info
                        .insert(name.to_string(), value.trim_end_matches('\0').to_string());
                }
            }
        }
        b'L' => {
            if let Some(t) = framing::le_u64(p, 1) {
                out.last_timestamp_us = out.last_timestamp_us.max(t);
            }
        }
        b'C' => {
            if let Some(t) = framing::le_u64(p, 3) {
                out.last_timestamp_us = out.last_timestamp_us.max(t);
            }
        }
        b'O' => {
            let ms = le_u16(p, 0).ok_or_else(|| corrupt("dropout message too short".into()))?;
            out.dropouts.0 += 1;
            out.dropouts.1 += u64::from(ms);
        }
        // Flag bits (handled by the framing), parameters, multi-info, sync: nothing to extract.
        _ => {}
    }
    Ok(())
}
