//! MAVLink frame (de)coding over caller-owned, fixed-size buffers.
//!
//! ## Overview
//! [`FrameParser`] is a streaming parser: bytes go in with [`FrameParser::push`], complete frames
//! come out of [`FrameParser::next_frame`] as borrowed [`RawFrame`]s. It checks length, flags and
//! CRC (with the message's CRC_EXTRA from the `mavlink` crate's common dialect) and resynchronises
//! after garbage by skipping to the next start byte. [`Encoder`] serialises a message into its own
//! fixed frame buffer with our ids, a running sequence number and, when configured, a MAVLink 2
//! signature. Neither allocates.
//!
//! [`check_frame`] classifies one complete candidate frame; the tlog reader uses it with pymavlink's
//! framing rules so per-type counts can be compared with pymavlink's.

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// Largest MAVLink frame (v2, 255-byte payload, signed).
pub const MAX_FRAME: usize = 280;
/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;

/// Why a candidate frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadFrame {
    /// Bytes before a start byte (garbage).
    Prefix,
    /// Incompatibility flags other than "signed" set.
    Flags,
    /// CRC mismatch on a message id this dialect knows.
    Crc,
    /// The bytes are not exactly one frame long (shorter or longer than the header says, or no
    /// start byte): not a candidate frame at all.
    Length,
}

/// What a complete candidate frame turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    /// CRC verified with the dialect's CRC_EXTRA.
    Valid,
    /// Message id unknown to the dialect: the CRC cannot be checked (pymavlink: UNKNOWN_<id>).
    UnknownId,
    /// Rejected.
    Bad(BadFrame),
}

/// A complete frame borrowed from a buffer.
#[derive(Debug, Clone, Copy)]
pub struct RawFrame<'a> {
    bytes: &'a [u8],
}

impl<'a> RawFrame<'a> {
    /// Wraps bytes that hold exactly one complete frame (as returned by [`frame_len`]).
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }
    /// All bytes of the frame, start byte to signature.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }
    /// Protocol version.
    pub fn version(&self) -> MavlinkVersion {
        if self.bytes[0] == STX_V2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        }
    }
    fn is_v2(&self) -> bool {
        self.bytes[0] == STX_V2
    }
    /// Whether the frame carries a signature block.
    pub fn is_signed(&self) -> bool {
        self.is_v2() && self.bytes[2] & IFLAG_SIGNED != 0
    }
    /// Sequence number.
    pub fn sequence(&self) -> u8 {
        if self.is_v2() {
            self.bytes[4]
        } else {
            self.bytes[2]
        }
    }
    /// Sender system id.
    pub fn system_id(&self) -> u8 {
        if self.is_v2() {
            self.bytes[5]
        } else {
            self.bytes[3]
        }
    }
    /// Sender component id.
    pub fn component_id(&self) -> u8 {
        if self.is_v2() {
            self.bytes[6]
        } else {
            self.bytes[4]
        }
    }
    /// Message id.
    pub fn message_id(&self) -> u32 {
        if self.is_v2() {
            u32::from_le_bytes([self.bytes[7], self.bytes[8], self.bytes[9], 0])
        } else {
            u32::from(self.bytes[5])
        }
    }
    /// Payload bytes (MAVLink 2 payloads may be truncated of trailing zeros).
    pub fn payload(&self) -> &'a [u8] {
        let len = usize::from(self.bytes[1]);
        let off = if self.is_v2() { 10 } else { 6 };
        &self.bytes[off..off + len]
    }
    /// Signature block (link id, 6-byte timestamp, 6-byte signature), if signed.
    pub fn signature_block(&self) -> Option<&'a [u8]> {
        if self.is_signed() {
            Some(&self.bytes[self.bytes.len() - SIGNATURE_LEN..])
        } else {
            None
        }
    }
    /// Decodes the payload with the common dialect.
    ///
    /// # Errors
    /// The `mavlink` crate's parser error (unknown id, bad enum value).
    pub fn decode(&self) -> Result<MavMessage, mavlink::error::ParserError> {
        MavMessage::parse(self.version(), self.message_id(), self.payload())
    }
}

/// Length of the frame that starts at `buf[0]` (a start byte), or `None` when the header is not
/// complete yet.
pub fn frame_len(buf: &[u8]) -> Option<usize> {
    match *buf.first()? {
        STX_V2 => {
            if buf.len() < 3 {
                return None;
            }
            let sig = if buf[2] & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            Some(10 + usize::from(buf[1]) + 2 + sig)
        }
        STX_V1 => {
            if buf.len() < 2 {
                return None;
            }
            Some(6 + usize::from(buf[1]) + 2)
        }
        _ => Some(0),
    }
}

