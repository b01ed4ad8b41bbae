//! The UDP peer cannot be stolen: a local attacker sending to our `udpin` port while the autopilot
//! streams never receives a setpoint, and every setpoint we send reaches the autopilot.
//!
//! Each test runs the real [`Link`] on loopback against an autopilot stand-in (its own socket and
//! encoder, signed when the test says so, telemetry at 100 Hz like PX4's ATTITUDE stream) and one
//! attack from a second socket, every 2 ms, for 1.2 s of 50 Hz setpoints. The attacks are those of
//! issue 12: the exact partial-header datagram that took the stream before the fix, random
//! datagrams rich in start bytes, bad-CRC frames carrying the autopilot's ids, the autopilot's own
//! frames replayed from the attacker's port, and frames forged with the autopilot's ids. Each runs
//! with signing required and without signing. `docs/security.md` lists what each proves.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use firmware_io::codec::{Encoder, FrameParser, Parsed};
use firmware_io::common::{MavMessage, ATTITUDE_DATA, HEARTBEAT_DATA};
use firmware_io::{Link, LinkConfig, Setpoint, SigningSetup, Vec3, VehicleState};

const KEY: [u8; 32] = [0x3C; 32];
const RUN: Duration = Duration::from_millis(1200);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Attack {
    /// 300 zero bytes and a MAVLink 2 header cut after 10 bytes (system 1, component 1).
    PartialHeader,
    /// Random bytes, one in four a start byte.
    Random,
    /// Complete frames with the autopilot's ids and a wrong CRC.
    BadCrc,
    /// The autopilot's own datagrams, re-sent from the attacker's port.
    Replay,
    /// Frames encoded with the autopilot's ids (and no key) by the attacker.
    Forged,
}

struct Outcome {
    sent_ms: Vec<u32>,
    received_ms: Vec<u32>,
    attacker_bytes: u64,
    attack_datagrams: u64,
    max_gap_ms: u32,
    stats: firmware_io::LinkStats,
}

fn xorshift(x: &mut u64) -> u64 {
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
    *x
}

/// Setpoints (by their `time_boot_ms`) found in a datagram sent to the autopilot.
fn setpoints_in(datagram: &[u8], out: &mut Vec<u32>) {
    let mut p = FrameParser::new();
    p.push(datagram);
    while let Some(x) = p.next_frame() {
        if let Parsed::Frame(f) = x {
            if let Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(m)) = f.decode() {
                out.push(m.time_boot_ms);
            }
        }
    }
}

