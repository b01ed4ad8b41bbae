//! Puts [`SimPx4Core`] on a wire: UDP (PX4 SITL ports) or a pty/serial device.
//!
//! ## Overview
//! [`SimPx4Link`] owns the transport and the framing (MAVLink 2, our sysid/compid, our own
//! sequence counter). Two ways to drive it:
//! - lockstep: the caller alternates `step(dt_s)`, `flush_outgoing()` and `poll_incoming()`
//!   (both non-blocking) so one thread can interleave the simulated PX4 and the stack
//!   deterministically;
//! - real time: [`spawn_realtime`] (in [`super::realtime_runner`]) runs that loop in a thread
//!   paced by the wall clock, until [`RealtimeHandle::stop`] or [`RealtimeHandle::kill`].
//!
//! UDP follows PX4 SITL's Onboard link: we bind 127.0.0.1:14580 and send to 127.0.0.1:14540
//! (both configurable). A pty/serial path is opened read/write, non-blocking; a real serial port
//! must already be configured (baud, raw) — a socat pty pair is raw by construction. On such a
//! byte stream a frame goes out whole or not at all (a full device: the message is dropped, as
//! PX4 drops one that does not fit its TX buffer). In real time, received bytes are stamped
//! with the simulated clock brought up to the wall clock right after the read.
//! Malformed input is counted and dropped, never fatal.

use super::core::SimPx4Core;
pub use super::realtime_runner::{spawn_realtime, RealtimeConfig, RealtimeHandle, RealtimeStatus};
use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};

/// Default local UDP address of PX4 SITL's Onboard link.
pub const PX4_SITL_LOCAL: &str = "127.0.0.1:14580";
/// Default remote UDP address (the offboard computer).
pub const PX4_SITL_REMOTE: &str = "127.0.0.1:14540";

/// Errors of the wire adapter.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// Could not bind or configure the UDP socket.
    #[error("udp {addr}: {source}")]
    Udp {
        /// The address involved.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// Could not open the serial/pty device.
    #[error("serial device {path}: {source}")]
    Serial {
        /// The device path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Write to the transport failed.
    #[error("sending on the link: {0}")]
    Send(std::io::Error),
    /// Read from the transport failed.
    #[error("receiving on the link: {0}")]
    Recv(std::io::Error),
    /// The real-time thread panicked or could not be started.
    #[error("real-time runner: {0}")]
    Runner(String),
}

/// Which wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transport {
    /// UDP: bind `local`, send to `remote` (PX4 SITL: 14580 -> 14540).
    Udp {
        /// Address we bind.
        local: SocketAddr,
        /// Address we send to.
        remote: SocketAddr,
    },
    /// A pty or serial device path, opened read/write.
    Serial {
        /// Device path, e.g. `/dev/pts/5`.
        path: PathBuf,
    },
}

impl Default for Transport {
    fn default() -> Self {
        // Both constants are valid literals.
        let local = PX4_SITL_LOCAL
            .parse()
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 14580)));
        let remote = PX4_SITL_REMOTE
            .parse()
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 14540)));
        Transport::Udp { local, remote }
    }
}

/// A byte queue the MAVLink reader pulls from; `WouldBlock` when empty.
#[derive(Debug, Default)]
struct Feed {
    bytes: VecDeque<u8>,
}

impl Read for Feed {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.bytes.is_empty() {
            return Err(ErrorKind::WouldBlock.into());
        }
        let n = buf.len().min(self.bytes.len());
        for (dst, src) in buf.iter_mut().zip(self.bytes.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }
}

enum Io {
    Udp { sock: UdpSocket, remote: SocketAddr },
    Serial { file: File, path: PathBuf },
}

/// Serializes `msg` as one MAVLink 2 frame into `out` (appended); returns its length.
pub fn encode_frame(out: &mut Vec<u8>, sysid: u8, compid: u8, seq: u8, msg: &MavMessage) -> usize {
    let header = MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: seq,
    };
    // Writing into a Vec cannot fail.
    mavlink::write_v2_msg(out, header, msg).unwrap_or(0)
}

/// Whether `msg` carries the vehicle's position estimate (LOCAL_POSITION_NED, ODOMETRY): the
/// messages an odometry dropout removes.
pub fn is_position_telemetry(msg: &MavMessage) -> bool {
    matches!(
        msg,
        MavMessage::LOCAL_POSITION_NED(_) | MavMessage::ODOMETRY(_)
    )
}