fn x25_crc(data: &[u8], extra: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    let mut step = |b: u8| {
        let mut tmp = b ^ (crc & 0xFF) as u8;
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ (u16::from(tmp) << 8) ^ (u16::from(tmp) << 3) ^ (u16::from(tmp) >> 4);
    };
    for &b in data {
        step(b);
    }
    step(extra);
    crc
}

/// Classifies one complete candidate frame (`bytes.len() == frame_len(bytes)`).
pub fn check_frame(bytes: &[u8]) -> FrameCheck {
    // Found by fuzzing (fuzz/, target mavlink_ingest): a slice shorter than its header's length
    // indexed past its end. A slice that is not exactly one frame is rejected instead.
    if bytes.is_empty() || frame_len(bytes) != Some(bytes.len()) {
        return FrameCheck::Bad(BadFrame::Length);
    }
    let f = RawFrame::new(bytes);
    if f.is_v2() && bytes[2] & !IFLAG_SIGNED != 0 {
        return FrameCheck::Bad(BadFrame::Flags);
    }
    let sig = if f.is_signed() { SIGNATURE_LEN } else { 0 };
    let crc_end = bytes.len() - 2 - sig;
    let crc = u16::from_le_bytes([bytes[crc_end], bytes[crc_end + 1]]);
    let id = f.message_id();
    let extra = MavMessage::extra_crc(id);
    if x25_crc(&bytes[1..crc_end], extra) == crc {
        return FrameCheck::Valid;
    }
    if MavMessage::default_message_from_id(id).is_none() {
        FrameCheck::UnknownId
    } else {
        FrameCheck::Bad(BadFrame::Crc)
    }
}

/// One parse result.
#[derive(Debug, Clone, Copy)]
pub enum Parsed<'a> {
    /// A frame whose CRC checked out.
    Frame(RawFrame<'a>),
    /// Bytes skipped: garbage, bad CRC, bad flags, or a frame of an id we cannot verify.
    Skipped {
        /// Why.
        reason: SkipReason,
        /// How many bytes were dropped.
        len: usize,
    },
}

/// Why the streaming parser dropped bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkipReason {
    /// Bytes without a start byte.
    Garbage,
    /// A start byte whose frame failed the CRC (or flags) check.
    BadCrc,
    /// A start byte whose message id this dialect does not know.
    UnknownId,
}

/// Capacity of the streaming parser's buffer [bytes].
pub const PARSER_CAPACITY: usize = 8192;

/// Streaming frame parser over a fixed buffer.
pub struct FrameParser {
    buf: Box<[u8; PARSER_CAPACITY]>,
    start: usize,
    end: usize,
}

impl Default for FrameParser {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameParser {
    /// An empty parser (allocates its buffer once, here).
    pub fn new() -> Self {
        Self {
            buf: Box::new([0u8; PARSER_CAPACITY]),
            start: 0,
            end: 0,
        }
    }

    /// Drops everything buffered (e.g. after a reconnect).
    pub fn reset(&mut self) {
        self.start = 0;
        self.end = 0;
    }

    /// Drops the next `n` buffered bytes (at most what is buffered), e.g. a start byte whose
    /// frame can never complete because its datagram ended.
    pub fn skip(&mut self, n: usize) {
        self.start += n.min(self.end - self.start);
    }

    /// Bytes buffered and not yet parsed.
    pub fn buffered(&self) -> usize {
        self.end - self.start
    }

    /// Free space writable through [`FrameParser::spare`] after compaction.
    pub fn spare(&mut self) -> &mut [u8] {
        self.compact();
        &mut self.buf[self.end..]
    }

    /// Marks `n` bytes written into [`FrameParser::spare`] as received.
    pub fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(PARSER_CAPACITY);
    }

    /// Copies bytes in; returns how many were taken (less than `data.len()` when full).
    pub fn push(&mut self, data: &[u8]) -> usize {
        let spare = self.spare();
        let n = spare.len().min(data.len());
        spare[..n].copy_from_slice(&data[..n]);
        self.commit(n);
        n
    }

    fn compact(&mut self) {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
    }

    /// The next frame or skipped run, or `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Parsed<'_>> {
        let avail = &self.buf[self.start..self.end];
        if avail.is_empty() {
            return None;
        }
        if avail[0] != STX_V1 && avail[0] != STX_V2 {
            let n = avail
                .iter()
                .position(|&b| b == STX_V1 || b == STX_V2)
                .unwrap_or(avail.len());
            self.start += n;
            return Some(Parsed::Skipped {
                reason: SkipReason::Garbage,
                len: n,
            });
        }
        let len = frame_len(avail)?;
        if avail.len() < len {
            return None;
        }
        match check_frame(&avail[..len]) {
            FrameCheck::Valid => {
                let s = self.start;
                self.start += len;
                Some(Parsed::Frame(RawFrame::new(&self.buf[s..s + len])))
            }
            FrameCheck::UnknownId => {
                self.start += 1;
                Some(Parsed::Skipped {
                    reason: SkipReason::UnknownId,
                    len: 1,
                })
            }
            FrameCheck::Bad(_) => {
                self.start += 1;
                Some(Parsed::Skipped {
                    reason: SkipReason::BadCrc,
                    len: 1,
                })
            }
        }
    }
}

