//! The ULog writer, read back by pyulog (the independent parser): topics, counts, values,
//! logging messages, parameters and infos; and the logger thread end to end.

use realtime::failsafe::{FailsafeCause, FailsafeEvent, FailsafeMode};
use realtime::stats::{LatencyStats, Stage};
use realtime::ulog::logger::{write_log_file, FlightLogger, LoggerConfig};
use realtime::ulog::writer::UlogHeader;
use realtime::ulog::*;
use std::path::Path;
use std::process::Command;

#[path = "../../tests/src/oracle.rs"]
mod oracle;
use oracle::python;

/// Run a pyulog script that prints one JSON object; `ULOG` is the path.
pub fn pyulog_json(py: &Path, log: &Path, script: &str) -> serde_json::Value {
    let full =
        format!("import json, sys\nfrom pyulog import ULog\nu = ULog(sys.argv[1])\n{script}\n");
    let out = Command::new(py)
        .arg("-c")
        .arg(&full)
        .arg(log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyulog failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn header() -> UlogHeader {
    UlogHeader {
        start_timestamp_us: 1_000,
        info: vec![
            ("sys_name".into(), "ImagineUAV".into()),
            ("deployment".into(), "test".into()),
        ],
        params_f32: vec![("LOOP_RATE_HZ".into(), 100.0), ("V_MAX_MPS".into(), 2.5)],
    }
}

fn sample_records() -> Vec<Record> {
    let mut v = Vec::new();
    for k in 0..50u64 {
        let t = 10_000 + k * 10_000;
        v.push(Record::VehicleState(VehicleStateRec {
            timestamp_us: t,
            p_enu_m: [k as f32, -(k as f32), 1.5],
            v_enu_mps: [0.5, 0.25, -0.125],
            q_enu_flu_wxyz: [1.0, 0.0, 0.0, 0.0],
        }));
        v.push(Record::Setpoint(SetpointRec {
            timestamp_us: t + 1,
            p_enu_m: [k as f32 + 0.5, 0.0, 1.5],
            v_enu_mps: [1.0, 0.0, 0.0],
            a_enu_mps2: [0.0, 0.0, 0.1],
            yaw_rad: 0.25,
            yaw_rate_radps: -0.5,
            mode: FailsafeMode::Nominal as u8,
            sent: 1,
        }));
        v.push(Record::Timing(TimingRec {
            timestamp_us: t + 2,
            duration_us: 200.0 + k as f32,
            stage: Stage::Replan,
            over_budget: (k == 7) as u8,
        }));
    }
    let cps: Vec<[f32; 3]> = (0..40).map(|i| [i as f32 * 0.4, 1.0, 2.0]).collect();
    v.extend(trajectory_chunks(20_000, 9, 15_000, 0.1, &cps).map(Record::Trajectory));
    let poly: Vec<[f32; 3]> = (0..81)
        .map(|i| [i as f32 * 0.1, i as f32 * -0.2, 1.0])
        .collect();
    v.extend(polyline_chunks(30_000, 3, &poly).map(Record::Polyline));
    v.push(Record::Failsafe(FailsafeRec {
        timestamp_us: 40_000,
        event: FailsafeEvent {
            at_ns: 40_000_000,
            from: FailsafeMode::Nominal,
            to: FailsafeMode::BrakeAndHold,
            cause: FailsafeCause::OdometryStale,
        },
    }));
    v.push(Record::Log(LogRec::new(
        41_000,
        LogLevel::Warning,
        "odometry stale: braking",
    )));
    v
}

#[test]
fn pyulog_reads_every_topic_with_the_right_counts_and_values() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.ulg");
    let counts = write_log_file(&path, &header(), &sample_records()).unwrap();
    assert_eq!(counts.data, [50, 50, 2, 3, 50, 1]);
    let j = pyulog_json(
        &py,
        &path,
        r#"
d = {}
for x in u.data_list:
    d[x.name] = {k: [float(v) for v in x.data[k]] for k in x.data}
print(json.dumps({
  "start": u.start_timestamp,
  "topics": sorted(d.keys()),
  "data": d,
  "info": {k: str(v) for k, v in u.msg_info_dict.items()},
  "params": u.initial_parameters,
  "logs": [[m.log_level_str(), m.timestamp, m.message] for m in u.logged_messages],
  "corrupt": u.file_corruption,
}))
"#,
    );
    assert_eq!(j["start"], 1000);
    assert_eq!(j["corrupt"], false);
    let topics: Vec<&str> = j["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        topics,
        [
            "active_trajectory",
            "failsafe_event",
            "reference_polyline",
            "setpoint",
            "stage_timing",
            "vehicle_state"
        ]
    );
    let d = &j["data"];
    let vs = &d["vehicle_state"];
    assert_eq!(vs["timestamp"].as_array().unwrap().len(), 50);
    assert_eq!(vs["timestamp"][49], 500_000.0);
    assert_eq!(vs["p_enu_m[0]"][49], 49.0);
    assert_eq!(vs["p_enu_m[1]"][49], -49.0);
    assert_eq!(vs["v_enu_mps[2]"][3], -0.125);
    assert_eq!(vs["q_enu_flu_wxyz[0]"][0], 1.0);
    let sp = &d["setpoint"];
    assert_eq!(sp["yaw_rad"][0], 0.25);
    assert_eq!(sp["yaw_rate_radps"][0], -0.5);
    assert_eq!(sp["a_enu_mps2[2]"][0], 0.10000000149011612);
    assert_eq!(sp["sent"][0], 1.0);
    let tm = &d["stage_timing"];
    assert_eq!(tm["duration_us"][7], 207.0);
    assert_eq!(tm["over_budget"][7], 1.0);
    assert_eq!(tm["stage"][0], Stage::Replan as u8 as f64);
    let tr = &d["active_trajectory"];
    assert_eq!(tr["count"], serde_json::json!([32.0, 8.0]));
    assert_eq!(tr["offset"], serde_json::json!([0.0, 32.0]));
    assert_eq!(tr["total_points"][0], 40.0);
    assert_eq!(tr["t_start_us"][0], 15_000.0);
    assert!((tr["x_enu_m[7]"][1].as_f64().unwrap() - 39.0 * 0.4).abs() < 1e-5);
    let pl = &d["reference_polyline"];
    assert_eq!(pl["count"], serde_json::json!([32.0, 32.0, 17.0]));
    assert_eq!(pl["polyline_id"][2], 3.0);
    // Point 80 is chunk 2, index 16.
    assert!((pl["y_enu_m[16]"][2].as_f64().unwrap() + 16.0).abs() < 1e-5);
    assert_eq!(pl["z_enu_m[16]"][2], 1.0);
    let fe = &d["failsafe_event"];
    assert_eq!(fe["to"][0], FailsafeMode::BrakeAndHold as u8 as f64);
    assert_eq!(fe["cause"][0], FailsafeCause::OdometryStale as u8 as f64);
    assert_eq!(j["info"]["sys_name"], "ImagineUAV");
    assert_eq!(j["info"]["time_base"], "CLOCK_MONOTONIC");
    assert_eq!(j["params"]["LOOP_RATE_HZ"], 100.0);
    assert_eq!(j["params"]["V_MAX_MPS"], 2.5);
    assert_eq!(
        j["logs"][0],
        serde_json::json!(["WARNING", 41000, "odometry stale: braking"])
    );
}

#[test]
fn logger_thread_writes_everything_and_the_stats_snapshot_at_exit() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("thread.ulg");
    let (logger, sink) = FlightLogger::start(LoggerConfig {
        path: path.clone(),
        flush_interval_ns: 50_000_000,
        queue_capacity: 4096,
        header: header(),
    })
    .unwrap();
    let producers: Vec<_> = (0..2u64)
        .map(|p| {
            let sink = sink.clone();
            std::thread::spawn(move || {
                for k in 0..1000u64 {
                    while !sink.push(Record::VehicleState(VehicleStateRec {
                        timestamp_us: 1 + k * 2 + p,
                        p_enu_m: [p as f32, k as f32, 0.0],
                        ..VehicleStateRec::default()
                    })) {
                        std::thread::yield_now();
                    }
                }
            })
        })
        .collect();
    for p in producers {
        p.join().unwrap();
    }
    let dropped_before = sink.dropped();
    let mut stats = LatencyStats::new();
    for i in 1..=100 {
        stats.record_ns(Stage::Replan, i * 10_000);
    }
    let report = logger.finish(5_000, &stats.log_lines()).unwrap();
    assert_eq!(report.counts.data[0], 2000);
    assert!(report.flushes >= 1);
    let j = pyulog_json(
        &py,
        &path,
        r#"
vs = [x for x in u.data_list if x.name == "vehicle_state"][0]
print(json.dumps({
  "n": len(vs.data["timestamp"]),
  "p0": sorted(set(float(v) for v in vs.data["p_enu_m[0]"])),
  "logs": [m.message for m in u.logged_messages],
  "dropouts": len(u.dropouts),
}))
"#,
    );
    assert_eq!(j["n"], 2000);
    assert_eq!(j["p0"], serde_json::json!([0.0, 1.0]));
    let logs: Vec<String> = j["logs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert!(
        logs.iter()
            .any(|l| l.starts_with("latency replan n=100 median_us=500")),
        "{logs:?}"
    );
    // Producers retried on a full queue here, so any drop is reported as a dropout.
    assert_eq!(j["dropouts"].as_u64().unwrap() > 0, dropped_before > 0);
}

