//! The executive: one planner-loop tick — read the latest inputs, run the failsafe machine and
//! the mission, replan every k ticks within a hard budget, sample the active trajectory into a
//! setpoint.
//!
//! ## Overview
//! [`Executive::tick`] is a function of its inputs and of the injected clock (read only to bound
//! a replan: the budget is a [`ClockDeadline`]); it does no I/O, spawns nothing and, after
//! [`Executive::new`], allocates nothing. The two drivers — the threaded `fly` and the lockstep
//! [`crate::stack::Stack`] — read slots, call `tick`, and hand the setpoint to the link.
//!
//! ## Replanning
//! Every `replan_every_ticks` ticks, and on the first tick after a new reference arrived (so a new
//! polyline is used within one replan period), the backend plans into a scratch trajectory with a
//! deadline of `replan_budget_ns` on the injected clock. Only an accepted plan is swapped in; a
//! plan that fails or misses its budget leaves the previous trajectory in force and is counted.
//! A replan starts from the active trajectory's sample at this tick (continuity), or from the
//! measured state when the vehicle is more than `track_reset_m` off it.
//!
//! ## Failsafe overrides (the [`crate::failsafe`] table)
//! | mode | what the executive flies |
//! | --- | --- |
//! | `Nominal`, `KeepLastReference` | the mission (planned trajectory in `Follow`) |
//! | `HoverAtReferenceEnd` | no more replans: the active trajectory runs to its end and holds there (it ends on the reference) |
//! | `Hold` | hold the current position |
//! | `BrakeTrajectory`, `BrakeAndHold` | brake at `a_max` from the last setpoint (or the last known state), then hold |
//! | `StopCommanding`, `HoldState` | no setpoint; everything else frozen |
//!
//! Failsafe modes that concern the reference or the planner apply only while following
//! (`Follow`, `HoverAtEnd`); the take-off and landing lines are flown through them.

pub mod backend;
#[cfg(feature = "bench")]
pub mod bench;
pub mod motion;
mod phases;

use crate::clock::Clock;
use crate::failsafe::{
    Failsafe, FailsafeConfig, FailsafeDecision, FailsafeEvent, FailsafeInputs, FailsafeMode,
    OffboardState, PlannerStatus,
};
use crate::mission::{Mission, MissionFacts, MissionParams, Phase};
use crate::reference::Reference;
use backend::{PlanBackend, PlanResult};
use motion::{BrakeMotion, Motion, MotionSample};
use planner::{Deadline, DistanceField, Vec3};
use std::sync::Arc;

/// Distance to the reference's end below which a plan that already ends there is flown out
/// without replanning, m.
pub const FINAL_APPROACH_M: f64 = 1.0;

/// How far ahead of the last projection the forward-only progress search looks, m.
pub const PROGRESS_WINDOW_M: f64 = 3.0;

/// Arc length (m) of the point of `points` nearest to `p`, searched in
/// `[from, from + window_m]` (`from = None`: the whole polyline, ties to the smallest arc length).
/// Allocation-free.
pub fn project_forward(points: &[Vec3], p: &Vec3, from: Option<f64>, window_m: f64) -> f64 {
    let (lo, hi) = match from {
        Some(f) => (f, f + window_m),
        None => (0.0, f64::INFINITY),
    };
    let mut best = (f64::INFINITY, from.unwrap_or(0.0));
    let mut s0 = 0.0;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let ab = b - a;
        let len = ab.norm();
        let s1 = s0 + len;
        if s1 >= lo && s0 <= hi {
            let t = if len > 1e-12 {
                ((p - a).dot(&ab) / (len * len)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let s = (s0 + t * len).clamp(lo, hi.min(s1));
            let q = a + ab * ((s - s0) / len.max(1e-12)).clamp(0.0, 1.0);
            let d = (q - p).norm();
            // strictly better by a centimetre wins: ties keep the smaller arc length
            if d < best.0 - 0.01 {
                best = (d, s);
            }
        }
        s0 = s1;
    }
    best.1
}

/// Loop parameters of the executive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecutiveParams {
    /// Tick period, ns.
    pub tick_period_ns: u64,
    /// Replan every k ticks (>= 1).
    pub replan_every_ticks: u32,
    /// Hard budget of one replan, ns.
    pub replan_budget_ns: u64,
    /// Speed limit of the mission's own motions, m/s.
    pub v_max_mps: f64,
    /// Acceleration limit of the mission's own motions and of braking, m/s^2.
    pub a_max_mps2: f64,
    /// Replan from the measured state when it is farther than this from the trajectory, m.
    pub track_reset_m: f64,
    /// Yaw follows the horizontal velocity above this speed, m/s (else it is kept).
    pub yaw_follow_speed_mps: f64,
    /// The mission.
    pub mission: MissionParams,
}