fn run(attack: Attack, signed: bool) -> Outcome {
    let signing = signed.then_some(SigningSetup {
        key: KEY,
        link_id: 0,
        require_signed: true,
    });
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        signing,
        heartbeat_rate_hz: 1.0,
        ..LinkConfig::default()
    })
    .unwrap();
    let target: SocketAddr = ([127, 0, 0, 1], link.local_addr().unwrap().port()).into();
    let stop = Arc::new(AtomicBool::new(false));
    let (replay_tx, replay_rx) = mpsc::sync_channel::<Vec<u8>>(64);

    // The autopilot: 100 Hz telemetry, records every setpoint it receives.
    let ap_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    ap_sock
        .set_read_timeout(Some(Duration::from_millis(1)))
        .unwrap();
    let ap_stop = stop.clone();
    let autopilot = std::thread::spawn(move || {
        let mut enc = Encoder::new(1, 1, signed.then_some((KEY, 0)));
        let t0 = Instant::now();
        let mut next = t0;
        let mut i = 0u32;
        let mut received = Vec::new();
        let mut buf = [0u8; 2048];
        while !ap_stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if now >= next {
                next += Duration::from_millis(10);
                let ts = 1_000_000 + t0.elapsed().as_micros() as u64 / 10;
                let msg = if i % 100 == 0 {
                    MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
                } else {
                    MavMessage::ATTITUDE(ATTITUDE_DATA {
                        time_boot_ms: i,
                        ..ATTITUDE_DATA::default()
                    })
                };
                i += 1;
                let bytes = enc.encode(&msg, ts);
                ap_sock.send_to(bytes, target).unwrap();
                let _ = replay_tx.try_send(bytes.to_vec());
            }
            while let Ok((n, _)) = ap_sock.recv_from(&mut buf) {
                setpoints_in(&buf[..n], &mut received);
            }
        }
        received
    });

    // The first autopilot frames lock the peer before the attack starts.
    let clock = Instant::now();
    let now_ns = || clock.elapsed().as_nanos() as u64;
    let mut state = VehicleState::default();
    while link.peer().is_none() {
        link.poll(now_ns(), &mut state);
        assert!(
            clock.elapsed() < Duration::from_secs(10),
            "autopilot never heard"
        );
        std::thread::sleep(Duration::from_millis(1));
    }

    // The attacker.
    let at_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    at_sock.set_nonblocking(true).unwrap();
    let at_stop = stop.clone();
    let got_bytes = Arc::new(AtomicU64::new(0));
    let got = got_bytes.clone();
    let attacker = std::thread::spawn(move || {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut forger = Encoder::new(1, 1, None);
        let mut sent = 0u64;
        let mut buf = [0u8; 4096];
        let mut next = Instant::now();
        while !at_stop.load(Ordering::Relaxed) {
            while let Ok((n, _)) = at_sock.recv_from(&mut buf) {
                got.fetch_add(n as u64, Ordering::Relaxed);
            }
            if Instant::now() < next {
                std::thread::sleep(Duration::from_micros(200));
                continue;
            }
            next += Duration::from_millis(2);
            let datagram: Vec<u8> = match attack {
                Attack::PartialHeader => {
                    let mut d = vec![0u8; 300];
                    d.extend_from_slice(&[0xFD, 0xFF, 0, 0, 0, 1, 1, 0, 0, 0]);
                    d
                }
                Attack::Random => (0..(64 + xorshift(&mut rng) % 400))
                    .map(|_| {
                        let b = xorshift(&mut rng) as u8;
                        if b % 4 == 0 {
                            0xFD
                        } else {
                            b
                        }
                    })
                    .collect(),
                Attack::BadCrc => {
                    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
                    let mut d = forger.encode(&msg, 0).to_vec();
                    let crc_at = d.len() - 2;
                    d[crc_at] ^= 0x5A;
                    d
                }
                Attack::Replay => match replay_rx.try_recv() {
                    Ok(d) => d,
                    Err(_) => continue,
                },
                Attack::Forged => {
                    let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
                    forger.encode(&msg, 0).to_vec()
                }
            };
            if at_sock.send_to(&datagram, target).is_ok() {
                sent += 1;
            }
        }
        while let Ok((n, _)) = at_sock.recv_from(&mut buf) {
            got.fetch_add(n as u64, Ordering::Relaxed);
        }
        sent
    });

    // Our side: 50 Hz setpoints on a deadline schedule, polling in between.
    let mut sent_ms = Vec::new();
    let t_end = Instant::now() + RUN;
    let mut next = Instant::now();
    while Instant::now() < t_end {
        let now = now_ns();
        link.poll(now, &mut state);
        if Instant::now() >= next {
            next += Duration::from_millis(20);
            let sp = Setpoint {
                p_enu_m: Vec3::new(0.0, 0.0, 2.0),
                v_enu_mps: None,
                a_enu_mps2: None,
                yaw_enu_rad: None,
                yaw_rate_enu_radps: None,
            };
            if link.send_setpoint(&sp, now).unwrap() {
                sent_ms.push((now / 1_000_000) as u32);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // Let the last datagrams land, then stop both threads.
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::Relaxed);
    let attack_datagrams = attacker.join().unwrap();
    let mut received_ms = autopilot.join().unwrap();
    received_ms.dedup();
    let max_gap_ms = received_ms
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]))
        .max()
        .unwrap_or(u32::MAX);
    Outcome {
        sent_ms,
        received_ms,
        attacker_bytes: got_bytes.load(Ordering::Relaxed),
        attack_datagrams,
        max_gap_ms,
        stats: *link.stats(),
    }
}

