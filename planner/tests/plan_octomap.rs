//! A plan through the corridor of the real OctoMap map (fixtures/octomap_geb079.bt, Freiburg
//! building 079, BSD-3): a wobbly reference down the corridor, flown receding-horizon on the
//! ESDF of the map at 0.1 m, keeps d_min (minus the documented 0.02 m tolerance) from the
//! scanned walls and reaches the end.

use planner::map::octomap::read_bt;
use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, NoDeadline, PlanOutcome, Planner, PlannerParams, StartState, Vec3};
use std::path::Path;

fn corridor_map() -> LocalMap {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/octomap_geb079.bt");
    let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let octo = read_bt(&bytes).unwrap();
    let mut map = LocalMap::new(MapConfig {
        size_m: Vec3::new(40.0, 16.0, 3.6),
        resolution_m: 0.1,
        inflation_m: 0.0,
    })
    .unwrap();
    map.recenter(&Vec3::new(11.5, 0.0, 1.3));
    octo.load_into(&mut map);
    map.update_esdf();
    map
}

/// The corridor runs along x between walls near y = +1.2 and y = -1.3. The imagined path
/// wobbles `amplitude_m` either side of the centre line, into the walls' clearance zone; the planner has
/// to pull it back. At x = 11-12 m something narrows the corridor: no point of that cross
/// section has 0.5 m clearance (best 0.35 m at x = 11.5), so d_min = 0.5 m cannot pass there.
fn wobbly_reference(x_end: f64, amplitude_m: f64) -> Vec<Vec3> {
    let n = ((x_end + 4.0) / 0.5).round() as usize;
    (0..=n)
        .map(|i| {
            let x = -4.0 + i as f64 * 0.5;
            Vec3::new(x, -0.05 + amplitude_m * (x * 0.9).sin(), 1.2)
        })
        .collect()
}

#[test]
fn plan_down_the_corridor_at_d_min_0_5() {
    let map = corridor_map();
    fly(&map, &wobbly_reference(9.5, 0.7), PlannerParams::default());
}

#[test]
fn plan_the_whole_corridor_at_d_min_0_25() {
    let map = corridor_map();
    let params = PlannerParams {
        d_min_m: 0.25,
        ..PlannerParams::default()
    };
    fly(&map, &wobbly_reference(26.0, 0.45), params);
}

#[test]
fn the_narrow_section_is_reported_not_flown_at_d_min_0_5() {
    let map = corridor_map();
    let mut planner = Planner::new(PlannerParams::default()).unwrap();
    let reference = wobbly_reference(26.0, 0.45);
    let out = planner.replan(
        &StartState::at_rest(Vec3::new(8.0, -0.05, 1.2)),
        &reference,
        &map,
        &mut NoDeadline,
    );
    assert!(matches!(out, PlanOutcome::Collision(_)), "{out:?}");
}

fn fly(map: &LocalMap, reference: &[Vec3], params: PlannerParams) {
    let d_min = params.d_min_m;
    assert!(
        reference.iter().any(|p| map.distance(p) < d_min),
        "the reference must enter the clearance zone for the test to mean anything"
    );
    let mut planner = Planner::new(params).unwrap();
    let goal = *reference.last().unwrap();
    let mut state = StartState::at_rest(reference[0]);
    let tick_s: f64 = 0.3;
    let mut min_clear = f64::INFINITY;
    let mut replans = 0;
    while replans < 300 {
        let out = planner.replan(&state, reference, map, &mut NoDeadline);
        replans += 1;
        let PlanOutcome::Ok(s) = out else {
            panic!("replan {replans} at {:?}: {out:?}", state.p_enu_m)
        };
        min_clear = min_clear.min(s.min_clearance_m);
        let t = planner.trajectory();
        // Clearance of the part actually flown, every 5 ms.
        let mut k = 0.0;
        while k <= tick_s.min(t.duration_s()) {
            min_clear = min_clear.min(map.distance(&t.sample(k).p_enu_m));
            k += 0.005;
        }
        let next = t.sample(tick_s);
        state = StartState::from_sample(&next);
        if (state.p_enu_m - goal).norm() < 0.05 && state.v_enu_mps.norm() < 0.05 {
            break;
        }
    }
    assert!(
        (state.p_enu_m - goal).norm() < 0.05,
        "stopped at {:?} after {replans} replans",
        state.p_enu_m
    );
    assert!(min_clear >= d_min - 0.02, "clearance {min_clear}");
}
