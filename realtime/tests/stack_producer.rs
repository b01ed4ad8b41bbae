//! A slow, stalled or hammering reference producer never changes the lockstep loop: every step
//! runs at its clock time, produces its setpoint, and streams at the configured rate; a stalled
//! inference thread first keeps the last reference flying, then holds.

mod stack_support;

use firmware_io::Vec3;
use realtime::failsafe::FailsafeMode;
use realtime::mission::Phase;
use realtime::reference::Reference;
use realtime::stack::StackOptions;
use stack_support::{sim_config, Rig};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn reference() -> Vec<Vec3> {
    (0..60)
        .map(|i| Vec3::new(1.0 * i as f64, 0.0, 2.0))
        .collect()
}

/// Runs `steps` lockstep steps and returns, per step, (clock time, setpoint position x, setpoints
/// sent so far).
fn run(rig: &mut Rig, steps: usize) -> Vec<(u64, Option<f64>, u64)> {
    (0..steps)
        .map(|_| {
            rig.step();
            let st = rig.stack.status();
            (
                st.now_ns,
                rig.stack
                    .last_output()
                    .and_then(|o| o.setpoint)
                    .map(|s| s.p_enu_m.x),
                st.setpoints_sent,
            )
        })
        .collect()
}

fn rig(no_planner: bool) -> Rig {
    let mut cfg = sim_config();
    cfg.failsafe.reference_stale_s = 600.0;
    let mut opts = StackOptions {
        no_planner,
        ..StackOptions::default()
    };
    opts.mission.land_at_end = false;
    let mut rig = Rig::new(&cfg, opts);
    rig.stack.set_reference(&reference()).expect("reference");
    rig
}

#[test]
fn a_stalled_or_hammering_producer_changes_nothing_in_lockstep() {
    // baseline: no producer beyond the first reference
    let mut base = rig(false);
    let a = run(&mut base, 2_500);

    // a producer thread stalled "inside inference" for the whole run, holding the mailbox
    let mut stalled = rig(false);
    let mailbox = stalled.stack.reference_mailbox();
    let release = Arc::new(AtomicBool::new(false));
    let r2 = release.clone();
    let t = std::thread::spawn(move || {
        while !r2.load(Ordering::Acquire) {
            std::thread::park_timeout(std::time::Duration::from_millis(5));
        }
        drop(mailbox);
    });
    let b = run(&mut stalled, 2_500);
    release.store(true, Ordering::Release);
    t.join().expect("producer");
    assert_eq!(a, b, "a stalled producer changes no tick, no setpoint");

    // tick timing: every step at t0 + k * dt, a setpoint every step once flying, the stream at
    // one setpoint per 2 ticks (100 Hz loop, 50 Hz stream) with no gap after start-up
    let dt = base.dt_ns;
    assert!(a.windows(2).all(|w| w[1].0 - w[0].0 == dt));
    let flying = a.iter().position(|s| s.2 > 0).expect("streaming");
    assert!(a[flying..].iter().all(|s| s.1.is_some()));
    assert!(
        a[flying..].windows(3).all(|w| w[2].2 - w[0].2 == 1),
        "no gap in the stream"
    );
    assert_eq!(base.stack.status().phase, Phase::Follow);
}

#[test]
fn a_hammering_producer_never_blocks_a_step() {
    // the waypoint backend: a new reference every tick would make this test slow in debug builds
    let mut rig = rig(true);
    let mailbox = rig.stack.reference_mailbox();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let points = reference();
    let t = std::thread::spawn(move || {
        let mut seq = 100;
        let mut published = 0u64;
        while !s2.load(Ordering::Acquire) {
            seq += 1;
            let r = Reference::new(&points, 0, seq).expect("reference");
            mailbox.publish(r, 0);
            published += 1;
        }
        published
    });
    let out = run(&mut rig, 2_500);
    stop.store(true, Ordering::Release);
    let published = t.join().expect("producer");
    let flying = out.iter().position(|s| s.2 > 0).expect("streaming");
    assert!(
        out[flying..].iter().all(|s| s.1.is_some()),
        "a setpoint every step"
    );
    assert!(
        out[flying..].windows(3).all(|w| w[2].2 - w[0].2 == 1),
        "no gap in the stream"
    );
    assert!(
        published > 1_000,
        "the producer really hammered: {published}"
    );
    let st = rig.stack.status();
    // a producer that rewrites the slot back to back can lap most reads (the loop then keeps the
    // reference it has, by design: it never waits); it still gets some through
    assert!(
        st.counters.references >= 1,
        "the loop took references: {st:#?}"
    );
    assert_eq!(st.phase, Phase::Follow);
}