/// The vehicle as the loop sees it (world ENU), from the latest-state slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSnapshot {
    /// When the state (odometry) was received, ns on the injected clock.
    pub stamp_ns: u64,
    /// Position, m.
    pub p_enu_m: Vec3,
    /// Velocity, m/s.
    pub v_enu_mps: Vec3,
    /// Yaw, rad.
    pub yaw_enu_rad: f64,
}

/// One tick's inputs, read by the driver from slots (no lock held by another thread).
#[derive(Debug, Clone, Copy)]
pub struct TickInputs<'a, F> {
    /// Latest vehicle state (`None`: never received).
    pub state: Option<VehicleSnapshot>,
    /// The distance field to plan in (the latest map).
    pub field: &'a F,
    /// Last time anything was heard from PX4.
    pub link_last_heard_ns: Option<u64>,
    /// PX4's OFFBOARD state as the link sees it.
    pub offboard: OffboardState,
    /// The vehicle is armed.
    pub armed: bool,
    /// The vehicle reports being on the ground.
    pub landed: bool,
    /// Last heartbeat of the inference thread (or of the recorded-reference source).
    pub inference_heartbeat_ns: Option<u64>,
    /// Land requested (control interface, end of mission).
    pub land_requested: bool,
}

/// A command the executive asks the link to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecCommand {
    /// Land here (MAV_CMD_NAV_LAND).
    Land,
}

/// What one tick produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// The setpoint to send (`None`: do not command this tick).
    pub setpoint: Option<MotionSample>,
    /// A command to send once.
    pub command: Option<ExecCommand>,
    /// The mission phase after this tick.
    pub phase: Phase,
    /// The failsafe decision of this tick.
    pub failsafe: FailsafeDecision,
    /// The replan of this tick, if one ran.
    pub replan: Option<ReplanReport>,
    /// The mission changed phase this tick.
    pub phase_changed: bool,
}

/// One replan attempt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplanReport {
    /// How it ended.
    pub result: PlanResult,
    /// How long it took on the injected clock, ns.
    pub duration_ns: u64,
    /// Sequence of the reference it planned along.
    pub reference_seq: u64,
}

/// Counters since start-up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExecCounters {
    /// Ticks run.
    pub ticks: u64,
    /// Replans attempted.
    pub replans: u64,
    /// Replans accepted (swapped in).
    pub replans_accepted: u64,
    /// Replans that missed their budget (previous trajectory kept).
    pub deadline_misses: u64,
    /// Replans that failed (previous trajectory kept).
    pub replans_failed: u64,
    /// References taken in.
    pub references: u64,
    /// References cut at the geofence (or refused: their first point was outside it).
    pub references_fenced: u64,
    /// Ticks that sent no setpoint.
    pub ticks_not_commanding: u64,
    /// Failsafe mode changes.
    pub failsafe_events: u64,
}

/// A deadline on the injected clock: expired once `now_ns() > start + budget`.
pub struct ClockDeadline<'a> {
    clock: &'a dyn Clock,
    expires_ns: u64,
}

impl<'a> ClockDeadline<'a> {
    /// A deadline `budget_ns` after `start_ns` on `clock`.
    pub fn new(clock: &'a dyn Clock, start_ns: u64, budget_ns: u64) -> Self {
        ClockDeadline {
            clock,
            expires_ns: start_ns.saturating_add(budget_ns),
        }
    }
}

impl Deadline for ClockDeadline<'_> {
    fn expired(&mut self) -> bool {
        self.clock.now_ns() > self.expires_ns
    }
}

/// Which trajectory is in force.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Active {
    /// A closed-form motion begun at `t0_ns`.
    Motion { motion: Motion, t0_ns: u64 },
    /// The accepted planned trajectory, begun at `t0_ns`.
    Planned { t0_ns: u64 },
}

/// The executive; see the module doc.
pub struct Executive<B: PlanBackend> {
    params: ExecutiveParams,
    clock: Arc<dyn Clock>,
    backend: B,
    active_traj: B::Trajectory,
    scratch_traj: B::Trajectory,
    active: Option<Active>,
    failsafe: Failsafe,
    mission: Mission,
    reference: Reference,
    reference_received_ns: Option<u64>,
    reference_new: bool,
    reference_seq_at_hover: u64,
    /// Arc length (m) of the vehicle's forward-only projection on the reference.
    progress_m: f64,
    /// The projection restarts (global, ties to the start) at the next tick.
    progress_reset: bool,
    planner_status: PlannerStatus,
    last_plan_ok_ns: Option<u64>,
    last_setpoint: Option<MotionSample>,
    yaw_enu_rad: f64,
    start_p_enu_m: Option<Vec3>,
    land_sent: bool,
    held: bool,
    planning: bool,
    counters: ExecCounters,
}

