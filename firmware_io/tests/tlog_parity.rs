//! Parity on real captures: per-type message counts equal pymavlink's (run live as the oracle),
//! and the state decoded from the PX4 SITL capture matches the recorded CSV.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use firmware_io::codec::FrameParser;
use firmware_io::common::MavMessage;
use firmware_io::telemetry::apply_message;
use firmware_io::tlog::{count_tlog, read_tlog, TlogItem, TlogReader};
use firmware_io::VehicleState;

fn oracle(py: &Path, tlog: &Path) -> (u64, u64, BTreeMap<u32, u64>) {
    let out = std::process::Command::new(py)
        .arg(common::peer_script("tlog_counts.py"))
        .arg(tlog)
        .arg("common")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let counts = v["counts"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, n)| (k.parse::<u32>().unwrap(), n.as_u64().unwrap()))
        .collect();
    (
        v["total"].as_u64().unwrap(),
        v["bad"].as_u64().unwrap(),
        counts,
    )
}

#[test]
fn ardusub_tlog_counts_match_pymavlink() {
    let path = common::root()
        .join("fixtures")
        .join("ardusub_log_tools_small.tlog");
    let data = read_tlog(&path).unwrap();
    let ours = count_tlog(&data);
    // The figures pymavlink 2.4.50 reports for this file (data/README.md).
    assert_eq!(ours.total, 35_916);
    assert_eq!(ours.bad, 4);
    assert_eq!(ours.per_id.len() + 1, 47, "46 message types + BAD_DATA");
    if let Some(py) = common::python() {
        let (total, bad, counts) = oracle(&py, &path);
        assert_eq!((ours.total, ours.bad), (total, bad));
        assert_eq!(ours.per_id, counts);
    }
}

#[test]
fn px4_sitl_tlog_counts_match_pymavlink() {
    let Some(path) = common::shared_data("tlog/px4_sitl_sih_offboard.tlog") else {
        return;
    };
    let data = read_tlog(&path).unwrap();
    let ours = count_tlog(&data);
    assert_eq!(ours.total, 42_795);
    assert_eq!(ours.bad, 0);
    assert_eq!(ours.per_id.len(), 36);
    assert_eq!(ours.per_id[&32], 3_122, "LOCAL_POSITION_NED");
    assert_eq!(ours.per_id[&331], 3_122, "ODOMETRY");
    if let Some(py) = common::python() {
        let (total, bad, counts) = oracle(&py, &path);
        assert_eq!((ours.total, ours.bad), (total, bad));
        assert_eq!(ours.per_id, counts);
    }
}

#[test]
fn px4_sitl_state_matches_local_position_csv() {
    let Some(path) = common::shared_data("tlog/px4_sitl_sih_offboard.tlog") else {
        return;
    };
    let Some(csv) = common::shared_data("px4_response/local_position.csv") else {
        return;
    };
    let data = read_tlog(&path).unwrap();
    let text = std::fs::read_to_string(csv).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ct, cx, cy, cz, cvx, cvy, cvz) = (
        col("time_boot_ms"),
        col("x"),
        col("y"),
        col("z"),
        col("vx"),
        col("vy"),
        col("vz"),
    );
    let mut state = VehicleState::default();
    let mut n = 0usize;
    let mut odo_vel_err_max = 0.0f64;
    let mut n_odo = 0usize;
    for item in TlogReader::new(&data) {
        let TlogItem::Frame {
            t_unix_us,
            frame,
            verified: true,
        } = item
        else {
            continue;
        };
        if (frame.system_id(), frame.component_id()) != (1, 1) {
            continue;
        }
        let Ok(msg) = frame.decode() else { continue };
        apply_message(&mut state, &msg, t_unix_us * 1000, 255);
        match msg {
            MavMessage::LOCAL_POSITION_NED(_) => {
                let row: Vec<f64> = rows
                    .next()
                    .expect("more LOCAL_POSITION_NED than CSV rows")
                    .split(',')
                    .map(|s| s.parse().unwrap())
                    .collect();
                let lp = state.local_position;
                assert_eq!(lp.time_boot_ms as f64, row[ct]);
                // ENU = (y_ned, x_ned, -z_ned); values went through f32 on the wire.
                let tol = 1e-6;
                assert!(
                    (lp.p_enu_m.x - row[cy]).abs() < tol
                        && (lp.p_enu_m.y - row[cx]).abs() < tol
                        && (lp.p_enu_m.z + row[cz]).abs() < tol,
                    "row {n}"
                );
                assert!(
                    (lp.v_enu_mps.x - row[cvy]).abs() < tol
                        && (lp.v_enu_mps.y - row[cvx]).abs() < tol
                        && (lp.v_enu_mps.z + row[cvz]).abs() < tol,
                    "row {n}"
                );
                n += 1;
            }
            // ODOMETRY body-frame velocity rotated to ENU agrees with LOCAL_POSITION_NED's.
            MavMessage::ODOMETRY(_)
                if state.local_position.rx_ns.is_some()
                    && state
                        .odometry
                        .time_boot_ms
                        .abs_diff(state.local_position.time_boot_ms)
                        <= 5 =>
            {
                odo_vel_err_max = odo_vel_err_max
                    .max((state.odometry.v_enu_mps - state.local_position.v_enu_mps).norm());
                n_odo += 1;
            }
            _ => {}
        }
    }
    assert_eq!(n, 3_122);
    assert!(rows.next().is_none(), "CSV has more rows than the tlog");
    assert!(
        n_odo > 1_000,
        "only {n_odo} ODOMETRY samples near a LOCAL_POSITION_NED"
    );
    assert!(
        odo_vel_err_max < 0.3,
        "odometry velocity vs local position: {odo_vel_err_max} m/s"
    );
    // The flight ended landed and disarmed, last heartbeat decoded.
    assert!(!state.armed());
    assert_eq!(state.heartbeat.count, 104);
    assert!(state.battery.voltage_v.is_some());
}

