//! The in-flight imagination of `imagineuav sim`: the simulated camera renders o_t, the ONNX
//! pipeline (the generated test models) imagines a polyline on the inference worker, the worker
//! publishes it into the stack's mailbox, the planner flies it — re-imagined every second of
//! simulated time. The flight log, read by pyulog, shows each imagined reference taken in and
//! the trajectories planned along them.

use hil::scenario::Scenario;
use hil::sim::{run_scenario, SimOptions};
use imagineuav_tests::{oracle, workspace_root};
use std::process::Command;

#[test]
fn simulated_camera_and_onnx_models_feed_the_planner_in_flight() {
    let Some(py) = oracle::python() else { return };
    let scn = Scenario::load(&workspace_root().join("scenarios/inference/test_models_camera.toml"))
        .expect("scenario");
    let dir = tempfile::tempdir().expect("tempdir");
    let log = dir.path().join("flight.ulg");
    let opts = SimOptions {
        flight_log: Some(log.clone()),
        extra_time_s: 10.0,
        ..SimOptions::default()
    };
    let (r, trace) = run_scenario(&scn, &opts).expect("the flight runs");
    assert_eq!(r.collisions, 0, "{r:?}");
    assert!(r.follow_time_s > 5.0, "flew imagined references: {r:?}");
    assert!(r.replans > 10, "{r:?}");
    assert!(
        !trace.reference_enu_m.is_empty(),
        "an imagined polyline was in force"
    );
    let out = Command::new(&py)
        .arg("-c")
        .arg(
            "import sys, pyulog\nu = pyulog.ULog(sys.argv[1])\nd = {x.name: x.data for x in u.data_list}\n\
             print(len(set(int(i) for i in d['reference_polyline']['polyline_id'])), \
             len(set(int(i) for i in d['active_trajectory']['trajectory_id'])))",
        )
        .arg(&log)
        .output()
        .expect("python");
    assert!(
        out.status.success(),
        "pyulog: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let n: Vec<usize> = text
        .split_whitespace()
        .map(|v| v.parse().expect("count"))
        .collect();
    // one request per simulated second while airborne (~20 s): many references, each planned on
    assert!(n[0] >= 5, "imagined references in the log: {text}");
    assert!(n[1] >= n[0], "trajectories planned: {text}");
}
