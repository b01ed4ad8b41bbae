//! The link to the autopilot ([`Link`]): transport + parser + signing + telemetry decode + sends.
//!
//! ## Overview
//! [`Link::poll`] drains everything available without blocking, verifies each frame (CRC,
//! signature, sender ids) and decodes the autopilot's telemetry into a [`VehicleState`]; every
//! dropped frame is counted in [`LinkStats`]. The `send_*` calls encode into a fixed buffer and
//! write one datagram / one serial frame. Time (`now_ns`, monotonic, any origin) is handed in.
//! Nothing here allocates after [`Link::open`] (see `tests/alloc.rs`).

use std::net::SocketAddr;
use std::time::{SystemTime, UNIX_EPOCH};

use crate::peer::Offer;

use mavlink::dialects::common::{MavCmd, MavMessage, COMMAND_LONG_DATA};

use crate::codec::{
    signature_of, Encoder, FrameParser, Parsed, RawFrame, SkipReason, SIGNING_EPOCH_UNIX_S,
    SIGNING_TICKS_PER_S,
};
use crate::config::{LinkConfig, SigningSetup};
use crate::error::LinkError;
use crate::heartbeat::{heartbeat_message, Health};
use crate::offboard::Command;
use crate::setpoint::Setpoint;
use crate::state::VehicleState;
use crate::telemetry::apply_message;
use crate::url::{LinkUrl, Recv, Transport};

/// Counters of everything the link received, dropped and sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Bytes received.
    pub rx_bytes: u64,
    /// Frames with a valid CRC (before sender and signature checks).
    pub rx_frames: u64,
    /// Autopilot frames decoded into the state.
    pub decoded: u64,
    /// Autopilot frames of types the state does not use (accepted, not decoded).
    pub other_types: u64,
    /// Frames from other system/component ids than the configured autopilot (ignored).
    pub ignored_foreign: u64,
    /// Start bytes whose frame failed CRC or flag checks.
    pub bad_crc: u64,
    /// Garbage bytes skipped between frames.
    pub garbage_bytes: u64,
    /// Start bytes of message ids the dialect does not know.
    pub unknown_id: u64,
    /// Payloads the dialect could not decode (bad enum value).
    pub decode_errors: u64,
    /// Unsigned frames rejected in require-signed mode.
    pub unsigned_rejected: u64,
    /// Signed frames whose signature did not match our key.
    pub bad_signature: u64,
    /// Signed frames whose timestamp did not increase (replay).
    pub replayed: u64,
    /// Autopilot frames missing according to the sequence numbers.
    pub seq_lost: u64,
    /// Valid autopilot frames from a UDP sender that is not the locked peer and may not become it
    /// (ignored: neither applied to the state nor allowed to redirect our stream; see
    /// [`crate::peer`]).
    pub peer_refused: u64,
    /// Times the UDP peer moved to another address (a signed frame, or an unsigned one after the
    /// old peer fell silent).
    pub peer_moves: u64,
    /// Bytes of incomplete frames dropped at the end of a UDP datagram (a frame never continues
    /// into the next datagram).
    pub truncated_bytes: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Frames not sent: no peer yet, device gone or busy.
    pub tx_dropped: u64,
    /// Serial device disappeared.
    pub disconnects: u64,
    /// Serial device reopened.
    pub reconnects: u64,
}

const RX_CHUNK: usize = 65_536;
/// Reads per [`Link::poll`]: bounds the time one call can take under a flood; what is left is
/// read by the next call.
pub const MAX_READS_PER_POLL: usize = 256;
const SIGN_STREAMS: usize = 16;

#[derive(Debug, Clone, Copy, Default)]
struct SignStream {
    used: bool,
    sysid: u8,
    compid: u8,
    link_id: u8,
    ts: u64,
}

/// The MAVLink link to PX4.
pub struct Link {
    cfg: LinkConfig,
    transport: Transport,
    parser: FrameParser,
    rx: Box<[u8; RX_CHUNK]>,
    enc: Encoder,
    stats: LinkStats,
    sign_unix_ticks: u64,
    sign_origin_ns: Option<u64>,
    streams: [SignStream; SIGN_STREAMS],
    last_seq: Option<u8>,
    last_heartbeat_tx_ns: Option<u64>,
}