/// The simulated PX4 on a wire.
pub struct SimPx4Link {
    core: SimPx4Core,
    io: Io,
    reader: MavlinkReader<Feed>,
    seq: u8,
    tx: Vec<u8>,
    serial_tx: StreamTx,
    rx: Vec<u8>,
    max_feed_bytes: usize,
}

impl SimPx4Link {
    /// Binds `local` and sends to `remote`.
    ///
    /// # Errors
    /// [`LinkError::Udp`] when the address cannot be bound.
    pub fn udp(core: SimPx4Core, local: SocketAddr, remote: SocketAddr) -> Result<Self, LinkError> {
        let sock = UdpSocket::bind(local).map_err(|source| LinkError::Udp {
            addr: local,
            source,
        })?;
        sock.set_nonblocking(true)
            .map_err(|source| LinkError::Udp {
                addr: local,
                source,
            })?;
        Ok(Self::with_io(core, Io::Udp { sock, remote }))
    }

    /// Opens a pty/serial device read/write, non-blocking.
    ///
    /// # Errors
    /// [`LinkError::Serial`] when the device cannot be opened.
    pub fn serial(core: SimPx4Core, path: &Path) -> Result<Self, LinkError> {
        use std::os::unix::fs::OpenOptionsExt;
        const O_NONBLOCK: i32 = 0o4000; // Linux
        const O_NOCTTY: i32 = 0o400; // Linux
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(O_NONBLOCK | O_NOCTTY)
            .open(path)
            .map_err(|source| LinkError::Serial {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self::with_io(
            core,
            Io::Serial {
                file,
                path: path.to_path_buf(),
            },
        ))
    }

    /// Opens whichever `transport` names.
    ///
    /// # Errors
    /// As [`SimPx4Link::udp`] / [`SimPx4Link::serial`].
    pub fn open(core: SimPx4Core, transport: &Transport) -> Result<Self, LinkError> {
        match transport {
            Transport::Udp { local, remote } => Self::udp(core, *local, *remote),
            Transport::Serial { path } => Self::serial(core, path),
        }
    }

    fn with_io(core: SimPx4Core, io: Io) -> Self {
        Self {
            core,
            io,
            reader: MavlinkReader::new(Feed::default()),
            seq: 0,
            tx: Vec::with_capacity(4096),
            serial_tx: StreamTx::default(),
            rx: vec![0; 65_536],
            max_feed_bytes: 1 << 20,
        }
    }

    /// The bound UDP address (None on serial).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.io {
            Io::Udp { sock, .. } => sock.local_addr().ok(),
            Io::Serial { .. } => None,
        }
    }

    /// Whole messages left unsent because the serial device's output buffer was full (PX4's
    /// mavlink module drops a message that does not fit its TX buffer, never part of a frame).
    /// Always 0 on UDP.
    pub fn tx_wire_dropped(&self) -> u64 {
        self.serial_tx.dropped
    }

    /// The core (vehicle state, stats).
    pub fn core(&self) -> &SimPx4Core {
        &self.core
    }

    /// The core, mutable.
    pub fn core_mut(&mut self) -> &mut SimPx4Core {
        &mut self.core
    }

    /// Advances the simulation by `dt_s` (no I/O).
    pub fn step(&mut self, dt_s: f64) {
        self.core.step(dt_s);
    }

    /// Sends every message that is due at the core's current time. Non-blocking.
    ///
    /// # Errors
    /// [`LinkError::Send`] on a transport error other than "would block" / "refused".
    pub fn flush_outgoing(&mut self) -> Result<usize, LinkError> {
        self.flush_outgoing_filtered(|_| true)
    }

    /// Like [`flush_outgoing`](Self::flush_outgoing), but only the due messages for which
    /// `keep` is true go on the wire; the others are dropped (fault injection: a blackhole of
    /// some streams only, e.g. [`is_position_telemetry`]). Returns the number sent.
    ///
    /// # Errors
    /// As [`flush_outgoing`](Self::flush_outgoing).
    pub fn flush_outgoing_filtered(
        &mut self,
        mut keep: impl FnMut(&MavMessage) -> bool,
    ) -> Result<usize, LinkError> {
        let now = self.core.time_s();
        let (sys, comp) = (
            self.core.config().system_id,
            self.core.config().component_id,
        );
        let msgs: Vec<MavMessage> = self.core.due_messages(now).collect();
        if let Io::Serial { file, .. } = &mut self.io {
            self.serial_tx.resume(file)?;
        }
        let mut sent = 0;
        for msg in msgs.iter().filter(|m| keep(m)) {
            self.tx.clear();
            encode_frame(&mut self.tx, sys, comp, self.seq, msg);
            self.seq = self.seq.wrapping_add(1);
            match &mut self.io {
                Io::Udp { sock, remote } => match sock.send_to(&self.tx, *remote) {
                    Ok(_) => sent += 1,
                    Err(e)
                        if matches!(
                            e.kind(),
                            ErrorKind::WouldBlock | ErrorKind::ConnectionRefused
                        ) => {}
                    Err(e) => return Err(LinkError::Send(e)),
                },
                Io::Serial { file, .. } => {
                    if self.serial_tx.send(file, &self.tx)? {
                        sent += 1;
                    }
                }
            }
        }
        Ok(sent)
    }

    /// Reads everything available, decodes it and hands it to the core at the current time.
    /// Non-blocking; returns the number of messages handled.
    ///
    /// # Errors
    /// [`LinkError::Recv`] on a transport error other than "would block" / "refused".
    pub fn poll_incoming(&mut self) -> Result<usize, LinkError> {
        self.read_incoming()?;
        let now = self.core.time_s();
        Ok(self.handle_incoming(now))
    }

    /// Reads everything available on the wire into the decoder's buffer, handling nothing.
    /// Non-blocking.
    pub(super) fn read_incoming(&mut self) -> Result<(), LinkError> {
        loop {
            let r = match &mut self.io {
                Io::Udp { sock, .. } => sock.recv_from(&mut self.rx).map(|(n, _)| n),
                Io::Serial { file, .. } => file.read(&mut self.rx),
            };
            match r {
                Ok(0) => break,
                Ok(n) => {
                    let feed = &mut self.reader.get_mut().bytes;
                    if feed.len() + n > self.max_feed_bytes {
                        feed.clear();
                        self.core.count_decode_error();
                    }
                    feed.extend(&self.rx[..n]);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::ConnectionRefused
                    ) =>
                {
                    break
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    // A pty whose other end closed reports EIO: nothing to read.
                    if matches!(self.io, Io::Serial { .. }) && e.raw_os_error() == Some(5) {
                        break;
                    }
                    return Err(LinkError::Recv(e));
                }
            }
        }
        Ok(())
    }

    /// Decodes what [`read_incoming`](Self::read_incoming) buffered and hands it to the core as
    /// arrived at `now` (simulated clock); returns the number of messages handled.
    pub(super) fn handle_incoming(&mut self, now: f64) -> usize {
        let mut handled = 0;
        loop {
            match self.reader.read_any_message::<MavMessage>() {
                Ok((header, msg)) => {
                    self.core.handle_message(&msg, &header, now);
                    handled += 1;
                }
                Err(MessageReadError::Io(_)) => break,
                Err(_) => self.core.count_decode_error(),
            }
        }
        handled
    }

    /// Drops every message that is due instead of sending it (a blackholed link, for fault
    /// injection); returns how many were dropped.
    pub fn discard_outgoing(&mut self) -> usize {
        let now = self.core.time_s();
        self.core.due_messages(now).count()
    }

    /// Reads and drops everything waiting on the wire without handling it (a blackholed link,
    /// for fault injection); returns the bytes dropped.
    pub fn discard_incoming(&mut self) -> usize {
        let mut dropped = 0;
        loop {
            let r = match &mut self.io {
                Io::Udp { sock, .. } => sock.recv_from(&mut self.rx).map(|(n, _)| n),
                Io::Serial { file, .. } => file.read(&mut self.rx),
            };
            match r {
                Ok(0) | Err(_) => break,
                Ok(n) => dropped += n,
            }
        }
        dropped
    }

    /// Reopens the pty/serial device at the same path (after it vanished and came back, e.g. a
    /// restarted socat pair); returns `Ok(false)` on UDP.
    ///
    /// # Errors
    /// [`LinkError::Serial`] when the device cannot be opened.
    pub fn reopen_serial(&mut self) -> Result<bool, LinkError> {
        let Io::Serial { path, .. } = &self.io else {
            return Ok(false);
        };
        let path = path.clone();
        let fresh = Self::serial(SimPx4Core::new(self.core.config().clone()), &path)?;
        self.io = fresh.io;
        self.reader.get_mut().bytes.clear();
        self.serial_tx.pending.clear();
        Ok(true)
    }

    /// The device path (None on UDP).
    pub fn serial_path(&self) -> Option<&Path> {
        match &self.io {
            Io::Serial { path, .. } => Some(path),
            Io::Udp { .. } => None,
        }
    }
}

