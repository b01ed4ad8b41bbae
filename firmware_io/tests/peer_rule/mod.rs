//! The peer-lock property over (sender, datagram) sequences, shared by the cargo-fuzz target
//! `udp_peer` (`fuzz/fuzz_targets/udp_peer.rs`) and the seeded property test
//! `firmware_io/tests/peer_property.rs` (this file is `peer_rule/mod.rs`) (which runs in CI without nightly).
//!
//! [`run`] reads a sequence of operations from the input: the autopilot (127.0.0.1:14580, holds the
//! key) sends a fresh frame; an attacker (one of three other ports, no key) sends raw bytes, a cut
//! autopilot frame, a bad-CRC frame with the autopilot's ids, a replay of an earlier autopilot
//! datagram, a forged frame with the autopilot's ids, or a frame signed with a wrong key; time
//! advances. Each datagram goes through [`Link::ingest_datagram`], exactly the code `poll` runs
//! after `recv_from`. After every step it asserts:
//!
//! 1. the peer is `None` or a sender that itself sent a complete frame with a valid CRC and the
//!    autopilot's ids, which the signature policy accepts: with signing required only the
//!    autopilot (attackers have no key and replays are stale);
//! 2. once the autopilot's signed frame was accepted, only the autopilot is ever the peer
//!    (a signed link re-locks only on a signed frame);
//! 3. unsigned: while the autopilot is the peer and was heard within
//!    [`firmware_io::peer::RELOCK_SILENCE_NS`], no one else takes the lock.
//!
//! "Complete valid frame" is judged by an independent scan written here (CRC-16/MCRF4XX with the
//! dialect's CRC_EXTRA), not by the codec under test.
#![allow(dead_code)]

use std::net::SocketAddr;

use firmware_io::codec::Encoder;
use firmware_io::common::{MavMessage, ATTITUDE_DATA, HEARTBEAT_DATA};
use firmware_io::peer::RELOCK_SILENCE_NS;
use firmware_io::{Link, LinkConfig, SigningSetup, VehicleState};
use mavlink::Message;

const KEY: [u8; 32] = [0x42; 32];
const WRONG_KEY: [u8; 32] = [0x24; 32];
const SENDERS: usize = 4;

fn addr(i: usize) -> SocketAddr {
    let port = if i == 0 { 14580 } else { 40000 + i as u16 };
    ([127, 0, 0, 1], port).into()
}

fn crc_accumulate(crc: u16, b: u8) -> u16 {
    let mut tmp = b ^ (crc & 0xFF) as u8;
    tmp ^= tmp << 4;
    let t = u16::from(tmp);
    (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)
}

/// Whether `d` holds, at any offset, a complete MAVLink 1 or 2 frame with a valid CRC from
/// system 1 / component 1 that is unsigned (`want_unsigned`) or carries a signature block.
fn holds_autopilot_frame(d: &[u8], want_unsigned: bool) -> bool {
    for i in 0..d.len() {
        let b = &d[i..];
        let (hdr, len, sys, comp, msgid, signed) = match b[0] {
            0xFD if b.len() >= 10 => {
                let id = u32::from(b[7]) | u32::from(b[8]) << 8 | u32::from(b[9]) << 16;
                (10usize, usize::from(b[1]), b[5], b[6], id, b[2] & 1 != 0)
            }
            0xFE if b.len() >= 6 => (
                6usize,
                usize::from(b[1]),
                b[3],
                b[4],
                u32::from(b[5]),
                false,
            ),
            _ => continue,
        };
        let total = hdr + len + 2 + if signed { 13 } else { 0 };
        if b.len() < total || sys != 1 || comp != 1 {
            continue;
        }
        let mut crc = 0xFFFFu16;
        for &x in &b[1..hdr + len] {
            crc = crc_accumulate(crc, x);
        }
        crc = crc_accumulate(crc, MavMessage::extra_crc(msgid));
        let wire = u16::from(b[hdr + len]) | u16::from(b[hdr + len + 1]) << 8;
        if crc == wire && (signed != want_unsigned) {
            return true;
        }
    }
    false
}

/// A cursor over the input; zeros past the end.
struct Ops<'a>(&'a [u8], usize);

impl Ops<'_> {
    fn u8(&mut self) -> u8 {
        let b = self.0.get(self.1).copied().unwrap_or(0);
        self.1 += 1;
        b
    }
    fn done(&self) -> bool {
        self.1 >= self.0.len()
    }
}

/// What one sequence did (so the tests can show the property was not vacuous).
#[derive(Debug, Default, Clone, Copy)]
pub struct Summary {
    /// 0 none, 1 required, 2 optional.
    pub mode: u8,
    /// Datagrams sent by attackers.
    pub attacker_datagrams: u32,
    /// Steps after which the autopilot was the peer.
    pub autopilot_peer_steps: u32,
    /// Steps after which an attacker was the peer.
    pub attacker_peer_steps: u32,
    /// The link's `peer_refused` and `peer_moves` at the end.
    pub refused: u64,
    /// See `refused`.
    pub moves: u64,
}