fn secs(dt_ns: u64) -> f64 {
    dt_ns as f64 * 1e-9
}

impl<B: PlanBackend> Executive<B> {
    /// An executive at `now_ns` with `backend`, the failsafe thresholds `failsafe` and the
    /// injected clock (read only to bound replans). Allocates its trajectory buffers here.
    pub fn new(
        params: ExecutiveParams,
        failsafe: FailsafeConfig,
        backend: B,
        clock: Arc<dyn Clock>,
        now_ns: u64,
    ) -> Executive<B> {
        let active_traj = backend.new_trajectory();
        let scratch_traj = backend.new_trajectory();
        Executive {
            params: ExecutiveParams {
                replan_every_ticks: params.replan_every_ticks.max(1),
                ..params
            },
            clock,
            backend,
            active_traj,
            scratch_traj,
            active: None,
            failsafe: Failsafe::new(failsafe, FailsafeMode::HoverAtReferenceEnd, now_ns),
            mission: Mission::new(params.mission),
            reference: Reference::placeholder(),
            reference_received_ns: None,
            reference_new: false,
            reference_seq_at_hover: 0,
            progress_m: 0.0,
            progress_reset: true,
            planner_status: PlannerStatus::Ok,
            last_plan_ok_ns: None,
            last_setpoint: None,
            yaw_enu_rad: 0.0,
            start_p_enu_m: None,
            land_sent: false,
            held: false,
            planning: false,
            counters: ExecCounters::default(),
        }
    }

    /// Replaces the clock that bounds replans (and times them).
    pub fn set_deadline_clock(&mut self, clock: Arc<dyn Clock>) {
        self.clock = clock;
    }

    /// Takes in a new reference (the driver copies it out of the mailbox); it is planned along
    /// at the next tick. The geofence (`MissionParams::fence_*`: ceiling, floor and radius
    /// around the start position, or the origin before take-off) cuts it before its first point
    /// outside; one left with fewer than two points (it starts outside, or leaves the fence at
    /// once) is refused and the reference in force stays — a single point would end the
    /// mission. Both are counted in `references_fenced`. The landing (the `Landing` phase's
    /// line to the start altitude and PX4's LAND) is not a reference and is not cut.
    pub fn offer_reference(&mut self, reference: &Reference, now_ns: u64) {
        let m = &self.params.mission;
        let home = self.start_p_enu_m.unwrap_or_else(Vec3::zeros);
        let inside = |p: &Vec3| {
            let h = p.z - home.z;
            h <= m.fence_max_altitude_m
                && h >= m.fence_min_altitude_m
                && (p.xy() - home.xy()).norm() <= m.fence_radius_m
        };
        let pts = reference.points();
        let n = pts.iter().take_while(|p| inside(p)).count();
        if n < pts.len() {
            self.counters.references_fenced += 1;
        }
        if n < 2 {
            return;
        }
        self.reference = *reference;
        self.reference.truncate(n);
        self.reference_received_ns = Some(now_ns);
        self.progress_reset = true;
        self.reference_new = true;
        self.held = false;
        self.counters.references += 1;
    }

    /// Holds the current position (operator request) until the next reference is offered: no
    /// more replans along the current one.
    pub fn request_hold(&mut self, now_ns: u64) {
        self.held = true;
        self.hold_here(None, now_ns);
    }

    /// The reference in force (`None` before the first).
    pub fn reference(&self) -> Option<&Reference> {
        self.reference_received_ns.map(|_| &self.reference)
    }

    /// The mission phase.
    pub fn phase(&self) -> Phase {
        self.mission.phase()
    }

    /// The failsafe mode.
    pub fn failsafe_mode(&self) -> FailsafeMode {
        self.failsafe.mode()
    }

    /// Counters since start-up.
    pub fn counters(&self) -> ExecCounters {
        self.counters
    }

    /// The parameters.
    pub fn params(&self) -> &ExecutiveParams {
        &self.params
    }

    /// The take-off position (set when the take-off began).
    pub fn start_position(&self) -> Option<Vec3> {
        self.start_p_enu_m
    }