/// The sending side of a byte-stream link (serial/pty) on a non-blocking device: a frame goes
/// out whole or not at all. A message that finds the device full (it takes no byte), or still
/// holding back the tail of an earlier frame, is dropped whole and counted, as PX4's mavlink
/// module drops a message that does not fit its TX buffer; the tail of a frame the device took
/// only in part is kept and goes out first on the next flush. (Before, `write_all` gave up on
/// "would block" in the middle of a frame, and the peer got a cut frame.)
#[derive(Debug, Default)]
struct StreamTx {
    /// The unsent tail of a frame the device took only in part.
    pending: Vec<u8>,
    /// Messages dropped whole because the device was full.
    dropped: u64,
}

impl StreamTx {
    /// Writes what is left of a frame begun earlier, as far as the device takes it now.
    fn resume<W: Write>(&mut self, w: &mut W) -> Result<(), LinkError> {
        let done = write_some(w, &self.pending)?;
        self.pending.drain(..done);
        Ok(())
    }

    /// Sends `frame`: `true` when it went out (at least its first byte; the rest follows on
    /// [`resume`](Self::resume)), `false` when it was dropped whole.
    fn send<W: Write>(&mut self, w: &mut W, frame: &[u8]) -> Result<bool, LinkError> {
        if !self.pending.is_empty() {
            self.dropped += 1;
            return Ok(false);
        }
        let done = write_some(w, frame)?;
        if done == 0 && !frame.is_empty() {
            self.dropped += 1;
            return Ok(false);
        }
        self.pending.extend_from_slice(&frame[done..]);
        Ok(true)
    }
}