/// Runs one sequence (see the module docs); panics when the property fails.
pub fn run(data: &[u8]) -> Summary {
    let mut ops = Ops(data, 0);
    // 0: no signing, 1: signing required, 2: signing configured but optional.
    let mode = ops.u8() % 3;
    let signing = (mode > 0).then_some(SigningSetup {
        key: KEY,
        link_id: 0,
        require_signed: mode == 1,
    });
    let Ok(mut link) = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        signing,
        ..LinkConfig::default()
    }) else {
        return Summary::default();
    };
    let mut sum = Summary {
        mode,
        ..Summary::default()
    };
    let mut autopilot = Encoder::new(1, 1, (mode > 0).then_some((KEY, 0)));
    let mut forger = Encoder::new(1, 1, None);
    let mut wrong = Encoder::new(1, 1, Some((WRONG_KEY, 0)));
    let mut state = VehicleState::default();
    let mut history: Vec<Vec<u8>> = Vec::new();
    let mut eligible = [false; SENDERS];
    let mut autopilot_signed_accepted = false;
    let mut autopilot_heard_ns: Option<u64> = None;
    let mut now_ns = 1_000_000_000u64;
    let mut sign_ts = 1u64;
    let mut steps = 0;
    while !ops.done() && steps < 512 {
        steps += 1;
        let op = ops.u8();
        let who = 1 + usize::from(op >> 4) % (SENDERS - 1);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: steps,
            ..ATTITUDE_DATA::default()
        });
        let (from, datagram): (usize, Vec<u8>) = match op % 8 {
            0 | 1 => {
                sign_ts += 1 + u64::from(ops.u8());
                let msg = if op % 8 == 0 { &hb } else { &att };
                let d = autopilot.encode(msg, sign_ts).to_vec();
                history.push(d.clone());
                if history.len() > 64 {
                    history.remove(0);
                }
                (0, d)
            }
            2 => {
                let n = usize::from(ops.u8()) % 300;
                (who, (0..n).map(|_| ops.u8()).collect())
            }
            3 => {
                let full = autopilot.encode(&att, sign_ts).to_vec();
                let cut = usize::from(ops.u8()) % full.len();
                let mut d: Vec<u8> = (0..usize::from(ops.u8()) % 32).map(|_| ops.u8()).collect();
                d.extend_from_slice(&full[..cut]);
                (who, d)
            }
            4 => {
                let mut d = forger.encode(&hb, 0).to_vec();
                let k = 1 + usize::from(ops.u8()) % (d.len() - 1);
                d[k] ^= 1 + ops.u8() % 255;
                (who, d)
            }
            5 => {
                if history.is_empty() {
                    continue;
                }
                let j = usize::from(ops.u8()) % history.len();
                (who, history[j].clone())
            }
            6 => {
                let msg = if ops.u8() % 2 == 0 { &hb } else { &att };
                let d = if ops.u8() % 2 == 0 {
                    forger.encode(msg, 0).to_vec()
                } else {
                    wrong.encode(msg, sign_ts + 1_000_000).to_vec()
                };
                (who, d)
            }
            _ => {
                now_ns += u64::from(ops.u8()) * 10_000_000;
                continue;
            }
        };
        let before = link.peer();
        let autopilot_live = before == Some(addr(0))
            && autopilot_heard_ns.is_some_and(|t| now_ns.saturating_sub(t) < RELOCK_SILENCE_NS);
        link.ingest_datagram(addr(from), &datagram, now_ns, &mut state);
        if from != 0 {
            sum.attacker_datagrams += 1;
        }
        if from == 0 {
            eligible[0] = true;
            autopilot_heard_ns = Some(now_ns);
            autopilot_signed_accepted |= mode > 0;
        } else if mode != 1 && holds_autopilot_frame(&datagram, true) {
            // Unsigned frames count only where signing is not required; attackers cannot sign.
            eligible[from] = true;
        } else if mode == 0 && holds_autopilot_frame(&datagram, false) {
            // Without signing configured a signature block is not checked: any valid frame is.
            eligible[from] = true;
        }
        if let Some(p) = link.peer() {
            let i = (0..SENDERS).find(|&i| addr(i) == p);
            assert!(
                i.is_some_and(|i| eligible[i]),
                "mode {mode}: peer {p} never sent a complete valid frame (step {steps})"
            );
            if p == addr(0) {
                sum.autopilot_peer_steps += 1;
            } else {
                sum.attacker_peer_steps += 1;
            }
            if autopilot_signed_accepted {
                assert_eq!(p, addr(0), "mode {mode}: a signed lock moved to {p}");
            }
            if mode != 1 && autopilot_live && from != 0 {
                assert_eq!(p, addr(0), "mode {mode}: {p} took a live autopilot's lock");
            }
        }
        now_ns += 1_000_000;
    }
    sum.refused = link.stats().peer_refused;
    sum.moves = link.stats().peer_moves;
    sum
}
