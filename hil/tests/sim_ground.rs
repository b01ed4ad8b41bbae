//! Issue 12, item 2: an imagined path into the ground. The real stack flies
//! `scenarios/faults/below_ground.toml` (points [0,0,2], [3,0,-5], [6,0,-10]) and
//! `scenarios/faults/dip_to_ground.toml` against the simulated PX4:
//! - with the shipped `configs/sim.toml` (geofence floor `failsafe.fence_min_altitude_m` = 0.5 m)
//!   the vehicle stays above the floor while it flies the mission and touches the ground only to
//!   take off and land;
//! - with the floor off, the planner's map ground still keeps it off the ground;
//! - with the floor and the planner off, the vehicle flies into the ground and the sim counts the
//!   ground contact as a collision.

use hil::metrics::{ground_contact_count, ground_is_collision};
use hil::scenario::{builtin_suite_dir, Scenario};
use hil::sim::{run_scenario, FlightTrace, ScenarioResult, SimOptions};
use realtime::mission::Phase;
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    Scenario::load(&builtin_suite_dir().join("faults").join(name)).expect("scenario")
}

/// `configs/sim.toml` with the geofence floor 100 m under the start (no floor in effect), with or
/// without the planner.
fn without_the_floor(dir: &tempfile::TempDir, no_planner: bool) -> SimOptions {
    SimOptions {
        config_path: sim_config_with_floor(dir, -100.0),
        no_planner,
        ..SimOptions::default()
    }
}

/// `configs/sim.toml` with the geofence floor moved to `floor_m`, written into `dir`.
fn sim_config_with_floor(dir: &tempfile::TempDir, floor_m: f64) -> PathBuf {
    let base = realtime::config::configs_dir().join("sim.toml");
    let text = std::fs::read_to_string(&base).expect("configs/sim.toml");
    let key = "fence_min_altitude_m = 0.5";
    assert!(text.contains(key), "configs/sim.toml sets {key}");
    let path = dir.path().join("sim_floor.toml");
    std::fs::write(
        &path,
        text.replace(key, &format!("fence_min_altitude_m = {floor_m:?}")),
    )
    .expect("write config");
    path
}

fn fly(s: &Scenario, opts: &SimOptions) -> (ScenarioResult, FlightTrace) {
    let (r, trace) = run_scenario(s, opts).expect("the flight runs");
    assert_eq!(trace.on_ground.len(), trace.t_s.len());
    assert_eq!(trace.phase.len(), trace.t_s.len());
    (r, trace)
}

/// Lowest true height above the start while the stack flew the mission (Follow, HoverAtEnd).
fn lowest_in_mission_m(s: &Scenario, trace: &FlightTrace) -> f64 {
    trace
        .p_enu_m
        .iter()
        .zip(&trace.phase)
        .filter(|(_, &ph)| ground_is_collision(ph))
        .map(|(p, _)| p.z - s.start_enu_m().z)
        .fold(f64::INFINITY, f64::min)
}

/// [`lowest_in_mission_m`], printed.
fn lowest(s: &Scenario, trace: &FlightTrace) -> f64 {
    let low = lowest_in_mission_m(s, trace);
    eprintln!("{}: lowest in the mission {low:.3} m", s.name);
    low
}

#[test]
fn the_issue_path_is_refused_by_the_floor_and_the_vehicle_never_touches_the_ground() {
    let s = scenario("below_ground.toml");
    let (r, trace) = fly(&s, &SimOptions::default());
    eprintln!("{r:?}");
    assert_eq!(r.ground_contacts, 0, "{r:?}");
    assert_eq!(r.collisions, 0, "{r:?}");
    // the goal is 10 m underground: the run says it was not reached instead of exit 0
    assert!(!r.success, "{r:?}");
    assert!(r.failure.contains("goal missed"), "{}", r.failure);
    assert!(
        trace.follow_start_s.is_some(),
        "took off and reached Follow"
    );
    let low = lowest(&s, &trace);
    assert!(low >= 0.5, "went below the fence floor: {low:.2} m");
}

#[test]
fn a_descent_into_the_ground_is_cut_at_the_floor_then_lands() {
    let s = scenario("dip_to_ground.toml");
    let (r, trace) = fly(&s, &SimOptions::default());
    eprintln!("{r:?}");
    assert!(r.success, "{}: {}", r.name, r.failure);
    assert_eq!((r.collisions, r.ground_contacts), (0, 0), "{r:?}");
    assert_eq!(
        r.final_phase, "landed",
        "the landing is not cut by the floor"
    );
    let low = lowest(&s, &trace);
    assert!(low >= 0.5, "went below the fence floor: {low:.2} m");
    // the vehicle did come back down: it landed on the ground after the mission
    let landed_on_ground = trace
        .on_ground
        .iter()
        .zip(&trace.phase)
        .any(|(&g, &ph)| g && matches!(ph, Phase::Landing | Phase::Landed));
    assert!(landed_on_ground, "landed");
}

#[test]
fn without_the_floor_the_planners_map_ground_still_holds_the_vehicle_up() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scenario("below_ground.toml");
    let (r, trace) = fly(&s, &without_the_floor(&dir, false));
    eprintln!("{r:?}");
    assert_eq!(r.ground_contacts, 0, "{r:?}");
    // the planner keeps 0.3 m from the ground (realtime::mapping::GROUND_CREDIT_M with
    // d_min 0.7 m); PX4's lag in this steep descent took the vehicle 0.14 m above it (the
    // fence floor, on in every shipped config, is the first line)
    let low = lowest(&s, &trace);
    assert!(low > 0.05, "the planner let the vehicle down to {low:.2} m");
}

#[test]
fn without_the_floor_and_the_planner_the_ground_contact_is_a_collision() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = scenario("below_ground.toml");
    let (r, trace) = fly(&s, &without_the_floor(&dir, true));
    eprintln!("{r:?}");
    assert!(r.ground_contacts >= 1, "{r:?}");
    assert!(r.collisions >= r.ground_contacts, "{r:?}");
    assert!(!r.success);
    assert!(r.failure.contains("with the ground"), "{}", r.failure);
    let counted = ground_contact_count(
        trace
            .on_ground
            .iter()
            .zip(&trace.phase)
            .map(|(&g, &ph)| (g, ground_is_collision(ph))),
    );
    assert_eq!(counted, r.ground_contacts);
}

#[test]
fn ground_contacts_count_only_while_the_mission_flies() {
    use Phase::*;
    // on the ground through take-off, airborne, one touch in Follow (3 samples), airborne,
    // a touch in HoverAtEnd, then the landing and after it: two contacts
    let seq = [
        (true, WaitingOffboard),
        (true, Takeoff),
        (false, Takeoff),
        (false, Follow),
        (true, Follow),
        (true, Follow),
        (true, Follow),
        (false, Follow),
        (true, HoverAtEnd),
        (false, HoverAtEnd),
        (false, Landing),
        (true, Landing),
        (true, Landed),
        (true, Stopped),
    ];
    let n = ground_contact_count(seq.iter().map(|&(g, ph)| (g, ground_is_collision(ph))));
    assert_eq!(n, 2);
    // a contact that runs from Follow into Landing counts once
    let seq = [(true, Follow), (true, Landing), (true, Landed)];
    assert_eq!(
        ground_contact_count(seq.iter().map(|&(g, ph)| (g, ground_is_collision(ph)))),
        1
    );
    assert_eq!(ground_contact_count(std::iter::empty()), 0);
}