    /// The accepted planned trajectory in force, for the flight log: (start on the executive
    /// clock ns, control points ENU m, knot span s). `None` while a closed-form motion (take-off,
    /// brake, hold) is active or when the backend's trajectories are not B-splines.
    pub fn active_spline(&self) -> Option<(u64, &[Vec3], f64)> {
        match self.active? {
            Active::Planned { t0_ns } => self
                .backend
                .spline(&self.active_traj)
                .map(|(cps, dt)| (t0_ns, cps, dt)),
            Active::Motion { .. } => None,
        }
    }

    fn sample_active(&self, now_ns: u64) -> Option<MotionSample> {
        match self.active? {
            Active::Motion { motion, t0_ns } => {
                Some(motion.sample(secs(now_ns.saturating_sub(t0_ns))))
            }
            Active::Planned { t0_ns } => Some(
                self.backend
                    .sample(&self.active_traj, secs(now_ns.saturating_sub(t0_ns))),
            ),
        }
    }

    fn active_done(&self, now_ns: u64) -> bool {
        match self.active {
            None => true,
            Some(Active::Motion { motion, t0_ns }) => {
                secs(now_ns.saturating_sub(t0_ns)) >= motion.duration_s()
            }
            Some(Active::Planned { t0_ns }) => {
                secs(now_ns.saturating_sub(t0_ns)) >= self.backend.duration_s(&self.active_traj)
            }
        }
    }

    /// The active plan already ends on the reference's end and the vehicle is close to it:
    /// replanning stops so that the trajectory can finish (otherwise every replan restarts a
    /// fresh trajectory and `Follow` never sees it done).
    fn final_approach(&self, p_now: Option<Vec3>) -> bool {
        let (Some(p), Some(Active::Planned { .. })) = (p_now, self.active) else {
            return false;
        };
        let end = self.reference.end_enu_m();
        let tol = self.params.mission.arrive_tolerance_m;
        let traj_end = self
            .backend
            .sample(
                &self.active_traj,
                self.backend.duration_s(&self.active_traj),
            )
            .p_enu_m;
        (traj_end - end).norm() <= tol && (p - end).norm() <= FINAL_APPROACH_M
    }

    fn set_motion(&mut self, motion: Motion, now_ns: u64) {
        self.active = Some(Active::Motion {
            motion,
            t0_ns: now_ns,
        });
    }

    fn hold_here(&mut self, state: Option<&VehicleSnapshot>, now_ns: u64) {
        let p = self
            .last_setpoint
            .map(|s| s.p_enu_m)
            .or(state.map(|s| s.p_enu_m));
        if let Some(p) = p {
            self.set_motion(
                Motion::Hold(MotionSample::at_rest(p, self.yaw_enu_rad)),
                now_ns,
            );
        }
    }

    fn brake(&mut self, state: Option<&VehicleSnapshot>, now_ns: u64) {
        let from = self
            .last_setpoint
            .map(|s| (s.p_enu_m, s.v_enu_mps))
            .or(state.map(|s| (s.p_enu_m, s.v_enu_mps)));
        if let Some((p, v)) = from {
            let b = BrakeMotion::new(p, v, self.params.a_max_mps2, self.yaw_enu_rad);
            self.set_motion(Motion::Brake(b), now_ns);
        }
    }

    fn takeoff_top(&self) -> Option<Vec3> {
        self.start_p_enu_m
            .map(|p| p + Vec3::new(0.0, 0.0, self.params.mission.takeoff_altitude_m))
    }

