//! The executive alone, with a simulated clock: budgets, failures, failsafe overrides, new
//! references.

use planner::{Deadline, DistanceField, Vec3};
use realtime::clock::{Clock, SimClock};
use realtime::executive::backend::{
    FreeSpace, PlanBackend, PlanResult, StartState, WaypointFollower, WaypointTrajectory,
};
use realtime::executive::motion::MotionSample;
use realtime::executive::{Executive, ExecutiveParams, TickInputs, VehicleSnapshot};
use realtime::failsafe::{FailsafeConfig, FailsafeMode, OffboardState};
use realtime::mission::{MissionParams, Phase};
use realtime::reference::Reference;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

const DT: u64 = 10_000_000;

/// The waypoint follower, but each plan first burns `checks` deadline checks (each advancing the
/// clock by 1 ms), and fails outright when `fail` is set: a deterministic slow/failing planner.
struct Scripted {
    inner: WaypointFollower,
    clock: SimClock,
    burn_ms: Arc<AtomicU32>,
    fail: Arc<AtomicU32>,
}

impl PlanBackend for Scripted {
    type Trajectory = WaypointTrajectory;
    fn new_trajectory(&self) -> WaypointTrajectory {
        self.inner.new_trajectory()
    }
    fn plan<F: DistanceField, D: Deadline>(
        &mut self,
        start: &StartState,
        r: &[Vec3],
        f: &F,
        d: &mut D,
        out: &mut WaypointTrajectory,
    ) -> PlanResult {
        for _ in 0..self.burn_ms.load(Ordering::Relaxed) {
            self.clock.advance_ns(1_000_000);
            if d.expired() {
                return PlanResult::OverBudget;
            }
        }
        if self.fail.load(Ordering::Relaxed) != 0 {
            return PlanResult::Failed;
        }
        self.inner.plan(start, r, f, d, out)
    }
    fn sample(&self, t: &WaypointTrajectory, t_s: f64) -> MotionSample {
        self.inner.sample(t, t_s)
    }
    fn duration_s(&self, t: &WaypointTrajectory) -> f64 {
        self.inner.duration_s(t)
    }
}

struct World {
    clock: SimClock,
    exec: Executive<Scripted>,
    burn_ms: Arc<AtomicU32>,
    fail: Arc<AtomicU32>,
    p: Vec3,
    odometry: bool,
    offboard: OffboardState,
    link: bool,
    last: Option<MotionSample>,
}

fn params() -> ExecutiveParams {
    ExecutiveParams {
        tick_period_ns: DT,
        replan_every_ticks: 5,
        replan_budget_ns: 5_000_000,
        v_max_mps: 2.0,
        a_max_mps2: 3.0,
        track_reset_m: 1.0,
        yaw_follow_speed_mps: 0.5,
        mission: MissionParams {
            land_at_end: false,
            ..MissionParams::default()
        },
    }
}

fn fs_config() -> FailsafeConfig {
    FailsafeConfig {
        link_loss_ns: 500_000_000,
        odometry_stale_ns: 200_000_000,
        planner_stale_ns: 500_000_000,
        reference_stale_ns: 600_000_000_000,
        inference_stall_ns: 600_000_000_000,
        inference_dead_ns: 600_000_000_000,
        recovery_ns: 1_000_000_000,
    }
}

impl World {
    fn new() -> World {
        World::with_params(params())
    }

    fn with_params(params: ExecutiveParams) -> World {
        let clock = SimClock::new(1_000_000_000);
        let burn_ms = Arc::new(AtomicU32::new(0));
        let fail = Arc::new(AtomicU32::new(0));
        let backend = Scripted {
            inner: WaypointFollower {
                v_max_mps: 2.0,
                a_max_mps2: 3.0,
            },
            clock: clock.clone(),
            burn_ms: burn_ms.clone(),
            fail: fail.clone(),
        };
        let exec = Executive::new(
            params,
            fs_config(),
            backend,
            Arc::new(clock.clone()),
            clock.now_ns(),
        );
        World {
            clock,
            exec,
            burn_ms,
            fail,
            p: Vec3::zeros(),
            odometry: true,
            offboard: OffboardState::Active,
            link: true,
            last: None,
        }
    }