impl Link {
    /// Opens the transport named by `cfg.url`.
    ///
    /// Reads the wall clock once, here, to anchor MAVLink 2 signing timestamps (10 us since
    /// 2015-01-01); afterwards they advance with the `now_ns` handed to the send calls.
    ///
    /// # Errors
    /// Bad url or config, socket or device errors.
    pub fn open(cfg: LinkConfig) -> Result<Self, LinkError> {
        cfg.validate()?;
        let url = LinkUrl::parse(&cfg.url)?;
        let transport = Transport::open(&url)?;
        let unix_s = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let sign_unix_ticks =
            ((unix_s - SIGNING_EPOCH_UNIX_S as f64).max(0.0) * SIGNING_TICKS_PER_S as f64) as u64;
        let enc = Encoder::new(
            cfg.system_id,
            cfg.component_id,
            cfg.signing.map(|s| (s.key, s.link_id)),
        );
        Ok(Self {
            cfg,
            transport,
            parser: FrameParser::new(),
            rx: Box::new([0u8; RX_CHUNK]),
            enc,
            stats: LinkStats::default(),
            sign_unix_ticks,
            sign_origin_ns: None,
            streams: [SignStream::default(); SIGN_STREAMS],
            last_seq: None,
            last_heartbeat_tx_ns: None,
        })
    }