#[test]
fn full_queue_drops_and_counts_instead_of_blocking() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drops.ulg");
    let (logger, sink) = FlightLogger::start(LoggerConfig {
        path: path.clone(),
        flush_interval_ns: 20_000_000,
        queue_capacity: 8,
        header: header(),
    })
    .unwrap();
    let mut accepted = 0u64;
    for k in 0..20_000u64 {
        if sink.push(Record::Setpoint(SetpointRec {
            timestamp_us: k + 1,
            ..SetpointRec::default()
        })) {
            accepted += 1;
        }
    }
    let dropped = sink.dropped();
    assert_eq!(accepted + dropped, 20_000);
    assert!(dropped > 0, "a queue of 8 cannot absorb a burst of 20,000");
    let report = logger.finish(30_000, &[]).unwrap();
    assert_eq!(report.dropped, dropped);
    assert_eq!(report.counts.data[1], accepted);
    let j = pyulog_json(
        &py,
        &path,
        r#"
sp = [x for x in u.data_list if x.name == "setpoint"][0]
print(json.dumps({"n": len(sp.data["timestamp"]), "dropouts": len(u.dropouts),
  "warn": [m.message for m in u.logged_messages if m.log_level_str() == "WARNING"]}))
"#,
    );
    assert_eq!(j["n"].as_u64().unwrap(), accepted);
    assert!(j["dropouts"].as_u64().unwrap() >= 1);
    let total: u64 = j["warn"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let s = m.as_str().unwrap();
            s.split(": ")
                .nth(1)
                .unwrap()
                .split(' ')
                .next()
                .unwrap()
                .parse::<u64>()
                .unwrap()
        })
        .sum();
    assert_eq!(
        total, dropped,
        "the warnings account for every dropped record"
    );
}

