//! The failsafe table (`docs/failsafe.md`), row by row, with the simulated clock.

use realtime::clock::{Clock, SimClock};
use realtime::failsafe::*;

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

fn cfg() -> FailsafeConfig {
    FailsafeConfig {
        link_loss_ns: 2 * S,
        odometry_stale_ns: 300 * MS,
        planner_stale_ns: 500 * MS,
        reference_stale_ns: 30 * S,
        inference_stall_ns: 10 * S,
        inference_dead_ns: 60 * S,
        recovery_ns: S,
    }
}

/// A world where every input is fresh at the clock's current time.
struct World {
    clock: SimClock,
    link: u64,
    odom: u64,
    plan_ok: u64,
    reference: Option<u64>,
    exhausted: bool,
    heartbeat: u64,
    planner: PlannerStatus,
    offboard: OffboardState,
}

impl World {
    fn new() -> Self {
        let clock = SimClock::new(100 * S);
        let t = clock.now_ns();
        World {
            clock,
            link: t,
            odom: t,
            plan_ok: t,
            reference: Some(t),
            exhausted: false,
            heartbeat: t,
            planner: PlannerStatus::Ok,
            offboard: OffboardState::Active,
        }
    }
    /// Refresh every "heard from" time to now (a healthy tick).
    fn refresh_all(&mut self) {
        let t = self.clock.now_ns();
        self.link = t;
        self.odom = t;
        self.plan_ok = t;
        self.heartbeat = t;
    }
    fn inputs(&self) -> FailsafeInputs {
        FailsafeInputs {
            now_ns: self.clock.now_ns(),
            link_last_heard_ns: Some(self.link),
            offboard: self.offboard,
            last_odometry_ns: Some(self.odom),
            planner: self.planner,
            last_plan_ok_ns: Some(self.plan_ok),
            reference_received_ns: self.reference,
            reference_exhausted: self.exhausted,
            inference_heartbeat_ns: Some(self.heartbeat),
        }
    }
}

fn nominal_machine(w: &World) -> Failsafe {
    let mut f = Failsafe::new(cfg(), FailsafeMode::Nominal, w.clock.now_ns());
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::Nominal);
    assert!(d.commanding);
    assert_eq!(d.event, None);
    f
}

#[test]
fn row0_all_fresh_is_nominal() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    for _ in 0..100 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        let d = f.step(&w.inputs());
        assert_eq!(d.mode, FailsafeMode::Nominal);
        assert_eq!(d.active_cause, FailsafeCause::AllClear);
    }
}

#[test]
fn row1_link_lost_holds_state_and_stops_commanding() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    let t_link = w.link;
    // Exactly at the 2 s limit: still fine.
    w.clock.advance_ns(2 * S);
    w.refresh_all();
    w.link = t_link;
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::Nominal);
    w.clock.advance_ns(MS);
    w.refresh_all();
    w.link = t_link;
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::HoldState);
    assert!(!d.commanding);
    let ev = d.event.expect("event on the change");
    assert_eq!(
        (ev.from, ev.to, ev.cause),
        (
            FailsafeMode::Nominal,
            FailsafeMode::HoldState,
            FailsafeCause::LinkLost
        )
    );
    assert_eq!(ev.at_ns, w.clock.now_ns());
    // Never heard at all is lost too.
    let mut i = w.inputs();
    i.link_last_heard_ns = None;
    assert_eq!(classify(&cfg(), &i).1, FailsafeCause::LinkLost);
}

#[test]
fn row2_offboard_lost_stops_commanding_and_reports() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    w.offboard = OffboardState::Lost;
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::StopCommanding);
    assert!(!d.commanding);
    assert_eq!(d.event.map(|e| e.cause), Some(FailsafeCause::OffboardLost));
    // Engaging (before OFFBOARD was ever active) is not a failsafe condition.
    let mut i = w.inputs();
    i.offboard = OffboardState::Engaging;
    assert_eq!(classify(&cfg(), &i).0, FailsafeMode::Nominal);
}

#[test]
fn row3_odometry_stale_brakes_and_holds() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    let t_odom = w.odom;
    for _ in 0..30 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        w.odom = t_odom; // odometry stops
        assert_eq!(
            f.step(&w.inputs()).mode,
            FailsafeMode::Nominal,
            "300 ms not yet exceeded"
        );
    }
    w.clock.advance_ns(10 * MS);
    w.link = w.clock.now_ns();
    w.plan_ok = w.clock.now_ns();
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::BrakeAndHold);
    assert!(d.commanding);
    assert_eq!(d.event.map(|e| e.cause), Some(FailsafeCause::OdometryStale));
}

#[test]
fn row4_planner_failure_brakes_trajectory() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    w.planner = PlannerStatus::Failed;
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::BrakeTrajectory);
    assert_eq!(d.event.map(|e| e.cause), Some(FailsafeCause::PlannerFailed));
}

