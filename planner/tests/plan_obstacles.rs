//! A reference through obstacles comes out collision-free with clearance >= d_min, within the
//! dynamic limits.

mod common;

#[cfg(feature = "bench")]
use common::forest;
use common::Wall;
use planner::{NoDeadline, PlanOutcome, Planner, PlannerParams, StartState, Vec3};

#[cfg(feature = "bench")]
#[test]
fn forest_single_replan_analytic() {
    let f = forest();
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let out = planner.replan(
        &StartState::at_rest(f.start),
        &f.reference,
        &f.field,
        &mut NoDeadline,
    );
    eprintln!("{out:?}");
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.min_clearance_m >= 0.5, "{s:?}");
    assert!(s.max_speed_mps <= 2.0 && s.max_accel_mps2 <= 3.0);
}

#[test]
fn wall_across_the_reference() {
    let wall = Wall {
        x0: 3.0,
        half_thickness: 0.1,
        y_min: -1.5,
        y_max: 1.0,
    };
    let reference: Vec<Vec3> = (0..=12)
        .map(|i| Vec3::new(i as f64 * 0.5, 0.0, 1.5))
        .collect();
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let out = planner.replan(
        &StartState::at_rest(reference[0]),
        &reference,
        &wall,
        &mut NoDeadline,
    );
    eprintln!("{out:?}");
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.min_clearance_m >= 0.5, "{s:?}");
}