    /// The configuration the link was opened with.
    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    /// Local socket address (UDP only), e.g. to tell a test peer the ephemeral port.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.transport.local_addr()
    }

    /// Counters.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// False while a serial device is gone (it is retried every 200 ms from `poll`).
    pub fn connected(&self) -> bool {
        self.transport.connected()
    }

    /// Drains what is available (at most [`MAX_READS_PER_POLL`] reads) without blocking and
    /// decodes it into `state`; returns the number of autopilot messages applied. Also retries a
    /// vanished serial device.
    ///
    /// UDP: every datagram is parsed on its own and its frames are credited to its sender only
    /// (the peer rule is in [`crate::peer`]). Serial: one byte stream, one parser.
    pub fn poll(&mut self, now_ns: u64, state: &mut VehicleState) -> usize {
        if self.transport.maintain(now_ns) {
            self.stats.reconnects += 1;
            self.parser.reset();
            self.last_seq = None;
        }
        let mut applied = 0;
        for _ in 0..MAX_READS_PER_POLL {
            match self.transport.recv(&mut self.rx[..], now_ns) {
                Recv::Empty => break,
                Recv::Disconnected => {
                    self.stats.disconnects += 1;
                    self.parser.reset();
                    break;
                }
                Recv::Data(n) => {
                    self.stats.rx_bytes += n as u64;
                    applied += self.ingest(n, None, now_ns, state);
                }
                Recv::Datagram(n, from) => {
                    self.stats.rx_bytes += n as u64;
                    applied += self.ingest(n, Some(from), now_ns, state);
                }
            }
        }
        applied
    }

    /// Parses one UDP datagram from `from` exactly as [`Link::poll`] does after `recv_from`
    /// (the socket is not read): for fuzzing and tests of the peer rule. Datagrams longer than
    /// the receive buffer are cut as the socket would cut them.
    pub fn ingest_datagram(
        &mut self,
        from: SocketAddr,
        datagram: &[u8],
        now_ns: u64,
        state: &mut VehicleState,
    ) -> usize {
        let n = datagram.len().min(RX_CHUNK);
        self.rx[..n].copy_from_slice(&datagram[..n]);
        self.stats.rx_bytes += n as u64;
        self.ingest(n, Some(from), now_ns, state)
    }

    /// The UDP peer our frames go to (`None` before the autopilot was heard, and for serial).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.transport.peer()
    }

    /// Parses `self.rx[..n]`. With `from` (one UDP datagram) the parser starts empty and ends
    /// empty: a frame cut at the end of the datagram is dropped, never completed by the next one.
    fn ingest(
        &mut self,
        n: usize,
        from: Option<SocketAddr>,
        now_ns: u64,
        state: &mut VehicleState,
    ) -> usize {
        if from.is_some() {
            self.parser.reset();
        }
        let mut applied = 0;
        let mut off = 0;
        while off < n {
            let took = self.parser.push(&self.rx[off..n]);
            off += took;
            applied += self.drain(from, now_ns, state);
            if took == 0 && self.parser.buffered() == 0 {
                break;
            }
        }
        if from.is_some() {
            // What is left waits for bytes that will never come: a false start byte or a cut
            // frame. Skip one byte at a time so frames behind a false start are still found.
            while self.parser.buffered() > 0 {
                self.parser.skip(1);
                self.stats.truncated_bytes += 1;
                applied += self.drain(from, now_ns, state);
            }
        }
        applied
    }

    fn drain(&mut self, from: Option<SocketAddr>, now_ns: u64, state: &mut VehicleState) -> usize {
        let mut applied = 0;
        while let Some(p) = self.parser.next_frame() {
            match p {
                Parsed::Skipped { reason, len } => match reason {
                    SkipReason::Garbage => self.stats.garbage_bytes += len as u64,
                    SkipReason::BadCrc => self.stats.bad_crc += 1,
                    SkipReason::UnknownId => self.stats.unknown_id += 1,
                },
                Parsed::Frame(f) => {
                    self.stats.rx_frames += 1;
                    let signed = match accept_signature(
                        &self.cfg.signing,
                        &mut self.streams,
                        &mut self.stats,
                        &f,
                    ) {
                        Verdict::Rejected => continue,
                        Verdict::Unsigned => false,
                        Verdict::Signed => true,
                    };
                    if f.system_id() != self.cfg.autopilot_system_id
                        || f.component_id() != self.cfg.autopilot_component_id
                    {
                        self.stats.ignored_foreign += 1;
                        continue;
                    }
                    if let Some(from) = from {
                        match self.transport.offer_peer(from, signed, now_ns) {
                            Offer::Peer => {}
                            Offer::Moved => {
                                self.stats.peer_moves += 1;
                                self.last_seq = None;
                            }
                            Offer::Refused => {
                                self.stats.peer_refused += 1;
                                continue;
                            }
                        }
                    }
                    if let Some(prev) = self.last_seq {
                        let gap = f.sequence().wrapping_sub(prev).wrapping_sub(1);
                        if gap < 128 {
                            self.stats.seq_lost += u64::from(gap);
                        }
                    }
                    self.last_seq = Some(f.sequence());
                    state.last_rx_ns = Some(now_ns);
                    match f.decode() {
                        Ok(msg) => {
                            if apply_message(state, &msg, now_ns, self.cfg.system_id) {
                                self.stats.decoded += 1;
                                applied += 1;
                            } else {
                                self.stats.other_types += 1;
                            }
                        }
                        Err(_) => self.stats.decode_errors += 1,
                    }
                }
            }
        }
        applied
    }

    fn sign_ts(&mut self, now_ns: u64) -> u64 {
        let origin = *self.sign_origin_ns.get_or_insert(now_ns);
        self.sign_unix_ticks + now_ns.saturating_sub(origin) / (1_000_000_000 / SIGNING_TICKS_PER_S)
    }

    /// Encodes and sends any message; Ok(false) when it could not go out (no peer yet, device
    /// gone or busy).
    ///
    /// # Errors
    /// Socket errors other than "would block" / "refused".
    pub fn send_message(&mut self, msg: &MavMessage, now_ns: u64) -> Result<bool, LinkError> {
        let ts = self.sign_ts(now_ns);
        let bytes = self.enc.encode(msg, ts);
        match self.transport.send(bytes, now_ns) {
            Ok(true) => {
                self.stats.tx_frames += 1;
                Ok(true)
            }
            Ok(false) => {
                self.stats.tx_dropped += 1;
                Ok(false)
            }
            Err(source) => {
                self.stats.tx_dropped += 1;
                Err(LinkError::Io {
                    what: self.cfg.url.clone(),
                    source,
                })
            }
        }
    }

    /// Sends SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) to the autopilot.
    ///
    /// # Errors
    /// [`LinkError::BadSetpoint`] naming a non-finite field; socket errors.
    pub fn send_setpoint(&mut self, sp: &Setpoint, now_ns: u64) -> Result<bool, LinkError> {
        if sp.validate().is_err() {
            return Err(LinkError::BadConfig {
                key: "setpoint",
                reason: "non-finite field",
            });
        }
        let msg = sp.to_message(
            (now_ns / 1_000_000) as u32,
            self.cfg.autopilot_system_id,
            self.cfg.autopilot_component_id,
        );
        self.send_message(&msg, now_ns)
    }

    /// Sends our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_STATE from `health`).
    ///
    /// # Errors
    /// Socket errors.
    pub fn send_heartbeat(&mut self, health: Health, now_ns: u64) -> Result<bool, LinkError> {
        self.last_heartbeat_tx_ns = Some(now_ns);
        self.send_message(&heartbeat_message(health), now_ns)
    }

    /// Whether our next heartbeat is due at `now_ns` (at `heartbeat_rate_hz`).
    pub fn heartbeat_due(&self, now_ns: u64) -> bool {
        let period_ns = (1e9 / self.cfg.heartbeat_rate_hz) as u64;
        self.last_heartbeat_tx_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= period_ns)
    }

    /// Sends COMMAND_LONG to the autopilot.
    ///
    /// # Errors
    /// Socket errors.
    pub fn send_command_long(
        &mut self,
        command: MavCmd,
        params: [f32; 7],
        confirmation: u8,
        now_ns: u64,
    ) -> Result<bool, LinkError> {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
            command,
            target_system: self.cfg.autopilot_system_id,
            target_component: self.cfg.autopilot_component_id,
            confirmation,
        });
        self.send_message(&msg, now_ns)
    }

    /// Sends one of the OFFBOARD protocol's commands (as returned by [`crate::Offboard::step`]).
    ///
    /// # Errors
    /// Socket errors.
    pub fn send_command(
        &mut self,
        cmd: Command,
        confirmation: u8,
        now_ns: u64,
    ) -> Result<bool, LinkError> {
        self.send_command_long(cmd.mav_cmd(), cmd.params(), confirmation, now_ns)
    }
}