#[test]
fn row4_budget_misses_keep_previous_trajectory_until_planner_stale() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    let t_ok = w.plan_ok;
    w.planner = PlannerStatus::BudgetMissed;
    for _ in 0..50 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        w.plan_ok = t_ok;
        assert_eq!(
            f.step(&w.inputs()).mode,
            FailsafeMode::Nominal,
            "budget miss alone is no failsafe"
        );
    }
    w.clock.advance_ns(10 * MS);
    w.link = w.clock.now_ns();
    w.odom = w.clock.now_ns();
    w.heartbeat = w.clock.now_ns();
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::BrakeTrajectory);
    assert_eq!(d.event.map(|e| e.cause), Some(FailsafeCause::PlannerStale));
}

#[test]
fn row5_and_row7_inference_stalled_keeps_reference_then_dead_holds() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    let hb = w.heartbeat;
    let mut modes = Vec::new();
    // Step 1 s at a time for 70 s with the heartbeat frozen, the reference refreshed by a replay.
    for _ in 0..70 {
        w.clock.advance_ns(S);
        w.refresh_all();
        w.heartbeat = hb;
        w.reference = Some(w.clock.now_ns());
        let d = f.step(&w.inputs());
        modes.push((w.clock.now_ns() - hb, d.mode));
    }
    for (age, mode) in modes {
        let want = if age <= 10 * S {
            FailsafeMode::Nominal
        } else if age <= 60 * S {
            FailsafeMode::KeepLastReference
        } else {
            FailsafeMode::Hold
        };
        assert_eq!(mode, want, "heartbeat age {} s", age / S);
    }
}

#[test]
fn row6_reference_missing_exhausted_or_stale_hovers_at_end() {
    // Exhausted.
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    w.exhausted = true;
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::HoverAtReferenceEnd);
    assert_eq!(
        d.event.map(|e| e.cause),
        Some(FailsafeCause::ReferenceExhausted)
    );
    // Stale: 30 s old reference, everything else fresh.
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.clock.advance_ns(30 * S);
    w.refresh_all();
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::Nominal);
    w.clock.advance_ns(MS);
    w.refresh_all();
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::HoverAtReferenceEnd);
    assert_eq!(
        d.event.map(|e| e.cause),
        Some(FailsafeCause::ReferenceStale)
    );
    // Missing.
    let mut i = w.inputs();
    i.reference_received_ns = None;
    assert_eq!(
        classify(&cfg(), &i),
        (
            FailsafeMode::HoverAtReferenceEnd,
            FailsafeCause::ReferenceMissing
        )
    );
}

#[test]
fn priorities_when_everything_fails_at_once() {
    let w = World::new();
    let c = cfg();
    let mut i = w.inputs();
    i.now_ns += 100 * S; // everything stale
    i.planner = PlannerStatus::Failed;
    i.offboard = OffboardState::Lost;
    i.reference_exhausted = true;
    // Remove conditions from the top; each time the next row must win.
    let expected = [
        (FailsafeMode::HoldState, FailsafeCause::LinkLost),
        (FailsafeMode::StopCommanding, FailsafeCause::OffboardLost),
        (FailsafeMode::BrakeAndHold, FailsafeCause::OdometryStale),
        (FailsafeMode::BrakeTrajectory, FailsafeCause::PlannerFailed),
        (FailsafeMode::BrakeTrajectory, FailsafeCause::PlannerStale),
        (FailsafeMode::Hold, FailsafeCause::InferenceDead),
        (
            FailsafeMode::HoverAtReferenceEnd,
            FailsafeCause::ReferenceExhausted,
        ),
        (
            FailsafeMode::HoverAtReferenceEnd,
            FailsafeCause::ReferenceStale,
        ),
        (
            FailsafeMode::KeepLastReference,
            FailsafeCause::InferenceStalled,
        ),
        (FailsafeMode::Nominal, FailsafeCause::AllClear),
    ];
    let now = i.now_ns;
    for (k, want) in expected.iter().enumerate() {
        assert_eq!(classify(&c, &i), *want, "step {k}");
        match k {
            0 => i.link_last_heard_ns = Some(now),
            1 => i.offboard = OffboardState::Active,
            2 => i.last_odometry_ns = Some(now),
            3 => i.planner = PlannerStatus::Ok,
            4 => i.last_plan_ok_ns = Some(now),
            5 => i.inference_heartbeat_ns = Some(now - 30 * S),
            6 => i.reference_exhausted = false,
            7 => i.reference_received_ns = Some(now),
            8 => i.inference_heartbeat_ns = Some(now),
            _ => {}
        }
    }
}

