//! A serial device that disappears and comes back (socat pty pair stopped and re-created under
//! the same names): the link notices, reopens it and telemetry resumes, without a restart.

mod common;

use std::io::Write;
use std::time::Duration;

use firmware_io::codec::Encoder;
use firmware_io::common::{MavMessage, HEARTBEAT_DATA};
use firmware_io::{Link, LinkConfig, VehicleState};

fn feed_until(
    link: &mut Link,
    state: &mut VehicleState,
    clock: &common::Clock,
    dev: Option<&std::path::Path>,
    enc: &mut Encoder,
    done: impl Fn(&Link, &VehicleState) -> bool,
) {
    let mut w = dev.map(|d| {
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(d)
            .expect("open pty peer side")
    });
    let deadline = clock.now_ns() + 15_000_000_000;
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0006_0000,
        ..HEARTBEAT_DATA::default()
    });
    while !done(link, state) {
        let now = clock.now_ns();
        assert!(now < deadline, "timed out; stats {:?}", link.stats());
        if let Some(w) = w.as_mut() {
            let _ = w.write_all(enc.encode(&hb, 0));
        }
        link.poll(now, state);
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn pty_closed_and_recreated_reconnects() {
    if !common::have_socat() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut pty = common::PtyPair::start(dir.path());
    let url = format!("serial:{}:921600", pty.a.display());
    let mut link = Link::open(LinkConfig {
        url,
        ..LinkConfig::default()
    })
    .unwrap();
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    let mut enc = Encoder::new(1, 1, None);
    feed_until(
        &mut link,
        &mut state,
        &clock,
        Some(&pty.b),
        &mut enc,
        |_, s| s.heartbeat.count >= 5,
    );
    let b = pty.b.clone();
    pty.stop();
    feed_until(&mut link, &mut state, &clock, None, &mut enc, |l, _| {
        !l.connected()
    });
    assert_eq!(link.stats().disconnects, 1);
    let before = state.heartbeat.count;
    // Nothing to reopen yet: polling keeps going without error.
    for _ in 0..30 {
        link.poll(clock.now_ns(), &mut state);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!link.connected());
    let pty2 = common::PtyPair::start(dir.path());
    assert_eq!(pty2.b, b);
    feed_until(
        &mut link,
        &mut state,
        &clock,
        Some(&pty2.b),
        &mut enc,
        |l, s| l.connected() && s.heartbeat.count >= before + 5,
    );
    assert_eq!(link.stats().reconnects, 1);
    assert_eq!(link.stats().bad_crc, 0);
    drop(pty2);
}