/// Writes as much of `buf` as a non-blocking `w` takes now; returns how much that was.
fn write_some<W: Write>(w: &mut W, buf: &[u8]) -> Result<usize, LinkError> {
    let mut done = 0;
    while done < buf.len() {
        match w.write(&buf[done..]) {
            Ok(0) => break,
            Ok(n) => done += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if e.kind() == ErrorKind::WouldBlock => break,
            Err(e) => return Err(LinkError::Send(e)),
        }
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-blocking device that takes `room` more bytes, at most `chunk` a call.
    struct Device {
        got: Vec<u8>,
        room: usize,
        chunk: usize,
    }

    impl Write for Device {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let n = buf.len().min(self.room).min(self.chunk);
            if n == 0 {
                return Err(ErrorKind::WouldBlock.into());
            }
            self.got.extend_from_slice(&buf[..n]);
            self.room -= n;
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_full_device_gets_whole_frames_only() {
        let frames: Vec<Vec<u8>> = (0..40u8).map(|i| vec![i; 10 + usize::from(i)]).collect();
        for (room, chunk) in [(0, 7), (5, 3), (95, 1000), (333, 4), (10_000, 13)] {
            let mut dev = Device {
                got: Vec::new(),
                room,
                chunk,
            };
            let mut tx = StreamTx::default();
            let mut want = Vec::new();
            for (k, f) in frames.iter().enumerate() {
                if k % 5 == 0 {
                    tx.resume(&mut dev).unwrap();
                    dev.room += 20; // the device drains a little now and then
                }
                if tx.send(&mut dev, f).unwrap() {
                    want.extend_from_slice(f);
                }
            }
            dev.room = usize::MAX;
            tx.resume(&mut dev).unwrap();
            assert!(tx.pending.is_empty());
            assert_eq!(
                dev.got, want,
                "room {room}, chunk {chunk}: whole frames, in order"
            );
            let sent = frames.len() as u64 - tx.dropped;
            assert!(
                room >= 10_000 || tx.dropped > 0,
                "room {room}: some were dropped"
            );
            assert!(room < 10_000 || sent == frames.len() as u64);
        }
    }
}
