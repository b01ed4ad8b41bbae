//! Dynamic feasibility: a too-fast reference comes out within v_max/a_max after time
//! re-allocation; the start state is met exactly; a deadline mid-way returns the best iterate.

mod common;

use common::AnalyticForest;
use planner::{NoDeadline, PlanOutcome, Planner, PlannerParams, StartState, Trajectory, Vec3};

/// Largest |v| and |a| by dense sampling of the trajectory (independent of the planner's bound).
fn sampled_limits(t: &Trajectory) -> (f64, f64) {
    let (mut v, mut a) = (0.0f64, 0.0f64);
    let n = 4000;
    for k in 0..=n {
        let s = t.sample(t.duration_s() * k as f64 / n as f64);
        v = v.max(s.v_enu_mps.norm());
        a = a.max(s.a_enu_mps2.norm());
    }
    (v, a)
}

fn zigzag() -> Vec<Vec3> {
    (0..16)
        .map(|i| Vec3::new(i as f64 * 0.5, if i % 2 == 0 { 0.0 } else { 0.6 }, 1.5))
        .collect()
}

#[test]
fn too_fast_reference_is_reallocated_into_limits() {
    // Nominal speed at the limit, a reference term that makes the spline follow every zigzag and
    // no feasibility term: only re-allocation can bring it within the limits.
    let params = PlannerParams {
        nominal_speed_mps: 2.0,
        w_feasibility: 0.0,
        w_smooth: 0.01,
        w_reference: 10.0,
        ..PlannerParams::default()
    };
    let mut planner = Planner::new(params).unwrap();
    let start = StartState {
        p_enu_m: Vec3::new(0.0, 0.0, 1.5),
        v_enu_mps: Vec3::new(1.5, 0.0, 0.0),
        a_enu_mps2: Vec3::zeros(),
    };
    let out = planner.replan(
        &start,
        &zigzag(),
        &AnalyticForest::default(),
        &mut NoDeadline,
    );
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.reallocations >= 1, "expected a re-allocation: {s:?}");
    let (v, a) = sampled_limits(planner.trajectory());
    assert!(v <= 2.0 + 1e-9 && a <= 3.0 + 1e-9, "v {v} a {a}");
    assert!(s.max_speed_mps <= 2.0 && s.max_accel_mps2 <= 3.0);
}

#[test]
fn default_weights_keep_limits_on_the_zigzag() {
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 1.5));
    let out = planner.replan(
        &start,
        &zigzag(),
        &AnalyticForest::default(),
        &mut NoDeadline,
    );
    assert!(out.is_ok(), "{out:?}");
    let (v, a) = sampled_limits(planner.trajectory());
    assert!(v <= 2.0 + 1e-9 && a <= 3.0 + 1e-9, "v {v} a {a}");
}

#[test]
fn start_state_is_met_and_trajectory_ends_at_rest() {
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let start = StartState {
        p_enu_m: Vec3::new(0.1, -0.2, 1.4),
        v_enu_mps: Vec3::new(1.0, 0.3, 0.0),
        a_enu_mps2: Vec3::new(0.5, -0.2, 0.1),
    };
    let r: Vec<Vec3> = (0..30)
        .map(|i| Vec3::new(i as f64 * 0.5, 0.0, 1.5))
        .collect();
    let out = planner.replan(&start, &r, &AnalyticForest::default(), &mut NoDeadline);
    assert!(out.is_ok(), "{out:?}");
    let t = planner.trajectory();
    let s0 = t.sample(0.0);
    assert!((s0.p_enu_m - start.p_enu_m).norm() < 1e-9);
    assert!((s0.v_enu_mps - start.v_enu_mps).norm() < 1e-9);
    assert!((s0.a_enu_mps2 - start.a_enu_mps2).norm() < 1e-9);
    let end = t.sample(t.duration_s());
    assert!(end.v_enu_mps.norm() < 1e-9);
    // Local goal 7 m ahead along the reference.
    assert!(
        (end.p_enu_m - Vec3::new(7.1, 0.0, 1.5)).norm() < 0.15,
        "{:?}",
        end.p_enu_m
    );
    assert!(planner.progress_m().unwrap() > 0.0);
}

#[cfg(feature = "bench")] // the forest problem file
#[test]
fn deadline_mid_way_returns_best_iterate() {
    use planner::CountdownDeadline;
    let f = common::forest();
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    // One check is spent on the zero-budget test, then 3 L-BFGS iterations.
    let mut dl = CountdownDeadline {
        remaining_checks: 4,
    };
    let out = planner.replan(
        &StartState::at_rest(f.start),
        &f.reference,
        &f.field,
        &mut dl,
    );
    let PlanOutcome::BudgetExhausted(s) = out else {
        panic!("{out:?}")
    };
    assert_eq!(s.iterations, 3);
    assert!(s.final_cost.is_finite());
    let t = planner.trajectory();
    assert!((t.sample(0.0).p_enu_m - f.start).norm() < 1e-9);
    // The same problem with no deadline converges to a lower cost.
    let full = planner.replan(
        &StartState::at_rest(f.start),
        &f.reference,
        &f.field,
        &mut NoDeadline,
    );
    assert!(full.stats().unwrap().final_cost < s.final_cost, "{full:?}");
}

