//! [`UlogWriter`]: a ULog file on any `io::Write`.

use super::format;
use super::{LogLevel, Record};
use std::io::{self, Write};

/// What goes into the definitions section.
#[derive(Debug, Clone, Default)]
pub struct UlogHeader {
    /// Timestamp of the file header, us (the executive clock at start).
    pub start_timestamp_us: u64,
    /// `I` string infos, e.g. `("sys_name", "ImagineUAV")`.
    pub info: Vec<(String, String)>,
    /// `P` float parameters, e.g. `("LOOP_RATE_HZ", 100.0)`.
    pub params_f32: Vec<(String, f32)>,
}

/// Counts of what a writer wrote.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriterCounts {
    /// `D` messages per topic, indexed by msg_id.
    pub data: [u64; format::TOPICS.len()],
    /// `L` messages.
    pub logging: u64,
    /// `O` messages.
    pub dropouts: u64,
    /// Bytes written (header included).
    pub bytes: u64,
}

/// Writes the header and definitions at construction, then records.
pub struct UlogWriter<W: Write> {
    w: W,
    buf: Vec<u8>,
    counts: WriterCounts,
}

impl<W: Write> UlogWriter<W> {
    /// Write the file header, flag bits, the formats of every topic, the infos and parameters of
    /// `h`, and the subscriptions of every topic.
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn new(mut w: W, h: &UlogHeader) -> io::Result<Self> {
        let mut buf = Vec::with_capacity(4096);
        buf.extend_from_slice(&format::header(h.start_timestamp_us));
        format::flag_bits(&mut buf);
        for t in format::TOPICS.iter() {
            format::format(&mut buf, t);
        }
        format::info_str(&mut buf, "time_base", "CLOCK_MONOTONIC");
        for (k, v) in &h.info {
            format::info_str(&mut buf, k, v);
        }
        for (k, v) in &h.params_f32 {
            format::param_f32(&mut buf, k, *v);
        }
        for t in format::TOPICS.iter() {
            format::add_logged(&mut buf, t);
        }
        w.write_all(&buf)?;
        let counts = WriterCounts {
            bytes: buf.len() as u64,
            ..WriterCounts::default()
        };
        buf.clear();
        Ok(UlogWriter { w, buf, counts })
    }

    fn emit(&mut self) -> io::Result<()> {
        self.w.write_all(&self.buf)?;
        self.counts.bytes += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }

    /// Write one record (`D`, or `L` for [`Record::Log`]).
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn write_record(&mut self, r: &Record) -> io::Result<()> {
        format::record(&mut self.buf, r);
        match r {
            Record::VehicleState(_) => self.counts.data[0] += 1,
            Record::Setpoint(_) => self.counts.data[1] += 1,
            Record::Trajectory(_) => self.counts.data[2] += 1,
            Record::Polyline(_) => self.counts.data[3] += 1,
            Record::Timing(_) => self.counts.data[4] += 1,
            Record::Failsafe(_) => self.counts.data[5] += 1,
            Record::Log(_) => self.counts.logging += 1,
        }
        self.emit()
    }

    /// Write a logging message of any length (cut at 2000 bytes).
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn write_logging(
        &mut self,
        level: LogLevel,
        timestamp_us: u64,
        text: &str,
    ) -> io::Result<()> {
        format::logging(&mut self.buf, level, timestamp_us, text);
        self.counts.logging += 1;
        self.emit()
    }

    /// Write a dropout message (`duration_ms` of data lost).
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn write_dropout(&mut self, duration_ms: u16) -> io::Result<()> {
        format::dropout(&mut self.buf, duration_ms);
        self.counts.dropouts += 1;
        self.emit()
    }

    /// Flush the underlying writer.
    ///
    /// # Errors
    /// The underlying writer's error.
    pub fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }

    /// What was written so far.
    pub fn counts(&self) -> WriterCounts {
        self.counts
    }

    /// The underlying writer.
    pub fn get_mut(&mut self) -> &mut W {
        &mut self.w
    }

    /// The underlying writer, unflushed.
    pub fn into_inner(self) -> W {
        self.w
    }
}