/// What the signature policy made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// Rejected (counted in the stats).
    Rejected,
    /// Accepted without a signature (signing not configured, or not required).
    Unsigned,
    /// Accepted with a valid signature whose timestamp advanced its stream.
    Signed,
}

/// Signature policy: whether the frame is accepted and how, counting rejections.
///
/// Without signing configured a signature block is not checked (we hold no key), so the frame
/// counts as unsigned.
fn accept_signature(
    signing: &Option<SigningSetup>,
    streams: &mut [SignStream; SIGN_STREAMS],
    stats: &mut LinkStats,
    f: &RawFrame<'_>,
) -> Verdict {
    let Some(s) = signing else {
        return Verdict::Unsigned;
    };
    let Some(block) = f.signature_block() else {
        if s.require_signed {
            stats.unsigned_rejected += 1;
            return Verdict::Rejected;
        }
        return Verdict::Unsigned;
    };
    if block[7..13] != signature_of(f.bytes(), &s.key) {
        stats.bad_signature += 1;
        return Verdict::Rejected;
    }
    let link_id = block[0];
    let mut ts_bytes = [0u8; 8];
    ts_bytes[..6].copy_from_slice(&block[1..7]);
    let ts = u64::from_le_bytes(ts_bytes);
    let (sysid, compid) = (f.system_id(), f.component_id());
    if let Some(st) = streams
        .iter_mut()
        .find(|st| st.used && st.sysid == sysid && st.compid == compid && st.link_id == link_id)
    {
        if ts <= st.ts {
            stats.replayed += 1;
            return Verdict::Rejected;
        }
        st.ts = ts;
        return Verdict::Signed;
    }
    // New stream: take a free slot, else the one with the oldest timestamp.
    let slot = match streams.iter().position(|st| !st.used) {
        Some(i) => i,
        None => streams
            .iter()
            .enumerate()
            .min_by_key(|(_, st)| st.ts)
            .map(|(i, _)| i)
            .unwrap_or(0),
    };
    streams[slot] = SignStream {
        used: true,
        sysid,
        compid,
        link_id,
        ts,
    };
    Verdict::Signed
}