/// A steep descent: z = 6 -> 1 m over 3 m east (59 degrees below the horizontal), then level.
fn steep_descent() -> Vec<Vec3> {
    let mut r: Vec<Vec3> = (0..=24)
        .map(|i| {
            let f = i as f64 / 24.0;
            Vec3::new(3.0 * f, 0.0, 6.0 - 5.0 * f)
        })
        .collect();
    r.extend((1..=20).map(|i| Vec3::new(3.0 + 0.25 * i as f64, 0.0, 1.0)));
    r
}

/// Largest climb and descent speed (m/s, both >= 0) by dense sampling.
fn sampled_vertical(t: &Trajectory) -> (f64, f64) {
    let (mut up, mut down) = (0.0f64, 0.0f64);
    let n = 4000;
    for k in 0..=n {
        let vz = t.sample(t.duration_s() * k as f64 / n as f64).v_enu_mps.z;
        up = up.max(vz);
        down = down.max(-vz);
    }
    (up, down)
}

fn ground() -> AnalyticForest {
    AnalyticForest {
        cylinders: vec![],
        ground_z: Some(0.0),
    }
}

#[test]
fn steep_descent_stays_within_the_descent_limit() {
    // PX4 clamps descent to MPC_Z_VEL_MAX_DN (1.5 m/s) whatever the norm limit (2 m/s). With
    // the norm limit alone the planner descended this reference at 1.66 m/s (first replan from
    // rest: 1.663, 40 receding replans: up to 1.667); now the descent hinge holds it to 1.44.
    let p = PlannerParams::default();
    for v0 in [0.0, 1.6] {
        let mut planner = Planner::new(p).unwrap();
        let along = Vec3::new(3.0, 0.0, -5.0).normalize();
        let mut start = StartState {
            p_enu_m: Vec3::new(0.0, 0.0, 6.0),
            v_enu_mps: along * v0,
            a_enu_mps2: Vec3::zeros(),
        };
        let mut accepted = 0;
        // Receding horizon: each replan starts 0.1 s along the last plan.
        for k in 0..40 {
            let out = planner.replan(&start, &steep_descent(), &ground(), &mut NoDeadline);
            assert!(k > 0 || out.is_ok(), "v0 {v0}: {out:?}");
            if let PlanOutcome::Ok(s) = out {
                accepted += 1;
                let (up, down) = sampled_vertical(planner.trajectory());
                assert!(
                    down <= p.v_max_down_mps + 1e-9,
                    "v0 {v0} replan {k}: {down}"
                );
                assert!(up <= p.v_max_up_mps + 1e-9, "v0 {v0} replan {k}: {up}");
                assert!(s.max_descent_mps <= p.v_max_down_mps * (1.0 + 1e-9));
                // The exact figure of the stats bounds the dense samples.
                assert!(
                    s.max_descent_mps >= down - 1e-9,
                    "{} {down}",
                    s.max_descent_mps
                );
            }
            start = StartState::from_sample(&planner.trajectory().sample(0.1));
        }
        assert!(accepted >= 35, "v0 {v0}: {accepted} of 40 accepted");
        assert!(
            start.p_enu_m.z < 2.0,
            "v0 {v0}: did not get down, {:?}",
            start.p_enu_m
        );
    }
}

#[test]
fn too_fast_descent_is_refused_or_reallocated() {
    // No feasibility term and a loose norm limit: only the descent check of validation stands
    // between this descent (2.1 m/s) and the vehicle.
    let p = PlannerParams {
        v_max_mps: 5.0,
        w_feasibility: 0.0,
        max_reallocations: 0,
        ..PlannerParams::default()
    };
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 6.0));
    let mut planner = Planner::new(p).unwrap();
    let out = planner.replan(&start, &steep_descent(), &ground(), &mut NoDeadline);
    let PlanOutcome::Infeasible(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.max_descent_mps > p.v_max_down_mps, "{s:?}");
    assert!(
        s.max_speed_mps <= p.v_max_mps,
        "refused for the descent alone: {s:?}"
    );
    // With re-allocation the same spline is stretched into the limit.
    let mut planner = Planner::new(PlannerParams {
        max_reallocations: 3,
        ..p
    })
    .unwrap();
    let out = planner.replan(&start, &steep_descent(), &ground(), &mut NoDeadline);
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.reallocations >= 1, "{s:?}");
    let (_, down) = sampled_vertical(planner.trajectory());
    assert!(down <= p.v_max_down_mps + 1e-9, "{down}");
    // And a climb up the same slope is held to its own (looser) limit: 3 m/s is above the
    // norm limit, so the norm binds first and nothing is refused for the climb.
    let mut climb: Vec<Vec3> = steep_descent()[..=24]
        .iter()
        .rev()
        .map(|q| Vec3::new(3.0 - q.x, 0.0, q.z))
        .collect();
    climb.extend((1..=20).map(|i| Vec3::new(3.0 + 0.25 * i as f64, 0.0, 6.0)));
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let out = planner.replan(
        &StartState::at_rest(climb[0]),
        &climb,
        &ground(),
        &mut NoDeadline,
    );
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.max_climb_mps > p.v_max_down_mps, "{s:?}");
}