#[test]
fn streaming_parser_agrees_with_tlog_reader_on_px4_capture() {
    let Some(path) = common::shared_data("tlog/px4_sitl_sih_offboard.tlog") else {
        return;
    };
    let data = read_tlog(&path).unwrap();
    // Strip the timestamps: the frames concatenated are the UDP payload PX4 sent.
    let mut stream = Vec::new();
    for item in TlogReader::new(&data) {
        if let TlogItem::Frame { frame, .. } = item {
            stream.extend_from_slice(frame.bytes());
        }
    }
    let mut parser = FrameParser::new();
    let mut state = VehicleState::default();
    let s = firmware_io::telemetry::decode_stream(&stream, &mut parser, &mut state, (1, 1));
    assert_eq!(s.frames, 42_795);
    assert_eq!(s.skipped, 0);
    assert!(s.applied > 10_000);
}

#[test]
fn px4_sitl_attitude_matches_attitude_csv() {
    let Some(path) = common::shared_data("tlog/px4_sitl_sih_offboard.tlog") else {
        return;
    };
    let Some(csv) = common::shared_data("px4_response/attitude.csv") else {
        return;
    };
    let data = read_tlog(&path).unwrap();
    let text = std::fs::read_to_string(csv).unwrap();
    let mut rows = text.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ct, cr, cp, cy) = (
        col("time_boot_ms"),
        col("roll_deg"),
        col("pitch_deg"),
        col("yaw_deg"),
    );
    let (cwx, cwy, cwz) = (col("rollspeed"), col("pitchspeed"), col("yawspeed"));
    let mut state = VehicleState::default();
    let mut n = 0usize;
    for item in TlogReader::new(&data) {
        let TlogItem::Frame {
            frame,
            verified: true,
            ..
        } = item
        else {
            continue;
        };
        let Ok(msg @ MavMessage::ATTITUDE_QUATERNION(_)) = frame.decode() else {
            continue;
        };
        apply_message(&mut state, &msg, 0, 255);
        let row: Vec<f64> = rows
            .next()
            .unwrap()
            .split(',')
            .map(|s| s.parse().unwrap())
            .collect();
        let a = state.attitude;
        assert_eq!(f64::from(a.time_boot_ms), row[ct]);
        let (roll, pitch, yaw) = a.q_enu_flu.euler_angles();
        // FLU/ENU vs FRD/NED: roll keeps its sign, pitch flips, yaw_enu = 90 deg - yaw_ned.
        let d = |x: f64, y: f64| {
            firmware_io::frames::wrap_pi((x - y).to_radians())
                .abs()
                .to_degrees()
        };
        assert!(d(roll.to_degrees(), row[cr]) < 2e-3, "row {n} roll");
        assert!(d(-pitch.to_degrees(), row[cp]) < 2e-3, "row {n} pitch");
        assert!(d(yaw.to_degrees(), 90.0 - row[cy]) < 2e-3, "row {n} yaw");
        let w = a.w_flu_radps;
        assert!(
            (w.x - row[cwx]).abs() < 1e-6
                && (w.y + row[cwy]).abs() < 1e-6
                && (w.z + row[cwz]).abs() < 1e-6,
            "row {n} rates"
        );
        n += 1;
    }
    assert_eq!(n, 5_203);
    assert!(rows.next().is_none());
}