    /// One tick; the vehicle tracks the setpoint perfectly.
    fn tick(&mut self) -> realtime::executive::TickOutput {
        self.clock.advance_ns(DT);
        let now = self.clock.now_ns();
        let state = Some(VehicleSnapshot {
            stamp_ns: if self.odometry { now } else { 1_000_000_000 },
            p_enu_m: self.p,
            v_enu_mps: self.last.map_or(Vec3::zeros(), |s| s.v_enu_mps),
            yaw_enu_rad: 0.0,
        });
        let inputs = TickInputs {
            state,
            field: &FreeSpace,
            link_last_heard_ns: Some(if self.link { now } else { 1_000_000_000 }),
            offboard: self.offboard,
            armed: true,
            landed: false,
            inference_heartbeat_ns: Some(now),
            land_requested: false,
        };
        let out = self.exec.tick(now, &inputs);
        if let Some(s) = out.setpoint {
            if self.odometry {
                self.p = s.p_enu_m;
            }
            self.last = Some(s);
        }
        out
    }

    fn offer(&mut self, points: &[Vec3], seq: u64) {
        let now = self.clock.now_ns();
        let r = Reference::new(points, now, seq).expect("reference");
        self.exec.offer_reference(&r, now);
    }

    /// Take off and reach Follow with a long reference along +x, flying nominally.
    fn following() -> World {
        let mut w = World::new();
        w.offer(&[Vec3::new(0.0, 0.0, 2.0), Vec3::new(100.0, 0.0, 2.0)], 1);
        for _ in 0..2_000 {
            w.tick();
            if w.exec.phase() == Phase::Follow
                && w.exec.failsafe_mode() == FailsafeMode::Nominal
                && w.exec.counters().replans_accepted > 3
            {
                for _ in 0..100 {
                    w.tick(); // up to cruise speed
                }
                return w;
            }
        }
        panic!(
            "never reached nominal Follow: {:?} {:?}",
            w.exec.phase(),
            w.exec.failsafe_mode()
        );
    }
}

#[test]
fn references_are_cut_at_the_geofence_and_refused_when_they_start_outside_it() {
    let mut p = params();
    p.mission.fence_max_altitude_m = 10.0;
    p.mission.fence_radius_m = 20.0;
    let mut w = World::with_params(p);
    // an imagined climb to 30 m: cut after its last point at or below 10 m (z = 2, 4, .., 10)
    let climb: Vec<Vec3> = (0..15)
        .map(|i| Vec3::new(0.0, 0.0, 2.0 + 2.0 * i as f64))
        .collect();
    w.offer(&climb, 1);
    let r = w.exec.reference().expect("taken");
    assert_eq!(r.points().len(), 5);
    assert!(r.points().iter().all(|q| q.z <= 10.0));
    assert_eq!(w.exec.counters().references_fenced, 1);
    let mut max_z = 0.0f64;
    for _ in 0..2_000 {
        w.tick();
        max_z = max_z.max(w.p.z);
    }
    assert!(max_z <= 10.0 + 1e-6, "flew above the fence: {max_z} m");
    assert!(max_z > 9.5, "flew the cut reference to its end: {max_z} m");
    // horizontally: 0, 5, .., 45 m from home -> kept up to 20 m
    let out: Vec<Vec3> = (0..10)
        .map(|i| Vec3::new(5.0 * i as f64, 0.0, 2.0))
        .collect();
    w.offer(&out, 2);
    let r = w.exec.reference().expect("taken");
    assert_eq!((r.seq, r.points().len()), (2, 5));
    // starting outside, or leaving at once: refused, the reference in force stays
    w.offer(&[Vec3::new(0.0, 0.0, 50.0), Vec3::new(1.0, 0.0, 50.0)], 3);
    w.offer(&[Vec3::new(0.0, 0.0, 2.0), Vec3::new(1000.0, 0.0, 2.0)], 4);
    assert_eq!(w.exec.reference().expect("kept").seq, 2);
    let c = w.exec.counters();
    assert_eq!((c.references, c.references_fenced), (2, 4));
}

