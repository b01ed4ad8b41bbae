//! The OFFBOARD handshake against an independent peer: pymavlink playing PX4 over UDP and over a
//! socat pty pair. The peer checks the prestream rule itself and reports the setpoints it decoded.

mod common;

use std::process::{Child, Command as Proc};
use std::time::Duration;

use firmware_io::{
    Health, Link, LinkConfig, Offboard, OffboardConfig, Phase, Px4Mode, Setpoint, Vec3,
    VehicleState,
};

fn setpoint() -> Setpoint {
    Setpoint {
        p_enu_m: Vec3::new(1.0, 2.0, 3.0),
        v_enu_mps: Some(Vec3::new(0.5, -0.5, 0.25)),
        a_enu_mps2: Some(Vec3::new(0.1, 0.2, -0.3)),
        yaw_enu_rad: Some(0.3),
        yaw_rate_enu_radps: None,
    }
}

fn spawn_peer(args: &[&str], report: &std::path::Path) -> Option<Child> {
    let py = common::python()?;
    Some(
        Proc::new(py)
            .arg(common::peer_script("px4_peer.py"))
            .args(args)
            .arg("--report")
            .arg(report)
            .spawn()
            .expect("spawn peer"),
    )
}

fn fly(mut link: Link, mut peer: Child, report: &std::path::Path) {
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    let mut ob = Offboard::new(OffboardConfig {
        prestream_s: 1.5,
        command_ack_timeout_s: 1.0,
        ..OffboardConfig::default()
    });
    let mut phases = vec![ob.phase()];
    let mut active_since = None;
    let sp = setpoint();
    let mut next_sp = 0u64;
    let deadline = 30_000_000_000u64;
    // Wait for the first autopilot heartbeat before starting (the link learns the peer from it).
    while state.heartbeat.rx_ns.is_none() && clock.now_ns() < deadline {
        link.poll(clock.now_ns(), &mut state);
        std::thread::sleep(Duration::from_millis(5));
    }
    ob.start(clock.now_ns());
    phases.push(ob.phase());
    while clock.now_ns() < deadline {
        let now = clock.now_ns();
        link.poll(now, &mut state);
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
        if let Some((cmd, conf)) = out.command {
            link.send_command(cmd, conf, now).unwrap();
        }
        if link.heartbeat_due(now) {
            link.send_heartbeat(Health::Active, now).unwrap();
        }
        if ob.phase() == Phase::Active {
            let since = *active_since.get_or_insert(now);
            if now - since > 500_000_000 {
                ob.land(now);
                phases.push(ob.phase());
            }
        }
        if ob.phase() == Phase::Landed {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let status = peer.wait().unwrap();
    assert!(status.success());
    assert_eq!(
        phases,
        vec![
            Phase::Idle,
            Phase::Prestreaming,
            Phase::RequestingOffboard,
            Phase::Arming,
            Phase::Active,
            Phase::Landing,
            Phase::Landed
        ],
        "stats {:?}",
        link.stats()
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    // The peer accepted OFFBOARD only after > 1 s of setpoints, first time.
    assert_eq!(r["rejected_mode_requests"], 0);
    assert!(r["mode_accept_after_s"].as_f64().unwrap() > 1.0);
    let cmds: Vec<u64> = r["commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c[0].as_u64().unwrap())
        .collect();
    assert_eq!(cmds, vec![176, 400, 21]);
    assert_eq!(r["commands"][0][1], 1.0);
    assert_eq!(r["commands"][0][2], 6.0);
    // The setpoints pymavlink decoded: NED values and type_mask.
    let s = &r["last_setpoint"];
    let f = |k: &str| s[k].as_f64().unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
    assert!(
        close(f("x"), 2.0) && close(f("y"), 1.0) && close(f("z"), -3.0),
        "{s}"
    );
    assert!(
        close(f("vx"), -0.5) && close(f("vy"), 0.5) && close(f("vz"), -0.25),
        "{s}"
    );
    assert!(
        close(f("afx"), 0.2) && close(f("afy"), 0.1) && close(f("afz"), 0.3),
        "{s}"
    );
    assert!(close(f("yaw"), std::f64::consts::FRAC_PI_2 - 0.3), "{s}");
    assert_eq!(
        s["type_mask"], 2048,
        "pos+vel+acc+yaw: only yaw_rate ignored"
    );
    assert_eq!(s["coordinate_frame"], 1, "MAV_FRAME_LOCAL_NED");
    assert_eq!(
        (s["target_system"].as_u64(), s["target_component"].as_u64()),
        (Some(1), Some(1))
    );
    assert!(r["setpoints"].as_u64().unwrap() > 50);
    // Our heartbeat as the peer saw it.
    let hb = &r["heartbeat"];
    assert_eq!(hb["type"], 18, "MAV_TYPE_ONBOARD_CONTROLLER");
    assert_eq!(hb["system_status"], 4, "MAV_STATE_ACTIVE");
    assert_eq!(hb["srcComponent"], 191);
    // The state we decoded equals what the peer sent (NED/FRD -> ENU/FLU).
    let lp = state.local_position;
    assert!(
        (lp.p_enu_m - Vec3::new(-2.5, 1.5, 3.25)).norm() < 1e-6,
        "{lp:?}"
    );
    assert!(
        (lp.v_enu_mps - Vec3::new(-0.25, 0.5, -0.125)).norm() < 1e-6,
        "{lp:?}"
    );
    let att = state.attitude;
    assert!(
        (att.q_enu_flu * Vec3::x() - Vec3::x()).norm() < 1e-6,
        "PX4 yaw 90 deg = facing east"
    );
    assert!((att.w_flu_radps - Vec3::new(0.1, -0.2, -0.3)).norm() < 1e-6);
    let b = state.battery;
    assert!(
        (b.voltage_v.unwrap() - 15.8).abs() < 1e-9 && (b.current_a.unwrap() - 12.34).abs() < 1e-9
    );
    assert_eq!(b.remaining_pct, Some(77));
    assert!(!state.armed());
    assert_eq!(state.mode(), Px4Mode::AutoLoiter);
    assert_eq!(state.last_ack.map(|a| (a.command, a.result)), Some((21, 0)));
    assert_eq!(link.stats().bad_crc, 0);
}

#[test]
fn handshake_over_udp() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.json");
    let link = Link::open(LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        heartbeat_rate_hz: 5.0,
        ..LinkConfig::default()
    })
    .unwrap();
    let port = link.local_addr().unwrap().port().to_string();
    let Some(peer) = spawn_peer(&["--udp", &port], &report) else {
        return;
    };
    fly(link, peer, &report);
}

#[test]
fn handshake_over_pty() {
    if !common::have_socat() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.json");
    let pty = common::PtyPair::start(dir.path());
    let url = format!("serial:{}:921600", pty.a.display());
    let link = Link::open(LinkConfig {
        url,
        heartbeat_rate_hz: 5.0,
        ..LinkConfig::default()
    })
    .unwrap();
    let dev = pty.b.display().to_string();
    let Some(peer) = spawn_peer(&["--dev", &dev], &report) else {
        return;
    };
    fly(link, peer, &report);
    drop(pty);
}