#[test]
fn logger_config_from_the_deployment_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut cfg = realtime::config::Config::load(&root.join("configs/px4_sitl.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    cfg.log.dir = dir.path().join("logs/nested");
    let lc = LoggerConfig::from_config(&cfg, 77).unwrap();
    assert!(cfg.log.dir.is_dir(), "log folder created");
    assert_eq!(lc.path.parent().unwrap(), cfg.log.dir);
    assert!(lc.path.extension().unwrap() == "ulg");
    assert_eq!(
        lc.flush_interval_ns,
        (cfg.log.flush_interval_ms * 1e6) as u64
    );
    assert!(lc.flush_interval_ns <= 100_000_000);
    assert_eq!(lc.header.start_timestamp_us, 77);
    assert!(lc
        .header
        .params_f32
        .iter()
        .any(|(k, v)| k == "LOOP_RATE_HZ" && *v as f64 == cfg.loop_.rate_hz));
    let ev = FailsafeEvent {
        at_ns: 5_000_000,
        from: FailsafeMode::Nominal,
        to: FailsafeMode::Hold,
        cause: FailsafeCause::InferenceDead,
    };
    let (logger, sink) = FlightLogger::start(lc.clone()).unwrap();
    assert!(sink.push(Record::from(ev)));
    logger.finish(6_000, &[]).unwrap();
    if let Some(py) = python() {
        let j = pyulog_json(
            &py,
            &lc.path,
            r#"
fe = [x for x in u.data_list if x.name == "failsafe_event"][0]
print(json.dumps({"t": int(fe.data["timestamp"][0]), "dep": u.msg_info_dict["deployment"],
  "rate": u.initial_parameters["LOOP_RATE_HZ"]}))
"#,
        );
        assert_eq!(j["t"], 5000);
        assert_eq!(j["dep"], cfg.deployment.name.as_str());
        assert_eq!(j["rate"].as_f64().unwrap(), cfg.loop_.rate_hz);
    }
}
