//! QGroundControl telemetry logs (`.tlog`): each record is an 8-byte big-endian Unix timestamp
//! [us] followed by one MAVLink frame.
//!
//! [`TlogReader`] follows pymavlink's `mavlogfile` framing so its per-type counts can be compared
//! with pymavlink's: a frame whose id the dialect knows but whose CRC fails is one bad frame
//! (its declared length is consumed); a frame of an unknown id is counted by id without a CRC
//! check. Where a record does not start with a start byte, the bytes up to the next start byte
//! are one bad frame and parsing resumes there (pymavlink rescans for a plausible timestamp;
//! neither capture here has such a record).

use std::collections::BTreeMap;
use std::path::Path;

use crate::codec::{check_frame, frame_len, BadFrame, FrameCheck, RawFrame, STX_V1, STX_V2};
use crate::error::LinkError;

/// One tlog record.
#[derive(Debug, Clone, Copy)]
pub enum TlogItem<'a> {
    /// A frame: CRC verified (`verified`), or of an id unknown to the dialect.
    Frame {
        /// Record timestamp [us since the Unix epoch].
        t_unix_us: u64,
        /// The frame.
        frame: RawFrame<'a>,
        /// False for ids the dialect does not know (no CRC check possible).
        verified: bool,
    },
    /// A bad frame.
    Bad {
        /// Byte offset of the frame in the file.
        offset: usize,
        /// Why.
        reason: BadFrame,
    },
}

/// Iterator over a tlog held in memory.
pub struct TlogReader<'a> {
    data: &'a [u8],
    pos: usize,
    skip_timestamp: bool,
}

impl<'a> TlogReader<'a> {
    /// Reads from the bytes of a whole tlog.
    pub fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            pos: 0,
            skip_timestamp: false,
        }
    }
}

impl<'a> Iterator for TlogReader<'a> {
    type Item = TlogItem<'a>;

    fn next(&mut self) -> Option<TlogItem<'a>> {
        let mut t_unix_us = 0;
        if !self.skip_timestamp {
            let ts = self.data.get(self.pos..self.pos + 8)?;
            let mut b = [0u8; 8];
            b.copy_from_slice(ts);
            t_unix_us = u64::from_be_bytes(b);
            self.pos += 8;
        }
        self.skip_timestamp = false;
        let rest = self.data.get(self.pos..)?;
        let first = *rest.first()?;
        if first != STX_V1 && first != STX_V2 {
            let offset = self.pos;
            let n = rest
                .iter()
                .position(|&b| b == STX_V1 || b == STX_V2)
                .unwrap_or(rest.len());
            self.pos += n;
            self.skip_timestamp = true;
            return Some(TlogItem::Bad {
                offset,
                reason: BadFrame::Prefix,
            });
        }
        let len = frame_len(rest)?;
        let bytes = rest.get(..len)?;
        let offset = self.pos;
        self.pos += len;
        match check_frame(bytes) {
            FrameCheck::Valid => Some(TlogItem::Frame {
                t_unix_us,
                frame: RawFrame::new(bytes),
                verified: true,
            }),
            FrameCheck::UnknownId => Some(TlogItem::Frame {
                t_unix_us,
                frame: RawFrame::new(bytes),
                verified: false,
            }),
            FrameCheck::Bad(reason) => Some(TlogItem::Bad { offset, reason }),
        }
    }
}

/// Message counts of a tlog.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TlogCounts {
    /// Messages including bad frames (pymavlink's message count).
    pub total: u64,
    /// Bad frames.
    pub bad: u64,
    /// Count per message id (bad frames excluded).
    pub per_id: BTreeMap<u32, u64>,
}

/// Counts the messages of a tlog per message id.
pub fn count_tlog(data: &[u8]) -> TlogCounts {
    let mut c = TlogCounts::default();
    for item in TlogReader::new(data) {
        c.total += 1;
        match item {
            TlogItem::Frame { frame, .. } => *c.per_id.entry(frame.message_id()).or_insert(0) += 1,
            TlogItem::Bad { .. } => c.bad += 1,
        }
    }
    c
}

/// Reads a whole tlog file.
///
/// # Errors
/// [`LinkError::Tlog`] naming the file.
pub fn read_tlog(path: &Path) -> Result<Vec<u8>, LinkError> {
    std::fs::read(path).map_err(|e| LinkError::Tlog {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}
