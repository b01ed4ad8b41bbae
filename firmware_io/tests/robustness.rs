//! Bad input never panics and the parser resynchronises; frames from foreign ids are ignored.

mod common;

use firmware_io::codec::{Encoder, FrameParser, Parsed};
use firmware_io::common::{MavMessage, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};
use firmware_io::tlog::{count_tlog, read_tlog};
use firmware_io::{Link, LinkConfig, Px4Mode, VehicleState};

/// Small deterministic PRNG (xorshift64*).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

fn frames(n: u32) -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(1, 1, None);
    (0..n)
        .map(|i| {
            let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: i,
                x: i as f32,
                ..Default::default()
            });
            enc.encode(&m, 0).to_vec()
        })
        .collect()
}

fn parse_all(bytes: &[u8], chunk: usize) -> Vec<u32> {
    let mut p = FrameParser::new();
    let mut got = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        let mut off = 0;
        while off < c.len() {
            off += p.push(&c[off..]);
            while let Some(x) = p.next_frame() {
                if let Parsed::Frame(f) = x {
                    if let Ok(MavMessage::LOCAL_POSITION_NED(m)) = f.decode() {
                        got.push(m.time_boot_ms);
                    }
                }
            }
        }
    }
    got
}

#[test]
fn garbage_between_frames_resyncs_and_loses_no_frame() {
    let fs = frames(500);
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let mut stream = Vec::new();
    for f in &fs {
        let n = (rng.next() % 40) as usize;
        for _ in 0..n {
            // Biased garbage: many start bytes, so false frame starts are common.
            let b = rng.next() as u8;
            stream.push(if b % 4 == 0 {
                0xFD
            } else if b % 7 == 0 {
                0xFE
            } else {
                b
            });
        }
        stream.extend_from_slice(f);
    }
    // A false start byte near the end waits for its declared length; on a live link the next
    // bytes resolve it. Model that with a tail of idle bytes.
    stream.extend_from_slice(&[0u8; 300]);
    for chunk in [1usize, 7, 64, 4096] {
        let got = parse_all(&stream, chunk);
        assert!(
            got == (0..500).collect::<Vec<u32>>(),
            "chunk {chunk}: got {} of 500 frames",
            got.len()
        );
    }
}

#[test]
fn truncated_frames_do_not_hide_the_next_ones() {
    let fs = frames(300);
    let mut rng = Rng(42);
    let mut stream = Vec::new();
    let mut whole = Vec::new();
    for (i, f) in fs.iter().enumerate() {
        if i % 3 == 1 {
            let cut = 1 + (rng.next() as usize % (f.len() - 1));
            stream.extend_from_slice(&f[..cut]);
        } else {
            stream.extend_from_slice(f);
            whole.push(i as u32);
        }
    }
    stream.extend_from_slice(&[0u8; 300]);
    let got = parse_all(&stream, 13);
    assert!(
        got == whole,
        "got {} of {} whole frames",
        got.len(),
        whole.len()
    );
}

#[test]
fn random_bytes_and_mutated_tlog_never_panic() {
    let mut rng = Rng(7);
    let noise: Vec<u8> = (0..200_000).map(|_| rng.next() as u8).collect();
    let got = parse_all(&noise, 333);
    assert!(got.len() < 2, "noise decoded as {} frames", got.len());
    let _ = count_tlog(&noise);
    let path = common::root()
        .join("fixtures")
        .join("ardusub_log_tools_small.tlog");
    let mut data = read_tlog(&path).unwrap();
    data.truncate(300_000);
    for _ in 0..2_000 {
        let i = rng.next() as usize % data.len();
        data[i] = rng.next() as u8;
    }
    let c = count_tlog(&data);
    assert!(c.total > 1_000 && c.bad > 0);
    let got = parse_all(&data, 1000);
    assert!(!got.is_empty() || c.total > 0);
}

#[test]
fn foreign_system_and_component_are_ignored_and_counted() {
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        ..LinkConfig::default()
    })
    .unwrap();
    let port = link.local_addr().unwrap().port();
    let sender = |sys: u8, comp: u8| {
        Link::open(LinkConfig {
            url: format!("udpout:127.0.0.1:{port}"),
            system_id: sys,
            component_id: comp,
            ..LinkConfig::default()
        })
        .unwrap()
    };
    let mut foreign_sys = sender(2, 1);
    let mut foreign_comp = sender(1, 42);
    let mut px4 = sender(1, 1);
    let hb = |mode: Px4Mode| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: mode.to_custom_mode(),
            ..HEARTBEAT_DATA::default()
        })
    };
    px4.send_message(&hb(Px4Mode::Offboard), 0).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    // Foreign frames arrive last: they must neither update the state nor redirect our stream.
    for _ in 0..5 {
        foreign_sys.send_message(&hb(Px4Mode::Manual), 0).unwrap();
        foreign_comp.send_message(&hb(Px4Mode::Acro), 0).unwrap();
    }
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    while clock.now_ns() < 5_000_000_000 && link.stats().rx_frames < 11 {
        link.poll(clock.now_ns(), &mut state);
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    assert_eq!(link.stats().ignored_foreign, 10);
    assert_eq!(state.heartbeat.count, 1);
    assert_eq!(state.mode(), Px4Mode::Offboard);
    assert!(link
        .send_heartbeat(firmware_io::Health::Active, clock.now_ns())
        .unwrap());
    let mut scratch = VehicleState::default();
    let t_end = clock.now_ns() + 300_000_000;
    while clock.now_ns() < t_end {
        for l in [&mut px4, &mut foreign_sys, &mut foreign_comp] {
            l.poll(clock.now_ns(), &mut scratch);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(
        px4.stats().rx_frames,
        1,
        "our heartbeat goes to the autopilot"
    );
    assert_eq!(
        foreign_sys.stats().rx_frames + foreign_comp.stats().rx_frames,
        0
    );
}