#[test]
fn references_are_cut_at_the_fence_floor_and_the_landing_is_not() {
    let mut p = params();
    assert_eq!(
        p.mission.fence_min_altitude_m,
        realtime::mission::DEFAULT_FENCE_MIN_ALTITUDE_M,
        "a floor by default"
    );
    p.mission.fence_min_altitude_m = 0.5;
    let mut w = World::with_params(p);
    // an imagined descent into the ground: z = 2.0, 1.75, .., -1.0; cut after its last point at
    // or above 0.5 m (2.0, 1.75, 1.5, 1.25, 1.0, 0.75, 0.5)
    let dive: Vec<Vec3> = (0..13)
        .map(|i| Vec3::new(0.5 * i as f64, 0.0, 2.0 - 0.25 * i as f64))
        .collect();
    w.offer(&dive, 1);
    let r = w.exec.reference().expect("taken");
    assert_eq!(r.points().len(), 7);
    assert!(r.points().iter().all(|q| q.z >= 0.5));
    assert_eq!(w.exec.counters().references_fenced, 1);
    let mut min_z = f64::INFINITY;
    let mut airborne = false;
    for _ in 0..3_000 {
        w.tick();
        airborne |= w.p.z > 1.9;
        if airborne {
            min_z = min_z.min(w.p.z);
        }
    }
    assert!(airborne, "took off");
    assert!(min_z >= 0.5 - 1e-6, "flew below the floor: {min_z} m");
    assert!(min_z < 0.6, "flew the cut reference to its end: {min_z} m");
    // issue 12's path ([0,0,2], [3,0,-5], [6,0,-10]) leaves the fence at its second point:
    // refused, the reference in force stays
    w.offer(
        &[
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(3.0, 0.0, -5.0),
            Vec3::new(6.0, 0.0, -10.0),
        ],
        2,
    );
    assert_eq!(w.exec.reference().expect("kept").seq, 1);
    let c = w.exec.counters();
    assert_eq!((c.references, c.references_fenced), (1, 2));
    // a floor below the take-off point (a start on a roof) lets the descent through
    let mut p = params();
    p.mission.fence_min_altitude_m = -5.0;
    let mut w = World::with_params(p);
    w.offer(&dive, 1);
    assert_eq!(
        w.exec.reference().expect("taken").points().len(),
        dive.len()
    );
    // the landing is no reference: its line goes down to the start altitude through the floor
    let mut p = params();
    p.mission.land_at_end = true;
    let mut w = World::with_params(p);
    w.offer(&[Vec3::new(0.0, 0.0, 2.0), Vec3::new(2.0, 0.0, 1.0)], 1);
    let mut landing_z = f64::INFINITY;
    for _ in 0..4_000 {
        w.tick();
        if w.exec.phase() == Phase::Landing {
            landing_z = landing_z.min(w.p.z);
        }
    }
    assert!(landing_z < 0.05, "the landing stopped at {landing_z} m");
}

#[test]
fn replans_every_k_ticks_and_samples_every_tick() {
    let mut w = World::following();
    let c0 = w.exec.counters();
    let mut with_setpoint = 0;
    for _ in 0..100 {
        if w.tick().setpoint.is_some() {
            with_setpoint += 1;
        }
    }
    let c1 = w.exec.counters();
    assert_eq!(c1.replans - c0.replans, 20, "100 ticks / 5");
    assert_eq!(with_setpoint, 100);
    assert!(
        w.last.expect("setpoint").v_enu_mps.x > 1.0,
        "moving along +x"
    );
}

