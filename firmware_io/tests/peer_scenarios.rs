//! OFFBOARD protocol edge cases against the pymavlink PX4 peer over UDP: a too-short prestream
//! is rejected by the peer and recovered by our retries; a pilot takeover (mode switch to
//! POSCTL) is detected, reported, and the setpoint stream stops.

mod common;

use std::process::Command as Proc;
use std::time::Duration;

use firmware_io::offboard::LostReason;
use firmware_io::{
    Health, Link, LinkConfig, Offboard, OffboardConfig, Phase, Px4Mode, Setpoint, Vec3,
    VehicleState,
};

struct Flight {
    phases: Vec<Phase>,
    report: serde_json::Value,
}

fn fly(
    ob_cfg: OffboardConfig,
    peer_args: &[&str],
    land_after_active_s: Option<f64>,
) -> Option<Flight> {
    let py = common::python()?;
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.json");
    let mut link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        heartbeat_rate_hz: 5.0,
        ..LinkConfig::default()
    })
    .unwrap();
    let port = link.local_addr().unwrap().port().to_string();
    let mut peer = Proc::new(py)
        .arg(common::peer_script("px4_peer.py"))
        .args(["--udp", &port])
        .args(peer_args)
        .arg("--report")
        .arg(&report)
        .spawn()
        .unwrap();
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    let mut ob = Offboard::new(ob_cfg);
    let mut phases = vec![ob.phase()];
    let sp = Setpoint::position(Vec3::new(0.0, 0.0, 2.0));
    let mut next_sp = 0;
    let mut active_since = None;
    let mut started = false;
    loop {
        let now = clock.now_ns();
        assert!(
            now < 30_000_000_000,
            "peer did not finish; phases {phases:?}"
        );
        link.poll(now, &mut state);
        if !started && state.heartbeat.rx_ns.is_some() {
            ob.start(now);
            phases.push(ob.phase());
            started = true;
        }
        let out = ob.step(now, &state);
        if out.changed {
            phases.push(ob.phase());
        }
        if out.stream_setpoints && now >= next_sp {
            next_sp = now + 20_000_000;
            if link.send_setpoint(&sp, now).unwrap() {
                ob.note_setpoint_sent(now);
            }
        }
        if let Some((cmd, attempt)) = out.command {
            link.send_command(cmd, attempt, now).unwrap();
        }
        if link.heartbeat_due(now) {
            link.send_heartbeat(Health::Active, now).unwrap();
        }
        if let (Some(after), Phase::Active) = (land_after_active_s, ob.phase()) {
            let since = *active_since.get_or_insert(now);
            if (now - since) as f64 > after * 1e9 {
                ob.land(now);
                phases.push(ob.phase());
            }
        }
        if let Some(status) = peer.try_wait().unwrap() {
            assert!(status.success());
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let report = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    Some(Flight { phases, report })
}

#[test]
fn too_short_prestream_is_rejected_then_retried_until_accepted() {
    // We request after 0.6 s; the peer (like PX4) wants > 1 s and answers TEMPORARILY_REJECTED.
    let cfg = OffboardConfig {
        prestream_s: 0.6,
        command_ack_timeout_s: 0.25,
        command_retries: 8,
        ..OffboardConfig::default()
    };
    let Some(f) = fly(cfg, &[], Some(0.3)) else {
        return;
    };
    assert_eq!(
        f.phases,
        vec![
            Phase::Idle,
            Phase::Prestreaming,
            Phase::RequestingOffboard,
            Phase::Arming,
            Phase::Active,
            Phase::Landing,
            Phase::Landed
        ]
    );
    let rejected = f.report["rejected_mode_requests"].as_u64().unwrap();
    assert!(rejected >= 1, "{}", f.report);
    assert!(f.report["mode_accept_after_s"].as_f64().unwrap() > 1.0);
    // Each retry carries the next confirmation number.
    let confirmations: Vec<u64> = f.report["commands"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c[0] == 176)
        .map(|c| c[3].as_u64().unwrap())
        .collect();
    assert_eq!(confirmations, (0..=rejected).collect::<Vec<u64>>());
}

#[test]
fn pilot_takeover_is_detected_and_commanding_stops() {
    let cfg = OffboardConfig {
        prestream_s: 1.5,
        command_ack_timeout_s: 1.0,
        ..OffboardConfig::default()
    };
    let Some(f) = fly(cfg, &["--takeover-after", "0.5"], None) else {
        return;
    };
    assert_eq!(f.report["takeover"], true);
    assert_eq!(
        f.phases,
        vec![
            Phase::Idle,
            Phase::Prestreaming,
            Phase::RequestingOffboard,
            Phase::Arming,
            Phase::Active,
            Phase::OffboardLost(LostReason::ModeChanged(Px4Mode::Posctl))
        ]
    );
    assert_eq!(f.report["setpoints_after_takeover"], 0, "{}", f.report);
}
