//! Replay of every real PX4 log: runs to the end, is deterministic (same digest twice), and
//! reports a bad log with its byte offset.

mod replay_common;

use std::path::Path;

use hil::replay::{self, PlannerChoice, ReferenceFollower, ReplayError, ReplayOptions};
use realtime::ulog::read::{LocalPositionNed, UlogStreams};

#[test]
fn every_real_log_replays_to_the_end_twice_with_identical_outputs() {
    let logs = replay_common::all_logs();
    assert!(!logs.is_empty());
    let mut reports = Vec::new();
    for p in &logs {
        let a = replay::run(p, ReplayOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        // Ran to the end: the ticks cover the whole state stream.
        let covered_s = (a.ticks.saturating_sub(1)) as f64 / 100.0 + a.gaps.1;
        assert!(
            (a.replay_duration_s - covered_s).abs() <= 0.011,
            "{}: {} s of states, ticks cover {covered_s} s",
            a.log,
            a.replay_duration_s
        );
        assert_eq!(a.outcomes.values().sum::<u64>(), a.replans, "{}", a.log);
        assert_eq!(a.replans, a.ticks.div_ceil(10));
        assert!(a.states > 0);
        let b = replay::run(p, ReplayOptions::default()).unwrap();
        assert_eq!(a.digest, b.digest, "{}", a.log);
        assert!(a.outputs == b.outputs, "{}: outputs differ", a.log);
        assert_eq!(a.outcomes, b.outcomes);
        reports.push(a);
    }
    print!("{}", replay::format_table(&reports));
    // The flying logs produce setpoints from the planner.
    for r in &reports {
        if r.log.contains("gps_interference")
            || r.log.contains("sitl_sih")
            || r.log.contains("esc_status")
        {
            assert!(r.setpoints > 0, "{}", r.log);
            assert!(r.replan_latency_us.n > 0, "{}", r.log);
        }
    }
}

#[test]
fn follower_ablation_replays_and_differs_from_the_planner() {
    let Some(p) = replay_common::log("flight-review-rs_gps_interference.ulg") else {
        return;
    };
    let f = replay::run(
        &p,
        ReplayOptions {
            planner: PlannerChoice::Follower { speed_mps: 1.0 },
            ..ReplayOptions::default()
        },
    )
    .unwrap();
    let k = replay::run(&p, ReplayOptions::default()).unwrap();
    assert_eq!(f.planner, "follower");
    assert_eq!(f.ticks, k.ticks);
    assert!(f.setpoints > 0);
    assert_ne!(f.digest, k.digest);
}

#[test]
fn a_truncated_log_is_an_error_naming_its_byte_offset() {
    let p = replay_common::fixture_logs().into_iter().next().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.ulg");
    std::fs::write(&cut, &bytes[..bytes.len() / 2 + 1]).unwrap();
    let e = replay::run(&cut, ReplayOptions::default()).unwrap_err();
    let ReplayError::Log { source, .. } = &e else {
        panic!("{e}")
    };
    let off = source.offset().unwrap();
    assert!(e.to_string().contains(&format!("byte offset {off}")), "{e}");
    assert!(e.to_string().contains("cut.ulg"), "{e}");
    let missing = dir.path().join("missing.ulg");
    let e = replay::run(&missing, ReplayOptions::default()).unwrap_err();
    assert!(e.to_string().contains("missing.ulg"), "{e}");
}

#[test]
fn bad_options_are_rejected_by_name() {
    let p = replay_common::fixture_logs().into_iter().next().unwrap();
    let e = replay::run(
        &p,
        ReplayOptions {
            replan_every_ticks: 0,
            ..ReplayOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("replan_every_ticks"), "{e}");
}

#[test]
fn a_huge_timestamp_gap_is_jumped_not_ticked_through() {
    // Two seconds of states at 10 Hz, then one state 10^6 s later (a corrupt timestamp).
    let sample = |t_us: u64, x: f64| LocalPositionNed {
        t_us,
        p_ned_m: [x, 0.0, -2.0],
        v_ned_mps: Some([1.0, 0.0, 0.0]),
        a_ned_mps2: None,
        heading_ned_rad: Some(0.0),
        xy_valid: Some(true),
        z_valid: Some(true),
        v_xy_valid: Some(true),
    };
    let mut lp: Vec<LocalPositionNed> = (0..20)
        .map(|i| sample(1_000_000 + i * 100_000, 0.1 * i as f64))
        .collect();
    lp.push(sample(1_000_000_000_000, 2.0));
    let log = UlogStreams {
        local_position: lp,
        ..UlogStreams::default()
    };
    let opts = ReplayOptions {
        planner: PlannerChoice::Follower { speed_mps: 1.0 },
        ..ReplayOptions::default()
    };
    let mut f = ReferenceFollower::new(1.0);
    let r = replay::run_streams(&log, &mut f, &opts, Path::new("synthetic.ulg"));
    assert_eq!(r.gaps.0, 1);
    assert!(r.ticks < 300, "{} ticks", r.ticks);
    assert!((r.replay_duration_s - ((r.ticks - 1) as f64 / 100.0 + r.gaps.1)).abs() < 0.011);
    let text = String::from_utf8(r.outputs).unwrap();
    assert_eq!(
        text.lines()
            .filter(|l| !l.starts_with('#') && l.contains(",G,"))
            .count(),
        1
    );
}