/// Signing timestamp units per second (10 us since 2015-01-01 00:00:00 UTC).
pub const SIGNING_TICKS_PER_S: u64 = 100_000;
/// Unix time of the signing epoch [s].
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;

/// Computes the 6-byte signature of a signed frame with `key`.
pub fn signature_of(frame: &[u8], key: &[u8; 32]) -> [u8; 6] {
    let mut raw = MAVLinkV2MessageRaw::new();
    let n = frame.len().min(MAX_FRAME);
    raw.as_mut_slice()[..n].copy_from_slice(&frame[..n]);
    let mut sig = [0u8; 6];
    raw.calculate_signature(key, &mut sig);
    sig
}

/// Serialises messages as MAVLink 2 with our ids, a running sequence and optional signing.
pub struct Encoder {
    raw: MAVLinkV2MessageRaw,
    seq: u8,
    system_id: u8,
    component_id: u8,
    signing: Option<([u8; 32], u8)>,
    last_ts: u64,
}

impl Encoder {
    /// A new encoder; `signing` is `(key, link_id)`.
    pub fn new(system_id: u8, component_id: u8, signing: Option<([u8; 32], u8)>) -> Self {
        Self {
            raw: MAVLinkV2MessageRaw::new(),
            seq: 0,
            system_id,
            component_id,
            signing,
            last_ts: 0,
        }
    }

    /// Next sequence number to be used.
    pub fn sequence(&self) -> u8 {
        self.seq
    }

    /// Encodes `msg`; `sign_ts` is the signing timestamp (10 us since 2015) used when signing is on
    /// (it is forced to increase strictly). Returns the frame bytes.
    pub fn encode(&mut self, msg: &MavMessage, sign_ts: u64) -> &[u8] {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        match self.signing {
            None => {
                *self.raw.incompatibility_flags_mut() = 0;
                self.raw.serialize_message(header, msg);
            }
            Some((key, link_id)) => {
                self.raw.serialize_message_for_signing(header, msg);
                let ts = sign_ts.max(self.last_ts + 1);
                self.last_ts = ts;
                *self.raw.signature_link_id_mut() = link_id;
                self.raw
                    .signature_timestamp_bytes_mut()
                    .copy_from_slice(&ts.to_le_bytes()[..6]);
                let mut sig = [0u8; 6];
                self.raw.calculate_signature(&key, &mut sig);
                self.raw.signature_value_mut().copy_from_slice(&sig);
            }
        }
        self.raw.raw_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            ..HEARTBEAT_DATA::default()
        })
    }

    #[test]
    fn encode_parse_round_trip() {
        let mut enc = Encoder::new(7, 191, None);
        let frame = enc.encode(&hb(), 0).to_vec();
        let mut p = FrameParser::new();
        p.push(&[0x00, 0x13, 0x37]);
        p.push(&frame);
        assert!(matches!(
            p.next_frame(),
            Some(Parsed::Skipped {
                reason: SkipReason::Garbage,
                len: 3
            })
        ));
        match p.next_frame() {
            Some(Parsed::Frame(f)) => {
                assert_eq!(f.system_id(), 7);
                assert_eq!(f.component_id(), 191);
                assert_eq!(f.message_id(), 0);
                assert!(
                    matches!(f.decode().unwrap(), MavMessage::HEARTBEAT(h) if h.custom_mode == 0x0006_0000)
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(p.next_frame().is_none());
    }

    #[test]
    fn crc_matches_mavlink_crate() {
        let mut enc = Encoder::new(1, 1, None);
        let frame = enc.encode(&hb(), 0).to_vec();
        assert_eq!(check_frame(&frame), FrameCheck::Valid);
        let mut bad = frame.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        assert_eq!(check_frame(&bad), FrameCheck::Bad(BadFrame::Crc));
    }

    #[test]
    fn signed_frame_verifies() {
        let key = [3u8; 32];
        let mut enc = Encoder::new(1, 191, Some((key, 2)));
        let frame = enc.encode(&hb(), 1234).to_vec();
        let f = RawFrame::new(&frame);
        assert!(f.is_signed());
        let block = f.signature_block().unwrap();
        assert_eq!(block[0], 2);
        assert_eq!(&block[7..13], &signature_of(&frame, &key));
        assert_ne!(&block[7..13], &signature_of(&frame, &[4u8; 32]));
    }
}
