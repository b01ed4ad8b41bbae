//! The lockstep stack flies a whole mission against a kinematic PX4 over real MAVLink (UDP
//! loopback): prestream, OFFBOARD, arm, take off, follow the reference, hover at its end, land.

mod stack_support;

use firmware_io::Vec3;
use realtime::mission::Phase;
use realtime::stack::StackOptions;
use stack_support::{sim_config, Rig};

fn fly(no_planner: bool) -> (Rig, Vec<Vec3>) {
    let cfg = sim_config();
    let mut rig = Rig::new(
        &cfg,
        StackOptions {
            no_planner,
            ..StackOptions::default()
        },
    );
    // real replan budgets and latencies in lockstep
    rig.stack
        .set_timing_clock(std::sync::Arc::new(realtime::clock::MonotonicClock::new()));
    let reference: Vec<Vec3> = (0..=12)
        .map(|i| Vec3::new(0.5 * i as f64, 0.2 * i as f64, 2.0))
        .collect();
    rig.stack.set_reference(&reference).expect("reference");
    let steps = rig.run_until(20_000, |r| r.stack.finished());
    let st = rig.stack.status();
    assert!(steps.is_some(), "mission did not end: {st:#?}");
    for _ in 0..50 {
        rig.step(); // PX4 disarms on the ground by itself
    }
    (rig, reference)
}

#[test]
fn takes_off_follows_the_reference_and_lands() {
    for no_planner in [false, true] {
        let (rig, reference) = fly(no_planner);
        let st = rig.stack.status();
        assert_eq!(st.phase, Phase::Landed, "no_planner={no_planner}: {st:#?}");
        assert!(st.counters.replans_accepted > 0, "{st:#?}");
        assert!(!rig.px4.armed, "disarmed after landing");
        let end = reference[reference.len() - 1];
        let d = ((rig.px4.p_enu_m.x - end.x).powi(2) + (rig.px4.p_enu_m.y - end.y).powi(2)).sqrt();
        assert!(
            d < 0.5,
            "landed {d} m from the reference end (no_planner={no_planner})"
        );
        assert!(rig.px4.p_enu_m.z < 0.05);
        assert!(st.setpoints_sent > 100);
        let summary = rig.stack.finish();
        let replan = summary.latency.summary(realtime::stats::Stage::Replan);
        assert!(replan.n > 0);
        if !no_planner {
            // the optimiser takes microseconds at least; the simulated clock would read 0
            assert!(
                replan.median_us > 1.0,
                "replans timed on the monotonic clock: {replan:?}"
            );
        }
        assert!(summary.report().contains("replans"));
    }
}
