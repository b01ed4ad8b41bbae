//! The README's main job end to end: the real stack flies the default scenario against the
//! simulated PX4 over real MAVLink — over loopback UDP (PX4 SITL style) and over a pty pair
//! (the serial path) — takes off, follows the imagined path around an obstacle it only sees with
//! its LiDAR, lands, and writes a ULog that the independent parser pyulog reads.

use hil::scenario::{builtin_suite_dir, Scenario};
use hil::sim::{run_scenario, SimOptions, SimTransport};
use imagineuav_tests::workspace_root;
use std::process::Command;

fn fly(
    transport: SimTransport,
) -> (
    hil::sim::ScenarioResult,
    std::path::PathBuf,
    tempfile::TempDir,
) {
    let s = Scenario::load(&builtin_suite_dir().join("pass_unseen_sign.toml"))
        .expect("default scenario");
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("flight.ulg");
    let opts = SimOptions {
        flight_log: Some(log.clone()),
        transport,
        ..SimOptions::default()
    };
    let (r, trace) = run_scenario(&s, &opts).expect("the flight runs");
    // take-off happened: the vehicle climbed to the take-off altitude
    let max_z = trace.p_enu_m.iter().map(|p| p.z).fold(f64::MIN, f64::max);
    assert!(max_z > 1.5, "never took off (max z {max_z:.2} m)");
    (r, log, dir)
}

fn pyulog_topics(log: &std::path::Path) -> String {
    let py = workspace_root().join(".venv/bin/python");
    let out = Command::new(&py)
        .arg("-c")
        .arg("import sys, pyulog\nu = pyulog.ULog(sys.argv[1])\nfor d in sorted(u.data_list, key=lambda d: d.name): print(d.name, len(d.data['timestamp']))\nprint('messages', len(u.logged_messages))")
        .arg(log)
        .output()
        .unwrap_or_else(|e| panic!("{} (run scripts/setup): {e}", py.display()));
    assert!(
        out.status.success(),
        "pyulog failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn count(topics: &str, name: &str) -> usize {
    topics
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{name} ")))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0)
}

#[test]
fn default_scenario_over_udp() {
    let (r, log, _dir) = fly(SimTransport::Udp);
    assert!(r.success, "{}: {}", r.name, r.failure);
    assert_eq!(r.collisions, 0);
    assert_eq!(r.final_phase, "landed");
    assert!(
        r.max_speed_mps <= 2.0 * 1.15,
        "speed {:.2} m/s well above v_max",
        r.max_speed_mps
    );
    let topics = pyulog_topics(&log);
    for t in [
        "vehicle_state",
        "setpoint",
        "stage_timing",
        "reference_polyline",
    ] {
        assert!(
            count(&topics, t) > 0,
            "topic {t} missing from the flight log:\n{topics}"
        );
    }
    // 100 Hz setpoints over a flight of tens of seconds
    assert!(count(&topics, "setpoint") > 1000, "{topics}");
}

#[test]
fn default_scenario_over_a_pty() {
    let (r, log, _dir) = fly(SimTransport::Pty);
    assert!(r.success, "{}: {}", r.name, r.failure);
    assert_eq!(r.collisions, 0);
    assert!(count(&pyulog_topics(&log), "vehicle_state") > 100);
}
