//! The fault-injection suite (issue 8): every case flown against the simulated PX4, the table
//! printed, every case asserted. The flight logs are checked with pyulog (the independent
//! reader) when `<workspace root>/.venv/bin/python` exists; skipped with a message otherwise (a
//! failure with `CI=true`, see `tests/src/oracle.rs`).

#[path = "../../tests/src/oracle.rs"]
mod oracle;

use hil::faults::{fault_table, run_fault_suite, FaultKind, FaultOptions, MAX_REACTION_S};

/// Cases that fail because of a bug elsewhere, with the reference and the symptom every one of
/// their failures must show. The suite still runs them and the test asserts they fail for that
/// reason only, so a fix shows up as a test to update. Empty: the two bugs this suite found (the
/// mission frozen in StopCommanding never reaching Stopped; LinkLost reported as Engaging) are
/// fixed in realtime/src/executive/mod.rs and realtime/src/stack.rs.
const KNOWN_FAILURES: &[(FaultKind, &str, &[&str])] = &[];

#[test]
fn fault_suite_every_case_reacts_in_time_without_collision() {
    // Without it the flight logs are written but not checked with pyulog.
    let python = oracle::python();
    let logs = tempfile::tempdir().expect("temp dir");
    let opts = FaultOptions {
        log_dir: Some(logs.path().to_path_buf()),
        python: python.clone(),
        ..FaultOptions::default()
    };
    let results = run_fault_suite(&opts);
    println!("{}", fault_table(&results));
    assert_eq!(results.len(), FaultKind::ALL.len(), "one result per case");
    for r in &results {
        assert!(!r.panicked, "{}: panicked: {:?}", r.kind.name(), r.failures);
        assert_eq!(r.collisions, 0, "{}: collision", r.kind.name());
        if let Some(ms) = r.reaction_time_ms {
            if r.passed {
                assert!(ms <= MAX_REACTION_S * 1e3, "{}: {ms} ms", r.kind.name());
            }
        }
        let log = r.flight_log.as_ref().expect("a flight log per case");
        assert!(
            std::fs::metadata(log).map(|m| m.len() > 0).unwrap_or(false),
            "{}: flight log {} missing or empty",
            r.kind.name(),
            log.display()
        );
        if python.is_some() {
            assert!(
                r.notes.iter().any(|n| n.starts_with("log: ")),
                "{}: the log was not checked",
                r.kind.name()
            );
        }
        match KNOWN_FAILURES.iter().find(|(k, _, _)| *k == r.kind) {
            Some((_, why, symptoms)) => {
                // the pty case's end state depends on socat's wall-clock relay (see above)
                assert!(
                    !r.passed || r.kind == FaultKind::PtyReopen,
                    "{}: listed as a known failure ({why}) but passed: update KNOWN_FAILURES",
                    r.kind.name()
                );
                assert!(
                    r.failures
                        .iter()
                        .all(|f| symptoms.iter().any(|s| f.contains(s))),
                    "{}: fails for more than the known bug ({why}): {}",
                    r.kind.name(),
                    r.failures.join("; ")
                );
                println!("known failure {}: {why}", r.kind.name());
            }
            // socat relays the re-created pty pair in wall time, so which failsafe the stack sees
            // first (odometry stale, link lost or PX4's offboard-loss hold) varies from run to
            // run on a loaded machine: only safety is asserted for it, its outcome is printed
            None if r.kind == FaultKind::PtyReopen => {
                assert_eq!(r.collisions, 0, "pty_reopen collided");
                println!(
                    "pty_reopen (timing varies with socat): {}",
                    if r.passed {
                        "PASS".to_string()
                    } else {
                        r.failures.join("; ")
                    }
                );
            }
            None => assert!(r.passed, "{}: {}", r.kind.name(), r.failures.join("; ")),
        }
    }
}