    /// Runs one tick at `now_ns`; see the module doc.
    pub fn tick<F: DistanceField>(
        &mut self,
        now_ns: u64,
        inputs: &TickInputs<'_, F>,
    ) -> TickOutput {
        self.counters.ticks += 1;
        let state = inputs.state.as_ref();
        let p_now = state.map(|s| s.p_enu_m);

        // 0. progress along the reference (a closed loop starts at its own end: only progress
        //    near the end counts as arriving there)
        let following = matches!(self.mission.phase(), Phase::Follow | Phase::HoverAtEnd);
        if let (Some(p), true) = (p_now, following && self.reference_received_ns.is_some()) {
            let from = if self.progress_reset {
                None
            } else {
                Some(self.progress_m)
            };
            self.progress_m = project_forward(self.reference.points(), &p, from, PROGRESS_WINDOW_M);
            self.progress_reset = false;
        }
        let near_end =
            !self.progress_reset && self.progress_m >= self.reference.length_m() - FINAL_APPROACH_M;

        // 1. the failsafe machine
        let reference_exhausted = following
            && near_end
            && self.reference_received_ns.is_some()
            && self.active_done(now_ns)
            && p_now.is_some_and(|p| {
                (p - self.reference.end_enu_m()).norm() <= self.params.mission.arrive_tolerance_m
            });
        let fs_in = FailsafeInputs {
            now_ns,
            link_last_heard_ns: inputs.link_last_heard_ns,
            offboard: inputs.offboard,
            last_odometry_ns: state.map(|s| s.stamp_ns),
            // the planner can only be stale or failed while the executive is planning
            planner: if self.planning {
                self.planner_status
            } else {
                PlannerStatus::Ok
            },
            last_plan_ok_ns: if self.planning {
                self.last_plan_ok_ns
            } else {
                None
            },
            reference_received_ns: self.reference_received_ns,
            reference_exhausted,
            inference_heartbeat_ns: inputs.inference_heartbeat_ns,
        };
        let decision = self.failsafe.step(&fs_in);
        if decision.event.is_some() {
            self.counters.failsafe_events += 1;
        }
        let mode = decision.mode;

        // 2. the mission
        let target = match self.mission.phase() {
            Phase::Takeoff => self.takeoff_top(),
            Phase::Follow if near_end => self
                .reference_received_ns
                .map(|_| self.reference.end_enu_m()),
            _ => None,
        };
        let facts = MissionFacts {
            now_ns,
            offboard_active: inputs.offboard == OffboardState::Active,
            armed: inputs.armed,
            landed: inputs.landed,
            trajectory_done: self.active_done(now_ns),
            distance_to_target_m: target.zip(p_now).map(|(t, p)| (t - p).norm()),
            new_reference: self.reference_received_ns.is_some()
                && self.reference.seq != self.reference_seq_at_hover,
            land_requested: inputs.land_requested,
        };
        let frozen = !mode.commands_setpoints();
        let transition = if frozen {
            // no setpoints: only the end of the mission (PX4 left OFFBOARD) is taken
            self.mission
                .stop_if_offboard_lost(&facts)
                .then_some(Phase::Stopped)
        } else {
            self.mission.update(&facts)
        };
        let mut command = None;
        if let Some(phase) = transition {
            self.enter_phase(phase, state, now_ns);
            if phase == Phase::Landing && !self.land_sent {
                self.land_sent = true;
                command = Some(ExecCommand::Land);
            }
        }

        // 3. failsafe overrides, on the tick the mode changed
        let phase = self.mission.phase();
        let guarded = matches!(
            phase,
            Phase::Follow | Phase::HoverAtEnd | Phase::WaitingOffboard
        );
        if let Some(FailsafeEvent { to, .. }) = decision.event {
            match to {
                FailsafeMode::BrakeAndHold => self.brake(state, now_ns),
                FailsafeMode::BrakeTrajectory if guarded => self.brake(state, now_ns),
                FailsafeMode::Hold if guarded => self.hold_here(state, now_ns),
                _ => {}
            }
        }
        if self.active.is_none() && !frozen {
            // nothing to fly yet (first state, prestream): hold where the vehicle is
            self.hold_here(state, now_ns);
        }

        // 4. replan
        let mut replan = None;
        let may_plan = phase == Phase::Follow
            && !self.held
            && !(near_end && self.final_approach(p_now))
            && matches!(
                mode,
                FailsafeMode::Nominal | FailsafeMode::KeepLastReference
            )
            && self.reference_received_ns.is_some();
        let due = self.counters.ticks % u64::from(self.params.replan_every_ticks) == 0
            || self.reference_new;
        if may_plan && !self.planning {
            // planning (re)starts: the stale clock starts now
            self.last_plan_ok_ns = Some(now_ns);
            self.planner_status = PlannerStatus::Ok;
        }
        self.planning = may_plan;
        if may_plan && due {
            replan = Some(self.replan(now_ns, state, inputs.field));
        }

        // 5. sample
        let setpoint = if frozen {
            None
        } else {
            self.sample_active(now_ns)
                .filter(MotionSample::is_finite)
                .map(|mut s| {
                    let vh = (s.v_enu_mps.x * s.v_enu_mps.x + s.v_enu_mps.y * s.v_enu_mps.y).sqrt();
                    if matches!(self.active, Some(Active::Planned { .. })) {
                        if vh > self.params.yaw_follow_speed_mps {
                            self.yaw_enu_rad = s.v_enu_mps.y.atan2(s.v_enu_mps.x);
                        }
                        s.yaw_enu_rad = self.yaw_enu_rad;
                    }
                    s
                })
        };
        if setpoint.is_some() {
            self.last_setpoint = setpoint;
        } else {
            self.counters.ticks_not_commanding += 1;
        }
        TickOutput {
            setpoint,
            command,
            phase: self.mission.phase(),
            failsafe: decision,
            replan,
            phase_changed: transition.is_some(),
        }
    }
}
