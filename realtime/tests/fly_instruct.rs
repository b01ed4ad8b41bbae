//! `imagineuav instruct` end to end on `fly::run`: the control socket's instruction goes to the
//! imagination thread, which submits (camera frame, instruction, pose) to the ONNX inference
//! worker running the generated test models; the worker's polyline reaches the planner loop
//! through the mailbox, is flown, and is written to the flight log.

#[path = "../../tests/src/oracle.rs"]
mod oracle;
mod stack_support;

use inference::frames::{encode_ppm, Frame256};
use realtime::control::{client_request, Request};
use realtime::fly::{self, FlyOptions};
use realtime::mission::MissionParams;
use realtime::stats::Stage;
use stack_support::{spawn_fake_px4, threaded_config};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A frame the generated test models imagine a confident, gentle motion from: their decoded
/// confidence follows the green channel (bright: ~0.9, above the extractor's 0.3 floor) and
/// their motion the red one (mid-grey: small steps).
fn camera_frame(k: usize) -> Frame256 {
    let mut f = Frame256::black();
    for px in f.rgb.chunks_exact_mut(3) {
        px[0] = 128 + k as u8;
        px[1] = 255;
        px[2] = 128;
    }
    f
}

#[test]
fn an_instruction_over_the_socket_becomes_a_flown_imagined_reference() {
    // The venv holds ONNX Runtime's wheel (the library `ort` loads).
    if oracle::python().is_none() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("frames dir");
    for k in 0..3 {
        std::fs::write(
            frames.join(format!("{k:04}.ppm")),
            encode_ppm(&camera_frame(k)),
        )
        .expect("frame");
    }
    let (mut cfg, port) = threaded_config(dir.path());
    cfg.inference.enabled = true;
    cfg.inference.model_dir = Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/test"));
    cfg.inference.contract = Some("test_small".into());
    cfg.inference.frame_dir = Some(frames);
    cfg.inference.reimagine_period_s = Some(0.5);
    let stop = Arc::new(AtomicBool::new(false));
    let px4 = spawn_fake_px4(port, stop.clone(), |_| {}, |_| ());
    let sock = cfg.control.socket_path.clone();
    let client = std::thread::spawn(move || {
        // wait for the socket, then instruct once airborne and watch the status
        let t0 = Instant::now();
        while !sock.exists() && t0.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_secs(3));
        let r = client_request(
            &sock,
            &Request::Instruct {
                text: "fly through the corridor and rise above the shelf".into(),
            },
        )
        .expect("instruct");
        assert!(r.ok, "{r:?}");
        assert_eq!(r.instruction_id, Some(1));
        let t1 = Instant::now();
        loop {
            let st = client_request(&sock, &Request::Status).expect("status");
            let s = st.status.expect("status body");
            if s["instruction_id"] == 1 && s["polylines_received"].as_u64().unwrap_or(0) >= 2 {
                return s;
            }
            assert!(
                t1.elapsed() < Duration::from_secs(10),
                "no imagined polyline reached the loop: {s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    let opts = FlyOptions {
        mission: MissionParams {
            takeoff_altitude_m: 1.0,
            ..MissionParams::default()
        },
        max_duration_s: Some(9.0),
        ..FlyOptions::default()
    };
    let summary = fly::run(&cfg, opts).expect("flight");
    stop.store(true, Ordering::Release);
    px4.join().expect("px4");
    let status = client.join().expect("control client");
    println!("status: {status}");
    let c = summary.status.counters;
    // re-imagined every 0.5 s from the newest frame: several references taken in and planned on
    assert!(c.references >= 2, "{}", summary.report());
    assert!(c.replans_accepted > 0, "{}", summary.report());
    let used = summary.latency.summary(Stage::PolylineArrivalToUse);
    assert!(used.n >= 1, "an imagined polyline was planned on: {used:?}");
    // the loop's timing is that of a normal flight while the worker runs the models
    let lateness = summary.latency.summary(Stage::TickLateness);
    assert!(lateness.n > 500, "{lateness:?}");
}