#[test]
fn a_replan_over_budget_leaves_the_previous_trajectory_in_force() {
    let mut w = World::following();
    // what the current trajectory says for the next 30 ticks, were nothing replanned
    let before = w.exec.counters();
    w.burn_ms.store(50, Ordering::Relaxed); // every replan would take 50 ms > 5 ms budget
    let mut outs = Vec::new();
    for _ in 0..30 {
        outs.push(w.tick());
    }
    let after = w.exec.counters();
    assert_eq!(after.deadline_misses - before.deadline_misses, 6);
    assert_eq!(
        after.replans_accepted, before.replans_accepted,
        "nothing swapped in"
    );
    assert!(outs
        .iter()
        .filter_map(|o| o.replan)
        .all(|r| r.result == PlanResult::OverBudget && r.duration_ns > 5_000_000));
    // the setpoints keep following the old trajectory: smooth, still moving forward
    let xs: Vec<f64> = outs
        .iter()
        .map(|o| o.setpoint.expect("still commanding").p_enu_m.x)
        .collect();
    assert!(
        xs.windows(2).all(|p| p[1] > p[0]),
        "continues along the previous trajectory: {xs:?}"
    );
    assert!(
        outs.iter()
            .all(|o| o.failsafe.mode == FailsafeMode::Nominal),
        "a miss alone is no failure"
    );
    // budgets keep missing: after planner_stale (0.5 s) the failsafe brakes
    for _ in 0..40 {
        w.tick();
    }
    assert_eq!(w.exec.failsafe_mode(), FailsafeMode::BrakeTrajectory);
    w.burn_ms.store(0, Ordering::Relaxed);
}

#[test]
fn a_failed_replan_brakes_to_a_stop() {
    let mut w = World::following();
    let v0 = w.last.expect("moving").v_enu_mps.norm();
    assert!(v0 > 1.0);
    w.fail.store(1, Ordering::Relaxed);
    let mut speeds = Vec::new();
    for _ in 0..150 {
        let o = w.tick();
        speeds.push(o.setpoint.expect("braking still commands").v_enu_mps.norm());
    }
    assert!(w.exec.counters().replans_failed >= 1);
    assert_eq!(w.exec.failsafe_mode(), FailsafeMode::BrakeTrajectory);
    assert!(speeds.last().copied().unwrap_or(1.0) < 1e-9, "came to rest");
    // decelerates at a_max (3 m/s^2): at most ~v0/3 s + a few ticks
    let stopped_at = speeds.iter().position(|v| *v < 1e-9).expect("stops");
    assert!(
        (stopped_at as f64) * 0.01 <= v0 / 3.0 + 0.1,
        "{stopped_at} ticks from {v0} m/s"
    );
}

#[test]
fn stale_odometry_brakes_and_holds_offboard_loss_and_link_loss_stop_commanding() {
    let mut w = World::following();
    w.odometry = false;
    let mut last = None;
    for _ in 0..100 {
        last = w.tick().setpoint;
    }
    assert_eq!(w.exec.failsafe_mode(), FailsafeMode::BrakeAndHold);
    let s = last.expect("brake and hold commands");
    assert!(s.v_enu_mps.norm() < 1e-9, "held");

    let mut w = World::following();
    w.offboard = OffboardState::Lost;
    let o = w.tick();
    assert_eq!(o.failsafe.mode, FailsafeMode::StopCommanding);
    assert!(o.setpoint.is_none());

    let mut w = World::following();
    w.link = false;
    let mut o = w.tick();
    for _ in 0..60 {
        o = w.tick();
    }
    assert_eq!(o.failsafe.mode, FailsafeMode::HoldState);
    assert!(o.setpoint.is_none());
    assert!(w.exec.counters().ticks_not_commanding > 0);
}

#[test]
fn a_new_polyline_is_used_within_one_replan_period() {
    let mut w = World::following();
    for offset in 0..5 {
        // offer at every phase of the replan cadence
        for _ in 0..offset {
            w.tick();
        }
        let seq = 10 + offset;
        let y = offset as f64 + 1.0;
        let p = w.p;
        w.offer(&[p, Vec3::new(p.x + 50.0, y, 2.0)], seq);
        let mut used_after = None;
        for k in 1..=5 {
            let o = w.tick();
            if let Some(r) = o.replan {
                if r.reference_seq == seq && r.result == PlanResult::Accepted {
                    used_after = Some(k);
                    break;
                }
            }
        }
        let k = used_after.expect("used within 5 ticks = one replan period");
        assert_eq!(k, 1, "planned along at the very next tick");
        assert_eq!(w.exec.reference().expect("reference").seq, seq);
    }
}