fn check(attack: Attack, signed: bool) {
    let o = run(attack, signed);
    println!(
        "{attack:?} signed={signed}: {} attack datagrams, {} setpoints sent, {} received, \
         attacker got {} bytes, widest gap between sent setpoints {} ms, {:?}",
        o.attack_datagrams,
        o.sent_ms.len(),
        o.received_ms.len(),
        o.attacker_bytes,
        o.max_gap_ms,
        o.stats
    );
    assert!(o.attack_datagrams > 50, "the attack did not run");
    assert!(o.sent_ms.len() > 30, "too few setpoints sent");
    assert_eq!(o.attacker_bytes, 0, "the attacker received our frames");
    // Every setpoint we sent reached the autopilot, in order: the stream was never redirected,
    // so the autopilot saw no gap that our own send schedule did not have.
    assert_eq!(o.received_ms, o.sent_ms, "setpoints lost to the autopilot");
    assert_eq!(o.stats.peer_moves, 0, "the peer moved");
    if matches!(attack, Attack::Replay | Attack::Forged) && !signed {
        assert!(o.stats.peer_refused > 0, "{:?}", o.stats);
    }
    if attack == Attack::Replay && signed {
        assert!(o.stats.replayed > 0, "{:?}", o.stats);
    }
}

#[test]
fn partial_header_attack_signed() {
    check(Attack::PartialHeader, true);
}

#[test]
fn partial_header_attack_unsigned() {
    check(Attack::PartialHeader, false);
}

#[test]
fn random_datagrams_signed() {
    check(Attack::Random, true);
}

#[test]
fn random_datagrams_unsigned() {
    check(Attack::Random, false);
}

#[test]
fn bad_crc_frames_with_autopilot_ids_signed() {
    check(Attack::BadCrc, true);
}

#[test]
fn bad_crc_frames_with_autopilot_ids_unsigned() {
    check(Attack::BadCrc, false);
}

#[test]
fn replayed_autopilot_frames_from_another_port_signed() {
    check(Attack::Replay, true);
}

#[test]
fn replayed_autopilot_frames_from_another_port_unsigned() {
    check(Attack::Replay, false);
}

#[test]
fn forged_autopilot_frames_signed() {
    check(Attack::Forged, true);
}

#[test]
fn forged_autopilot_frames_unsigned_while_the_autopilot_streams() {
    check(Attack::Forged, false);
}

/// The pre-fix failure, reproduced at the parser level: the partial header followed by an
/// autopilot frame in the *next* datagram. Per-datagram parsing must find the autopilot frame
/// and credit it to the autopilot, not to the attacker.
#[test]
fn a_partial_frame_never_joins_the_next_datagram() {
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        ..LinkConfig::default()
    })
    .unwrap();
    let ap: SocketAddr = ([127, 0, 0, 1], 14580).into();
    let attacker: SocketAddr = ([127, 0, 0, 1], 40000).into();
    let mut enc = Encoder::new(1, 1, None);
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let mut state = VehicleState::default();
    link.ingest_datagram(ap, enc.encode(&hb, 0), 0, &mut state);
    assert_eq!(link.peer(), Some(ap));
    let mut partial = vec![0u8; 300];
    partial.extend_from_slice(&[0xFD, 0xFF, 0, 0, 0, 1, 1, 0, 0, 0]);
    for k in 0..20u64 {
        link.ingest_datagram(attacker, &partial, k * 2_000_000, &mut state);
        link.ingest_datagram(ap, enc.encode(&hb, 0), k * 2_000_000 + 1, &mut state);
    }
    assert_eq!(link.peer(), Some(ap));
    assert_eq!(state.heartbeat.count, 21, "{:?}", link.stats());
    // One start byte per datagram waited for bytes that never came; the rest is garbage.
    assert_eq!(link.stats().truncated_bytes, 20);
    // A frame behind a false start byte in the same datagram is still found.
    let mut d = vec![0xFD, 0x40];
    d.extend_from_slice(enc.encode(&hb, 0));
    link.ingest_datagram(ap, &d, 50_000_000, &mut state);
    assert_eq!(state.heartbeat.count, 22, "{:?}", link.stats());
}