#[test]
fn escalation_is_immediate_recovery_waits_for_hysteresis() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    // Odometry drops out for 400 ms -> BrakeAndHold.
    let t0 = w.odom;
    w.clock.advance_ns(400 * MS);
    w.link = w.clock.now_ns();
    w.plan_ok = w.clock.now_ns();
    w.heartbeat = w.clock.now_ns();
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::BrakeAndHold);
    assert!(w.odom == t0);
    // Odometry is back: stays in BrakeAndHold for recovery_ns (1 s), ticks at 10 ms.
    let back = w.clock.now_ns();
    let mut left_at = None;
    for _ in 0..150 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        let d = f.step(&w.inputs());
        if d.mode == FailsafeMode::Nominal && left_at.is_none() {
            left_at = Some(w.clock.now_ns() - back);
            let ev = d.event.expect("event on recovery");
            assert_eq!(
                (ev.from, ev.to, ev.cause),
                (
                    FailsafeMode::BrakeAndHold,
                    FailsafeMode::Nominal,
                    FailsafeCause::AllClear
                )
            );
        }
    }
    let left = left_at.expect("recovered");
    // The first clear tick starts the wait (10 ms after `back`), recovery 1 s after it.
    assert_eq!(left, 10 * MS + S);
}

#[test]
fn a_relapse_during_recovery_restarts_the_wait() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    w.planner = PlannerStatus::Failed;
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::BrakeTrajectory);
    w.planner = PlannerStatus::Ok;
    for _ in 0..50 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::BrakeTrajectory);
    }
    // Relapse for one tick.
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    w.planner = PlannerStatus::Failed;
    let d = f.step(&w.inputs());
    assert_eq!(d.mode, FailsafeMode::BrakeTrajectory);
    assert_eq!(d.event, None);
    assert_eq!(f.memory().recovering_since_ns, None);
    w.planner = PlannerStatus::Ok;
    // Needs a full second again.
    let restart = w.clock.now_ns() + 10 * MS;
    let mut recovered = None;
    for _ in 0..120 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        if f.step(&w.inputs()).mode == FailsafeMode::Nominal && recovered.is_none() {
            recovered = Some(w.clock.now_ns());
        }
    }
    assert_eq!(recovered, Some(restart + S));
}

#[test]
fn offboard_lost_ends_only_when_offboard_is_active_again() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.offboard = OffboardState::Lost;
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::StopCommanding);
    for _ in 0..500 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::StopCommanding);
    }
    w.offboard = OffboardState::Active;
    let mut n = 0;
    while f.step(&w.inputs()).mode != FailsafeMode::Nominal {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        n += 1;
        assert!(n < 200);
    }
    assert!(n >= 100, "recovered after {n} ticks, hysteresis is 100");
}

#[test]
fn de_escalation_goes_to_the_next_active_row_not_to_nominal() {
    let mut w = World::new();
    let mut f = nominal_machine(&w);
    w.planner = PlannerStatus::Failed;
    w.exhausted = true;
    w.clock.advance_ns(10 * MS);
    w.refresh_all();
    assert_eq!(f.step(&w.inputs()).mode, FailsafeMode::BrakeTrajectory);
    w.planner = PlannerStatus::Ok;
    for _ in 0..200 {
        w.clock.advance_ns(10 * MS);
        w.refresh_all();
        f.step(&w.inputs());
    }
    assert_eq!(f.mode(), FailsafeMode::HoverAtReferenceEnd);
}

#[test]
fn pure_same_inputs_same_outputs() {
    let w = World::new();
    let mem = FailsafeMemory {
        mode: FailsafeMode::BrakeAndHold,
        since_ns: 1,
        recovering_since_ns: Some(w.clock.now_ns() - 500 * MS),
    };
    let a = evaluate(&cfg(), &mem, &w.inputs());
    let b = evaluate(&cfg(), &mem, &w.inputs());
    assert_eq!(a, b);
    assert_eq!(a.1.mode, FailsafeMode::BrakeAndHold); // 0.5 s of 1 s recovery
    let mut later = w.inputs();
    later.now_ns += 500 * MS;
    later.link_last_heard_ns = Some(later.now_ns);
    later.last_odometry_ns = Some(later.now_ns);
    later.last_plan_ok_ns = Some(later.now_ns);
    later.inference_heartbeat_ns = Some(later.now_ns);
    assert_eq!(evaluate(&cfg(), &mem, &later).1.mode, FailsafeMode::Nominal);
}

#[test]
fn config_from_deployment_file() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("configs/px4_sitl.toml");
    let c = realtime::config::Config::load(&path).expect("px4_sitl.toml loads");
    let f = FailsafeConfig::from_config(&c);
    assert_eq!(
        f.odometry_stale_ns,
        (c.failsafe.odometry_stale_s * 1e9) as u64
    );
    assert_eq!(
        f.inference_dead_ns,
        (c.failsafe.inference_dead_s * 1e9) as u64
    );
    assert_eq!(f.link_loss_ns, (c.link.link_loss_timeout_s * 1e9) as u64);
    assert!(f.odometry_stale_ns > 0 && f.recovery_ns > 0);
}
