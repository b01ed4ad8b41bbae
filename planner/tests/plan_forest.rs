//! The standard forest problem (fixtures/forest.json): the straight reference through four
//! cylinders comes out collision-free with clearance >= d_min, planned on the ESDF and checked
//! against the exact primitives, in one replan and flown receding-horizon to the end.

mod common;

use planner::forest_bench::ForestBench;
use planner::{DistanceField, NoDeadline, PlanOutcome, PlannerParams, StartState, Trajectory};

fn bench() -> ForestBench {
    ForestBench::new(&common::forest_text(), PlannerParams::default()).unwrap()
}

/// Smallest exact clearance along a trajectory, every 5 ms.
fn exact_clearance(t: &Trajectory, world: &dyn DistanceField, until_s: f64) -> f64 {
    let mut d = f64::INFINITY;
    let n = (until_s / 0.005).ceil() as usize;
    for k in 0..=n {
        d = d.min(world.distance(&t.sample(k as f64 * 0.005).p_enu_m));
    }
    d
}

#[test]
fn one_replan_on_the_esdf_is_clear_of_the_exact_cylinders() {
    let mut b = bench();
    let out = b.replan(0);
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.min_clearance_m >= 0.5 - 0.02, "{s:?}");
    let t = b.planner.trajectory().clone();
    let exact = exact_clearance(&t, &b.world, t.duration_s());
    // d_min minus the documented tolerance (0.02 m) against the exact primitives.
    assert!(exact >= 0.48, "exact clearance {exact}");
    assert!(s.max_speed_mps <= 2.0 && s.max_accel_mps2 <= 3.0, "{s:?}");
    // The reference passes through a cylinder inside this horizon: the plan did go round it.
    let through = b
        .reference
        .iter()
        .take(15)
        .any(|p| b.world.distance(p) < 0.0);
    assert!(through);
}

#[test]
fn exact_primitives_as_the_field() {
    let mut b = bench();
    let out = b.replan_exact(0);
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.min_clearance_m >= 0.48, "{s:?}");
}

#[test]
fn receding_horizon_through_the_whole_forest() {
    let mut b = bench();
    let goal = *b.reference.last().unwrap();
    let mut state = b.start;
    let tick_s: f64 = 0.25;
    let mut min_exact = f64::INFINITY;
    let mut replans = 0;
    for _ in 0..200 {
        let out = b
            .planner
            .replan(&state, &b.reference, &b.map, &mut NoDeadline);
        replans += 1;
        let PlanOutcome::Ok(s) = out else {
            panic!("replan {replans} from {:?}: {out:?}", state.p_enu_m)
        };
        assert!(s.max_speed_mps <= 2.0 && s.max_accel_mps2 <= 3.0);
        let t = b.planner.trajectory().clone();
        min_exact = min_exact.min(exact_clearance(&t, &b.world, tick_s.min(t.duration_s())));
        // Perfect tracking: the next replan starts where the trajectory is after one tick.
        let next = t.sample(tick_s);
        state = StartState::from_sample(&next);
        if (state.p_enu_m - goal).norm() < 0.05 && state.v_enu_mps.norm() < 0.05 {
            break;
        }
    }
    assert!(
        (state.p_enu_m - goal).norm() < 0.05,
        "did not reach the goal: {:?} after {replans} replans",
        state.p_enu_m
    );
    assert!(min_exact >= 0.48, "flown clearance {min_exact}");
}
