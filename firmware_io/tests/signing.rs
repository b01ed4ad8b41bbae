//! MAVLink 2 signing: a signed link rejects unsigned, wrongly signed and replayed frames, and
//! pymavlink (an independent signer) accepts the frames our link signs.

mod common;

use std::time::Duration;

use firmware_io::common::{MavMessage, HEARTBEAT_DATA};
use firmware_io::{Health, Link, LinkConfig, Px4Mode, SigningSetup, VehicleState};

fn hex(k: &[u8; 32]) -> String {
    k.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn signed_link_against_pymavlink() {
    let Some(py) = common::python() else { return };
    let key = [0x5Au8; 32];
    let wrong = [0xA5u8; 32];
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("link.key");
    std::fs::write(&key_file, hex(&key)).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let loaded = firmware_io::load_signing_key(&key_file).unwrap();
    let signing = Some(SigningSetup {
        key: loaded,
        link_id: 1,
        require_signed: true,
    });
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        signing,
        heartbeat_rate_hz: 10.0,
        ..LinkConfig::default()
    })
    .unwrap();
    let report = dir.path().join("report.json");
    let port = link.local_addr().unwrap().port().to_string();
    let mut peer = std::process::Command::new(py)
        .arg(common::peer_script("sign_peer.py"))
        .args([
            "--udp",
            &port,
            "--key",
            &hex(&key),
            "--wrong-key",
            &hex(&wrong),
            "--report",
        ])
        .arg(&report)
        .spawn()
        .unwrap();
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    loop {
        let now = clock.now_ns();
        link.poll(now, &mut state);
        if link.heartbeat_due(now) {
            link.send_heartbeat(Health::Critical, now).unwrap();
        }
        if let Some(status) = peer.try_wait().unwrap() {
            assert!(status.success());
            break;
        }
        assert!(now < 30_000_000_000, "peer did not finish");
        std::thread::sleep(Duration::from_millis(5));
    }
    link.poll(clock.now_ns(), &mut state);
    let s = *link.stats();
    assert_eq!(
        state.heartbeat.count, 10,
        "exactly the 10 correctly signed heartbeats: {s:?}"
    );
    assert_eq!(state.mode(), Px4Mode::Offboard);
    assert_eq!(s.unsigned_rejected, 5, "{s:?}");
    assert_eq!(s.bad_signature, 5, "{s:?}");
    assert_eq!(s.replayed, 1, "{s:?}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(r["goodsig"].as_u64().unwrap() >= 5, "{r}");
    assert_eq!(r["received_ok"], r["goodsig"], "{r}");
    assert_eq!(r["badsig"], 0, "{r}");
    assert_eq!(r["bad_data"], 0, "{r}");
}

#[test]
fn optional_signing_accepts_unsigned_but_not_wrongly_signed() {
    let key = [1u8; 32];
    let signing = Some(SigningSetup {
        key,
        link_id: 0,
        require_signed: false,
    });
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        signing,
        ..LinkConfig::default()
    })
    .unwrap();
    let port = link.local_addr().unwrap().port();
    let px4 = |signing| {
        Link::open(LinkConfig {
            url: format!("udpout:127.0.0.1:{port}"),
            system_id: 1,
            component_id: 1,
            signing,
            ..LinkConfig::default()
        })
        .unwrap()
    };
    let mut plain = px4(None);
    let mut wrong = px4(Some(SigningSetup {
        key: [2u8; 32],
        link_id: 0,
        require_signed: false,
    }));
    let mut good = px4(Some(SigningSetup {
        key,
        link_id: 0,
        require_signed: false,
    }));
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    let mut frames = 0;
    let mut deliver = |from: &mut Link, link: &mut Link, state: &mut VehicleState| {
        for i in 0..3 {
            from.send_message(&hb, clock.now_ns() + i).unwrap();
        }
        frames += 3;
        while link.stats().rx_frames < frames && clock.now_ns() < 5_000_000_000 {
            link.poll(clock.now_ns(), state);
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    // Unsigned frames are accepted: the plain sender becomes the peer.
    deliver(&mut plain, &mut link, &mut state);
    assert_eq!(state.heartbeat.count, 3);
    assert_eq!(
        link.peer(),
        plain
            .local_addr()
            .map(|a| ([127, 0, 0, 1], a.port()).into())
    );
    // Wrongly signed frames are rejected whoever sends them.
    deliver(&mut wrong, &mut link, &mut state);
    assert_eq!(state.heartbeat.count, 3);
    assert_eq!(link.stats().bad_signature, 3);
    // A correctly signed frame takes the lock at once ...
    deliver(&mut good, &mut link, &mut state);
    assert_eq!(state.heartbeat.count, 6);
    assert_eq!(link.stats().peer_moves, 1);
    assert_eq!(
        link.peer(),
        good.local_addr().map(|a| ([127, 0, 0, 1], a.port()).into())
    );
    // ... and from then on only a signed frame can move it: the plain sender is refused.
    deliver(&mut plain, &mut link, &mut state);
    assert_eq!(state.heartbeat.count, 6);
    assert_eq!(link.stats().peer_refused, 3);
    assert_eq!(link.stats().unsigned_rejected, 0);
}
