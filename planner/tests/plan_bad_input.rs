//! Every bad input returns `BadInput` naming the reason, never a panic, and keeps the previous
//! trajectory.

mod common;

use common::AnalyticForest;
use planner::{
    BadInputReason, CountdownDeadline, DistanceField, NoDeadline, PlanOutcome, Planner,
    PlannerParams, StartState, Vec3,
};

/// Free space bounded to a box: `contains` says where the map is.
struct Boxed;
impl DistanceField for Boxed {
    fn distance(&self, _: &Vec3) -> f64 {
        10.0
    }
    fn distance_and_gradient(&self, _: &Vec3) -> (f64, Vec3) {
        (10.0, Vec3::z())
    }
    fn contains(&self, p: &Vec3) -> bool {
        p.iter().all(|c| c.abs() <= 10.0)
    }
}

fn line() -> Vec<Vec3> {
    (0..10).map(|i| Vec3::new(i as f64, 0.0, 1.5)).collect()
}

fn expect_bad(
    planner: &mut Planner,
    start: &StartState,
    reference: &[Vec3],
    field: &dyn DistanceField,
    want: BadInputReason,
) {
    let before = planner.trajectory().clone();
    let out = planner.replan(start, reference, field, &mut NoDeadline);
    assert_eq!(out, PlanOutcome::BadInput(want));
    assert!(out.stats().is_none());
    assert_eq!(
        planner.trajectory(),
        &before,
        "a bad input must keep the last trajectory"
    );
    // The reason formats without panicking and says what it is about.
    assert!(!want.to_string().is_empty());
}

#[test]
fn every_bad_input_is_rejected() {
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let field = AnalyticForest::default();
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 1.5));
    // A good plan first, so "keeps the last trajectory" is meaningful.
    assert!(planner
        .replan(&start, &line(), &field, &mut NoDeadline)
        .is_ok());

    expect_bad(
        &mut planner,
        &start,
        &[],
        &field,
        BadInputReason::EmptyReference,
    );
    expect_bad(
        &mut planner,
        &start,
        &[Vec3::new(1.0, 0.0, 1.0)],
        &field,
        BadInputReason::SinglePointReference,
    );
    let mut nan = line();
    nan[4].y = f64::NAN;
    expect_bad(
        &mut planner,
        &start,
        &nan,
        &field,
        BadInputReason::NonFiniteReference { index: 4 },
    );
    let mut inf = line();
    inf[7].z = f64::INFINITY;
    expect_bad(
        &mut planner,
        &start,
        &inf,
        &field,
        BadInputReason::NonFiniteReference { index: 7 },
    );
    expect_bad(
        &mut planner,
        &start,
        &[Vec3::new(2.0, 1.0, 1.0); 12],
        &field,
        BadInputReason::DuplicateReferencePoints,
    );
    let long: Vec<Vec3> = (0..1000)
        .map(|i| Vec3::new(i as f64 * 0.1, 0.0, 1.0))
        .collect();
    expect_bad(
        &mut planner,
        &start,
        &long,
        &field,
        BadInputReason::TooManyReferencePoints {
            len: 1000,
            capacity: planner::reference::MAX_REFERENCE_POINTS,
        },
    );
    for bad in [
        StartState {
            p_enu_m: Vec3::new(f64::NAN, 0.0, 1.0),
            ..start
        },
        StartState {
            v_enu_mps: Vec3::new(0.0, f64::INFINITY, 0.0),
            ..start
        },
        StartState {
            a_enu_mps2: Vec3::new(0.0, 0.0, f64::NEG_INFINITY),
            ..start
        },
    ] {
        expect_bad(
            &mut planner,
            &bad,
            &line(),
            &field,
            BadInputReason::NonFiniteStart,
        );
    }
    expect_bad(
        &mut planner,
        &StartState::at_rest(Vec3::new(50.0, 0.0, 1.0)),
        &line(),
        &Boxed,
        BadInputReason::StartOutsideMap,
    );
}

#[test]
fn duplicates_inside_a_good_polyline_are_fine() {
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let mut r = line();
    r.insert(3, r[3]);
    r.insert(3, r[3]);
    let out = planner.replan(
        &StartState::at_rest(r[0]),
        &r,
        &AnalyticForest::default(),
        &mut NoDeadline,
    );
    assert!(out.is_ok(), "{out:?}");
}

#[test]
fn zero_budget_is_bad_input() {
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 1.5));
    let field = AnalyticForest::default();
    let out = planner.replan(
        &start,
        &line(),
        &field,
        &mut CountdownDeadline {
            remaining_checks: 0,
        },
    );
    assert_eq!(out, PlanOutcome::BadInput(BadInputReason::ZeroBudget));
    let out = planner.replan(&start, &line(), &field, &mut || true);
    assert_eq!(out, PlanOutcome::BadInput(BadInputReason::ZeroBudget));
}

#[test]
fn bad_parameters_name_the_field() {
    let e = Planner::new(PlannerParams {
        v_max_mps: -1.0,
        ..PlannerParams::default()
    })
    .unwrap_err();
    assert!(e.to_string().contains("v_max_mps"), "{e}");
    let e = Planner::new(PlannerParams {
        lbfgs_memory: 0,
        ..PlannerParams::default()
    })
    .unwrap_err();
    assert!(e.to_string().contains("lbfgs_memory"), "{e}");
}
