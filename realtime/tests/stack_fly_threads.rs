//! `fly::run` — the threaded driver on the monotonic clock — flies a short mission against the
//! kinematic PX4 stand-in running on its own thread at 100 Hz, with a recorded reference, the
//! ULog flight log and the control socket.

#[path = "../../tests/src/oracle.rs"]
mod oracle;
mod stack_support;

use firmware_io::Vec3;
use realtime::fly::{self, FlyOptions, RecordedReferences};
use realtime::mission::{MissionParams, Phase};
use realtime::stats::Stage;
use stack_support::{spawn_fake_px4, threaded_config};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[test]
fn fly_takes_off_follows_and_lands_on_threads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cfg, port) = threaded_config(dir.path());
    let stop = Arc::new(AtomicBool::new(false));
    let px4 = spawn_fake_px4(
        port,
        stop.clone(),
        |_| {},
        |px4| (px4.p_enu_m, px4.armed, px4.setpoints_rx),
    );
    let reference: Vec<Vec3> = (0..=6)
        .map(|i| Vec3::new(0.5 * i as f64, 0.0, 1.0))
        .collect();
    let opts = FlyOptions {
        mission: MissionParams {
            takeoff_altitude_m: 1.0,
            hover_at_end_s: 0.5,
            ..MissionParams::default()
        },
        references: Some(Box::new(RecordedReferences::new(vec![(0.0, reference)]))),
        max_duration_s: Some(40.0),
        ..FlyOptions::default()
    };
    let summary = fly::run(&cfg, opts).expect("flight");
    std::thread::sleep(std::time::Duration::from_millis(300));
    stop.store(true, Ordering::Release);
    let (p, _armed, rx) = px4.join().expect("px4");
    let st = &summary.status;
    assert_eq!(st.phase, Phase::Landed, "{}", summary.report());
    assert!(st.counters.replans_accepted > 0);
    assert!(
        st.setpoints_sent > 100 && rx > 100,
        "{} sent, {rx} received",
        st.setpoints_sent
    );
    assert!(
        (p.x - 3.0).abs() < 0.5 && p.z < 0.05,
        "landed at the reference end: {p:?}"
    );
    let lateness = summary.latency.summary(Stage::TickLateness);
    assert!(
        lateness.n > 300,
        "lateness measured every tick: {lateness:?}"
    );
    assert!(summary.latency.summary(Stage::Replan).n > 0);
    let logs: Vec<_> = std::fs::read_dir(dir.path().join("logs"))
        .expect("log dir")
        .collect();
    assert_eq!(logs.len(), 1, "one ULog written");
    let log = logs[0].as_ref().expect("entry").path();
    check_plan_records(&log);
}

/// pyulog (the independent parser) finds the reference as taken in and the accepted trajectories,
/// and the last trajectory's control points end at the reference's end.
fn check_plan_records(log: &std::path::Path) {
    let Some(py) = oracle::python() else { return };
    let script = r#"
import json, sys
from pyulog import ULog
u = ULog(sys.argv[1])
d = {x.name: x.data for x in u.data_list}
r = d['reference_polyline']
t = d['active_trajectory']
n = int(r['count'][0])
last = len(t['timestamp']) - 1
ids = [int(i) for i in t['trajectory_id']]
# chunks of the last trajectory, in order
rows = [k for k in range(len(ids)) if ids[k] == ids[-1]]
pts = []
for k in rows:
    for j in range(int(t['count'][k])):
        pts.append([float(t['%s_enu_m[%d]' % (a, j)][k]) for a in 'xyz'])
print(json.dumps({
    'ref_chunks': len(r['timestamp']),
    'ref': [[float(r['%s_enu_m[%d]' % (a, j)][0]) for a in 'xyz'] for j in range(n)],
    'traj_chunks': len(t['timestamp']),
    'distinct_ids': len(set(ids)),
    'total_points': int(t['total_points'][last]),
    'knot_s': float(t['knot_interval_s'][last]),
    'last_pts': pts,
}))
"#;
    let out = std::process::Command::new(&py)
        .arg("-c")
        .arg(script)
        .arg(log)
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "pyulog: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["ref_chunks"], 1, "one reference taken in: {v}");
    let r = v["ref"].as_array().expect("ref");
    assert_eq!(r.len(), 7, "{v}");
    for (i, p) in r.iter().enumerate() {
        assert!(
            (p[0].as_f64().unwrap() - 0.5 * i as f64).abs() < 1e-6,
            "{v}"
        );
        assert!((p[2].as_f64().unwrap() - 1.0).abs() < 1e-6, "{v}");
    }
    assert!(
        v["distinct_ids"].as_u64().unwrap() > 1,
        "replans logged: {v}"
    );
    assert!(v["knot_s"].as_f64().unwrap() > 0.0, "{v}");
    let pts = v["last_pts"].as_array().expect("pts");
    assert_eq!(pts.len() as u64, v["total_points"].as_u64().unwrap(), "{v}");
    let end = pts.last().expect("points");
    let d = ((end[0].as_f64().unwrap() - 3.0).powi(2) + (end[2].as_f64().unwrap() - 1.0).powi(2))
        .sqrt();
    assert!(
        d < 0.3,
        "last trajectory ends at the reference end: {end:?}"
    );
}

#[test]
fn a_hung_planner_loop_stops_the_stream_and_reports_critical() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cfg, port) = threaded_config(dir.path());
    let stop = Arc::new(AtomicBool::new(false));
    let was = Arc::new(AtomicBool::new(false));
    let was2 = was.clone();
    let px4 = spawn_fake_px4(
        port,
        stop.clone(),
        move |px4| {
            if px4.offboard() {
                was2.store(true, Ordering::Relaxed);
            }
        },
        move |px4| {
            (
                was.load(Ordering::Relaxed),
                px4.offboard(),
                px4.onboard_state,
            )
        },
    );
    let reference: Vec<Vec3> = (0..=40)
        .map(|i| Vec3::new(0.5 * i as f64, 0.0, 1.0))
        .collect();
    let opts = FlyOptions {
        mission: MissionParams {
            takeoff_altitude_m: 1.0,
            ..MissionParams::default()
        },
        references: Some(Box::new(RecordedReferences::new(vec![(0.0, reference)]))),
        max_duration_s: Some(9.0),
        fault_hang_loop_after_s: Some(6.0),
        write_log: false,
        control: false,
        ..FlyOptions::default()
    };
    let summary = fly::run(&cfg, opts).expect("flight");
    stop.store(true, Ordering::Release);
    let (was_offboard, offboard_at_end, onboard_state) = px4.join().expect("px4");
    assert!(
        was_offboard,
        "the flight reached OFFBOARD: {}",
        summary.report()
    );
    assert!(
        !offboard_at_end,
        "PX4 left OFFBOARD once the setpoints stopped (COM_OF_LOSS_T)"
    );
    assert_eq!(
        onboard_state,
        Some(firmware_io::common::MavState::MAV_STATE_CRITICAL),
        "the link thread's heartbeat reports the stalled loop"
    );
}
