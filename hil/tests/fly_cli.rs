//! `imagineuav fly` as a user runs it: the real binary as a process against the simulated PX4
//! over UDP on 127.0.0.1 (`hil::faults::fly_process`), one test per finding of the real PX4
//! SITL flights (`shared/data/px4_sitl_fly`, issue 13): silent and endless without PX4, no
//! recovery from a late PX4, Ctrl-C handing the vehicle to PX4's RTL, PX4 killed exiting 0, the
//! second flight in PX4's absolute frame, the exit before disarm, `instruct` answered ok and
//! dropped. The same cases run in `imagineuav faults`.

use hil::faults::fly_process::{run_fly_case, FlyCase};
use std::path::Path;

fn case(c: FlyCase) {
    let r = run_fly_case(Path::new(env!("CARGO_BIN_EXE_imagineuav")), c);
    let checks: Vec<String> = r
        .checks
        .iter()
        .map(|(w, ok)| format!("  [{}] {w}", if *ok { "ok" } else { "FAILED" }))
        .collect();
    println!("{}: {}\n{}", c.name(), r.figure, checks.join("\n"));
    assert!(
        r.passed,
        "{}:\n{}\n--- exit {:?}\n--- stderr\n{}\n--- stdout\n{}",
        c.name(),
        checks.join("\n"),
        r.exit_code,
        r.stderr,
        r.stdout
    );
}

#[test]
fn nominal_exits_0_after_disarm_and_status_names_phase_and_mode() {
    case(FlyCase::Nominal);
}

#[test]
fn no_autopilot_exits_3_after_wait_autopilot_s() {
    case(FlyCase::NoAutopilot);
}

#[test]
fn late_autopilot_the_mission_flies() {
    case(FlyCase::LateAutopilot);
}

#[test]
fn autopilot_killed_exits_4_within_a_second_of_the_link_loss_timeout() {
    case(FlyCase::AutopilotKilled);
}

#[test]
fn autopilot_restart_in_flight_is_never_armed_again() {
    case(FlyCase::AutopilotRestart);
}

#[test]
fn sigint_in_the_air_lands_where_it_is_and_never_climbs() {
    case(FlyCase::SigintInAir);
}

#[test]
fn sigterm_in_the_air_lands_where_it_is_and_never_climbs() {
    case(FlyCase::SigtermInAir);
}

#[test]
fn a_second_signal_exits_at_once() {
    case(FlyCase::SecondSignal);
}

#[test]
fn instruct_without_a_worker_is_refused_and_the_flight_goes_on() {
    case(FlyCase::InstructWithoutWorker);
}

#[test]
fn a_second_flight_starts_where_the_vehicle_stands() {
    case(FlyCase::SecondFlightAnchored);
}

#[test]
fn nothing_to_fly_is_a_usage_error() {
    // configs/sim.toml has `[inference] enabled = false`: with no --scenario there is nothing to
    // follow, so fly refuses at once (exit 2) instead of taking off to hover.
    let dir = tempfile::tempdir().expect("temporary folder");
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .args(["fly", "--config"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sim.toml"))
        .stdout(std::fs::File::create(dir.path().join("out")).expect("stdout file"))
        .stderr(std::fs::File::create(dir.path().join("err")).expect("stderr file"))
        .spawn()
        .expect("run imagineuav");
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = c.try_wait().expect("wait") {
            break s;
        }
        if t0.elapsed() > std::time::Duration::from_secs(30) {
            let _ = c.kill();
            let _ = c.wait();
            panic!("fly without anything to fly still ran after 30 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let err = std::fs::read_to_string(dir.path().join("err")).unwrap_or_default();
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("nothing to fly"), "{err}");
    assert!(
        err.contains("--scenario"),
        "the error says what to do: {err}"
    );
}