#[test]
fn stalled_inference_keeps_the_last_reference_then_holds() {
    let mut cfg = sim_config();
    cfg.failsafe.reference_stale_s = 600.0;
    cfg.inference.stall_timeout_s = 2.0;
    cfg.failsafe.inference_dead_s = 6.0;
    let mut opts = StackOptions {
        watch_inference: true,
        ..StackOptions::default()
    };
    opts.mission.land_at_end = false;
    let mut rig = Rig::new(&cfg, opts);
    let beat = rig.stack.inference_heartbeat();
    rig.stack.set_reference(&reference()).expect("reference");
    // the inference thread beats until Follow is nominal, then stalls
    rig.run_until(3_000, |r| {
        beat.store(r.clock_now(), Ordering::Release);
        r.stack.status().phase == Phase::Follow
            && r.stack.status().failsafe == FailsafeMode::Nominal
    })
    .expect("nominal Follow");
    let stalled_at = rig.clock_now();
    let mut modes = Vec::new();
    for _ in 0..800 {
        rig.step();
        modes.push((rig.clock_now() - stalled_at, rig.stack.status().failsafe));
    }
    let first = |m: FailsafeMode| modes.iter().find(|x| x.1 == m).map(|x| x.0);
    let keep = first(FailsafeMode::KeepLastReference).expect("grace period");
    let hold = first(FailsafeMode::Hold).expect("then hold");
    assert!((2_000_000_000..2_100_000_000).contains(&keep), "{keep}");
    assert!((6_000_000_000..6_100_000_000).contains(&hold), "{hold}");
    // during the grace period the vehicle kept flying the reference
    let st = rig.stack.status();
    assert!(st.vehicle.expect("state").p_enu_m.x > 3.0, "{st:#?}");
    assert!(
        st.last_setpoint.expect("holding").v_enu_mps.norm() < 1e-6,
        "holding at the end"
    );
}

#[test]
fn a_new_polyline_mid_flight_is_planned_along_at_the_next_step() {
    let mut rig = rig(false);
    rig.run_until(3_000, |r| {
        let st = r.stack.status();
        st.phase == Phase::Follow
            && st.failsafe == FailsafeMode::Nominal
            && st.counters.replans_accepted >= 3
    })
    .expect("nominal Follow");
    let n0 = rig
        .stack
        .latency()
        .summary(realtime::stats::Stage::PolylineArrivalToUse)
        .n;
    let p = rig.stack.status().vehicle.expect("state").p_enu_m;
    let turn: Vec<Vec3> = (0..20)
        .map(|i| Vec3::new(p.x, p.y + 0.5 * i as f64, 2.0))
        .collect();
    rig.stack.set_reference(&turn).expect("reference");
    rig.step();
    let st = rig.stack.status();
    let r = st.last_replan.expect("a replan ran at this step");
    assert_eq!(
        r.reference_seq, 2,
        "planned along the new polyline at the very next step"
    );
    assert_eq!(r.result, realtime::executive::backend::PlanResult::Accepted);
    let used = rig
        .stack
        .latency()
        .summary(realtime::stats::Stage::PolylineArrivalToUse);
    assert_eq!(
        used.n,
        n0 + 1,
        "its arrival-to-use was recorded (one 10 ms step)"
    );
    // the vehicle turns onto it within the next replan periods
    for _ in 0..100 {
        rig.step();
    }
    let v = rig
        .stack
        .status()
        .last_setpoint
        .expect("setpoint")
        .v_enu_mps;
    assert!(v.y > 0.3, "flying the new polyline (+y): {v:?}");
}
