//! ULog framing: the file header and the `[u16 size][u8 type][payload]` message sequence, with
//! appended-data sections, each message tagged with its byte offset in the file.
//!
//! ## Why our own framing
//! The framing is validated here before any payload is interpreted, so a truncated or corrupted
//! file gives an error naming the byte offset where the stream stopped making sense, and no input
//! can make the reader panic (every slice access is bounds-checked through `get`).

use super::UlogError;

/// The 7 magic bytes at the start of every ULog file (the writer's definition).
pub use crate::ulog::format::MAGIC;
/// Size of the file header: magic (7), version (1), start timestamp µs (8).
pub const HEADER_LEN: usize = 16;
/// Size of a message header: payload size (u16 LE) and type (u8).
pub const MSG_HEADER_LEN: usize = 3;
/// Bit 0 of incompat_flags\[0\]: the log has appended data at the offsets in the flag-bits message.
const INCOMPAT_DATA_APPENDED: u8 = 0x01;

/// The ULog message types this reader knows (ULog spec, file format version 1).
const KNOWN_TYPES: &[u8] = b"BFIMPQADRLCSO";

/// One framed message: its type byte, its payload and the offset of its header in the file.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    /// Byte offset of the message header (the size field) in the file.
    pub offset: u64,
    /// Message type byte (`b'D'`, `b'F'`, ...).
    pub msg_type: u8,
    /// The payload, `size` bytes after the 3-byte header.
    pub payload: &'a [u8],
}

/// The parsed file header.
#[derive(Debug, Clone, Copy)]
pub struct FileHeader {
    /// ULog file format version byte.
    pub version: u8,
    /// Logging start time, µs (PX4 boot clock).
    pub start_timestamp_us: u64,
}

/// Reads little-endian integers from a payload without panicking.
pub(crate) fn le_u16(b: &[u8], at: usize) -> Option<u16> {
    let s = b.get(at..at.checked_add(2)?)?;
    Some(u16::from_le_bytes([s[0], s[1]]))
}

/// Reads a little-endian u64 at `at`, `None` when out of bounds.
pub(crate) fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at.checked_add(8)?)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

/// Parses the 16-byte file header.
///
/// # Errors
/// [`UlogError::Truncated`] when the file is shorter than the header, [`UlogError::Corrupt`] at
/// offset 0 when the magic does not match.
pub fn parse_header(bytes: &[u8]) -> Result<FileHeader, UlogError> {
    if bytes.len() < HEADER_LEN {
        return Err(UlogError::Truncated {
            offset: 0,
            needed: HEADER_LEN as u64,
            available: bytes.len() as u64,
            what: "file header",
        });
    }
    if bytes.get(..MAGIC.len()) != Some(&MAGIC[..]) {
        return Err(UlogError::Corrupt {
            offset: 0,
            what: "file header magic is not \"ULog\\x01\\x12\\x35\"".to_string(),
        });
    }
    Ok(FileHeader {
        version: bytes[7],
        start_timestamp_us: le_u64(bytes, 8).unwrap_or(0),
    })
}

/// Iterates over the messages of a ULog file held in memory, following appended-data sections.
///
/// Stops with an error at the first message whose header is cut off, whose payload runs past the
/// end of the file, or whose type byte is not a ULog message type.
pub struct MessageIter<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Appended-data offsets still to visit, ascending.
    appended: Vec<usize>,
    /// Whether the flag-bits message (which must come first) has been seen or ruled out.
    first_message_seen: bool,
    failed: bool,
}

impl<'a> MessageIter<'a> {
    /// Starts after the file header (which the caller has validated with [`parse_header`]).
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            pos: HEADER_LEN,
            appended: Vec::new(),
            first_message_seen: false,
            failed: false,
        }
    }

    /// Reads the flag-bits message's appended offsets and incompatible flags.
    fn take_flag_bits(&mut self, offset: u64, payload: &[u8]) -> Result<(), UlogError> {
        // compat_flags[8], incompat_flags[8], appended_offsets[3] (u64 each) = 40 bytes.
        if payload.len() < 40 {
            return Err(UlogError::Corrupt {
                offset,
                what: format!("flag-bits message has {} bytes, needs 40", payload.len()),
            });
        }
        let incompat = &payload[8..16];
        if incompat[0] & !INCOMPAT_DATA_APPENDED != 0 || incompat[1..].iter().any(|&b| b != 0) {
            return Err(UlogError::Corrupt {
                offset,
                what: "flag-bits message sets an unknown incompatible flag".to_string(),
            });
        }
        if incompat[0] & INCOMPAT_DATA_APPENDED != 0 {
            let mut last = self.pos;
            for i in 0..3 {
                let off = le_u64(payload, 16 + 8 * i).unwrap_or(0);
                if off == 0 {
                    continue;
                }
                let off_usize = usize::try_from(off).unwrap_or(usize::MAX);
                if off_usize < last || off_usize > self.bytes.len() {
                    return Err(UlogError::Corrupt {
                        offset,
                        what: format!(
                            "appended-data offset {off} is outside the file (length {}) or not ascending",
                            self.bytes.len()
                        ),
                    });
                }
                last = off_usize;
                self.appended.push(off_usize);
            }
        }
        Ok(())
    }

    fn next_message(&mut self) -> Result<Option<RawMessage<'a>>, UlogError> {
        loop {
            let len = self.bytes.len();
            if self.pos == len {
                return Ok(None);
            }
            // A message that would run into the next appended section ends this section: the
            // writer stopped mid-message there and continued at the appended offset.
            let section_end = self.appended.first().copied().unwrap_or(len);
            if self.pos >= section_end {
                self.pos = section_end;
                self.appended.remove(0);
                continue;
            }
            let offset = self.pos as u64;
            let Some(size) = le_u16(self.bytes, self.pos) else {
                return Err(UlogError::Truncated {
                    offset,
                    needed: MSG_HEADER_LEN as u64,
                    available: (len - self.pos) as u64,
                    what: "message header",
                });
            };
            let Some(&msg_type) = self.bytes.get(self.pos + 2) else {
                return Err(UlogError::Truncated {
                    offset,
                    needed: MSG_HEADER_LEN as u64,
                    available: (len - self.pos) as u64,
                    what: "message header",
                });
            };
            if !KNOWN_TYPES.contains(&msg_type) {
                return Err(UlogError::Corrupt {
                    offset,
                    what: format!("unknown message type 0x{msg_type:02x} (size field {size})"),
                });
            }
            let start = self.pos + MSG_HEADER_LEN;
            let end = start + size as usize;
            if end > section_end && section_end < len {
                // Cut off by an appended section: continue there.
                self.pos = section_end;
                continue;
            }
            let Some(payload) = self.bytes.get(start..end) else {
                return Err(UlogError::Truncated {
                    offset,
                    needed: (MSG_HEADER_LEN + size as usize) as u64,
                    available: (len - self.pos) as u64,
                    what: "message payload",
                });
            };
            self.pos = end;
            if !self.first_message_seen {
                self.first_message_seen = true;
                if msg_type == b'B' {
                    self.take_flag_bits(offset, payload)?;
                }
            }
            return Ok(Some(RawMessage {
                offset,
                msg_type,
                payload,
            }));
        }
    }
}

impl<'a> Iterator for MessageIter<'a> {
    type Item = Result<RawMessage<'a>, UlogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.next_message() {
            Ok(Some(m)) => Some(Ok(m)),
            Ok(None) => None,
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}
