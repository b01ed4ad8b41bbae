//! The tick core: the one piece of code that turns (vehicle state, reference, map, operator
//! commands) into a planned trajectory and setpoints, and the link side that turns those
//! setpoints into MAVLink. Both drivers run exactly this code:
//! - the lockstep simulator ([`crate::stack::Stack`], `imagineuav sim`, the fault suite) calls
//!   [`LinkCore::poll`], [`LoopCore::tick`] and [`LinkCore::forward`] one after the other on one
//!   thread against a simulated clock;
//! - the threaded `fly` runtime ([`crate::fly`]) runs [`LoopCore::tick`] on the `planner` thread
//!   at its deadlines and [`LinkCore`] on the `link` thread every millisecond, the two joined by
//!   latest-value slots ([`LinkView`] one way, [`LoopOut`] the other).
//!
//! ## The loop side, one tick ([`LoopCore::tick`])
//! operator requests (signal stop, control socket) -> newest reference from the mailbox
//! (anchored at the mission-start pose when its frame says so) -> newest map ->
//! [`crate::executive::Executive::tick`] -> latency histograms -> flight-log records ->
//! the `status` snapshot. No allocation in steady state (`realtime/tests/alloc_steady.rs`,
//! `tests/tests/fly_alloc.rs`).
//!
//! ## The link side ([`LinkCore`])
//! `poll`: MAVLink in, the autopilot's lifecycle ([`Autopilot`]: waiting, found, lost), the
//! OFFBOARD protocol and its commands. `forward`: the loop's land request, its newest setpoint
//! (once, never one made up), the heartbeat with the loop's health (CRITICAL when the loop
//! stalled for 5 periods or a failsafe holds).

use crate::clock::Clock;
use crate::config::Config;
use crate::control::{ControlCommand, ControlInbox};
use crate::executive::backend::{PlanResult, PlannerBackend, WaypointFollower};
use crate::executive::motion::MotionSample;
use crate::executive::{
    ExecCommand, ExecCounters, Executive, ReplanReport, TickInputs, TickOutput,
};
use crate::failsafe::FailsafeMode;
use crate::mission::{MissionParams, Phase};
use crate::params;
use crate::reference::{Reference, ReferenceFrame, ReferenceMailbox};
use crate::slot::LatestSlot;
use crate::stats::{LatencyStats, Stage};
use crate::status::{Autopilot, StatusSnapshot};
use crate::ulog::logger::LogSink;
use planner::{DistanceField, PlannerError, Vec3};
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;

mod link;
mod wire;
pub use link::{LinkCore, LinkTotals};
pub use wire::{health_of, offboard_state_of, setpoint_of, snapshot_of, LinkView, LoopOut};

/// The executive with either backend (the ablation differs in the planner only).
pub enum AnyExecutive {
    /// The B-spline planner.
    Planner(Box<Executive<PlannerBackend>>),
    /// The `--no-planner` ablation: straight along the reference.
    NoPlanner(Box<Executive<WaypointFollower>>),
}

macro_rules! with_exec {
    ($e:expr, $x:ident => $body:expr) => {
        match $e {
            AnyExecutive::Planner($x) => $body,
            AnyExecutive::NoPlanner($x) => $body,
        }
    };
}

impl AnyExecutive {
    /// The executive for `cfg` (the planner, or the waypoint follower with `no_planner`).
    ///
    /// # Errors
    /// The planner refused its parameters.
    pub fn build(
        cfg: &Config,
        no_planner: bool,
        mission: MissionParams,
        clock: Arc<dyn Clock>,
        now_ns: u64,
    ) -> Result<AnyExecutive, PlannerError> {
        let ep = params::executive_params(cfg, mission);
        let fs = params::failsafe_config(cfg);
        Ok(if no_planner {
            let wf = WaypointFollower {
                v_max_mps: cfg.planner.v_max_mps,
                a_max_mps2: cfg.planner.a_max_mps2,
            };
            AnyExecutive::NoPlanner(Box::new(Executive::new(ep, fs, wf, clock, now_ns)))
        } else {
            let planner = planner::Planner::new(params::planner_params(cfg))?;
            AnyExecutive::Planner(Box::new(Executive::new(
                ep,
                fs,
                PlannerBackend::new(planner),
                clock,
                now_ns,
            )))
        })
    }
    fn tick<F: DistanceField>(&mut self, now_ns: u64, i: &TickInputs<'_, F>) -> TickOutput {
        with_exec!(self, e => e.tick(now_ns, i))
    }
    fn offer_reference(&mut self, r: &Reference, now_ns: u64) {
        with_exec!(self, e => e.offer_reference(r, now_ns))
    }
    fn hold(&mut self, now_ns: u64) {
        with_exec!(self, e => e.request_hold(now_ns))
    }
    fn set_deadline_clock(&mut self, clock: Arc<dyn Clock>) {
        with_exec!(self, e => e.set_deadline_clock(clock))
    }
    /// Counters since start-up.
    pub fn counters(&self) -> ExecCounters {
        with_exec!(self, e => e.counters())
    }
    /// The accepted planned trajectory in force (start ns, control points, knot span s).
    pub fn active_spline(&self) -> Option<(u64, &[Vec3], f64)> {
        with_exec!(self, e => e.active_spline())
    }
    /// The reference in force.
    pub fn reference(&self) -> Option<&Reference> {
        with_exec!(self, e => e.reference())
    }
    /// The mission phase.
    pub fn phase(&self) -> Phase {
        with_exec!(self, e => e.phase())
    }
    /// The failsafe mode.
    pub fn failsafe_mode(&self) -> FailsafeMode {
        with_exec!(self, e => e.failsafe_mode())
    }
    /// Tick period, ns.
    pub fn tick_period_ns(&self) -> u64 {
        with_exec!(self, e => e.params().tick_period_ns)
    }
}

/// What the operator asked of the loop outside the control socket (a signal's stop action).
/// Lock-free; set by any thread, taken by the loop.
#[derive(Debug, Default)]
pub struct OperatorRequests {
    /// 0 none, 1 land, 2 hold.
    stop: AtomicU8,
}

/// What the first signal in the air commands (`[failsafe] on_signal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StopAction {
    /// Land where the vehicle is (PX4 NAV_LAND), then wait for disarm.
    #[default]
    Land,
    /// Hold where the vehicle is until told otherwise (control `land`) or PX4 takes over.
    Hold,
}

impl StopAction {
    /// `failsafe.on_signal` (absent: land).
    pub fn from_config(cfg: &Config) -> StopAction {
        match cfg.failsafe.on_signal {
            Some(crate::config::OnSignal::Hold) => StopAction::Hold,
            _ => StopAction::Land,
        }
    }

    /// The config name.
    pub fn name(self) -> &'static str {
        match self {
            StopAction::Land => "land",
            StopAction::Hold => "hold",
        }
    }
}

impl OperatorRequests {
    /// Asks the loop to take `action` at its next tick.
    pub fn request(&self, action: StopAction) {
        let v = match action {
            StopAction::Land => 1,
            StopAction::Hold => 2,
        };
        self.stop.store(v, Ordering::Release);
    }
    fn take(&self) -> Option<StopAction> {
        match self.stop.swap(0, Ordering::AcqRel) {
            1 => Some(StopAction::Land),
            2 => Some(StopAction::Hold),
            _ => None,
        }
    }
}

/// Where the inference heartbeat comes from.
pub enum Heartbeat {
    /// Recorded references: always alive.
    Always,
    /// A producer stores its beat here (ns on the loop's clock, 0 = never).
    Atomic(Arc<AtomicU64>),
    /// The inference worker's counters.
    Worker(Arc<inference::worker::WorkerStats>),
}

/// The loop side's connections (all optional but the mailbox).
pub struct LoopWiring {
    /// Where references arrive.
    pub mailbox: Arc<ReferenceMailbox>,
    /// The inference heartbeat.
    pub heartbeat: Heartbeat,
    /// The control socket's command queue.
    pub inbox: Option<ControlInbox>,
    /// Instructions to the imagination thread (`None`: no inference worker; `instruct` is
    /// refused).
    pub instruct_tx: Option<crossbeam::channel::Sender<(u64, String)>>,
    /// Id of the instruction last submitted for imagination (written by the imagination thread).
    pub instruction_id: Arc<AtomicU64>,
    /// Signal stop requests.
    pub operator: Arc<OperatorRequests>,
    /// The flight log.
    pub sink: Option<LogSink>,
    /// The `status` snapshot the control socket answers from.
    pub status: Option<Arc<LatestSlot<StatusSnapshot>>>,
    /// A tick woken later than this after its deadline counts as a deadline miss, ns.
    pub deadline_slack_ns: u64,
}

impl LoopWiring {
    /// A mailbox and nothing else (references always alive).
    pub fn minimal() -> LoopWiring {
        LoopWiring {
            mailbox: Arc::new(ReferenceMailbox::new()),
            heartbeat: Heartbeat::Always,
            inbox: None,
            instruct_tx: None,
            instruction_id: Arc::new(AtomicU64::new(0)),
            operator: Arc::new(OperatorRequests::default()),
            sink: None,
            status: None,
            deadline_slack_ns: 200_000,
        }
    }
}

/// The loop side; see the module doc.
pub struct LoopCore {
    exec: AnyExecutive,
    timing_clock: Arc<dyn Clock>,
    w: LoopWiring,
    setpoint_every: u32,
    reference_seen: u64,
    reference_buf: Reference,
    /// A reference in the mission-start frame waits here until the anchor is known.
    awaiting_anchor: bool,
    anchor: Option<(Vec3, f64)>,
    pending_use: Option<(u64, u64)>,
    land_requested: bool,
    land_seq: u64,
    hold_seq: u64,
    tick_seq: u64,
    lateness_misses: u64,
    logged_reference_seq: Option<u64>,
    last_state_stamp: u64,
    last_out: Option<TickOutput>,
    last_replan: Option<ReplanReport>,
    last_setpoint: Option<MotionSample>,
    last_view: LinkView,
    latency: LatencyStats,
}

impl LoopCore {
    /// The loop side around `exec`; `timing_clock` times the ticks (and the executive's replan
    /// budget is on the clock it was built with).
    pub fn new(
        cfg: &Config,
        exec: AnyExecutive,
        timing_clock: Arc<dyn Clock>,
        w: LoopWiring,
    ) -> Self {
        LoopCore {
            exec,
            timing_clock,
            w,
            setpoint_every: params::setpoint_every_ticks(cfg),
            reference_seen: 0,
            reference_buf: Reference::placeholder(),
            awaiting_anchor: false,
            anchor: None,
            pending_use: None,
            land_requested: false,
            land_seq: 0,
            hold_seq: 0,
            tick_seq: 0,
            lateness_misses: 0,
            logged_reference_seq: None,
            last_state_stamp: 0,
            last_out: None,
            last_replan: None,
            last_setpoint: None,
            last_view: LinkView::default(),
            latency: LatencyStats::new(),
        }
    }

    /// Replaces the clock that bounds replans and times ticks.
    pub fn set_timing_clock(&mut self, clock: Arc<dyn Clock>) {
        self.exec.set_deadline_clock(clock.clone());
        self.timing_clock = clock;
    }

    /// Writes the flight-log records of each tick into `sink`.
    pub fn set_sink(&mut self, sink: Option<LogSink>) {
        self.w.sink = sink;
    }

    /// Publishes `status` into `slot` and takes commands from `inbox`.
    pub fn set_control(
        &mut self,
        slot: Option<Arc<LatestSlot<StatusSnapshot>>>,
        inbox: Option<ControlInbox>,
    ) {
        self.w.status = slot;
        self.w.inbox = inbox;
    }

    /// The reference mailbox.
    pub fn mailbox(&self) -> &Arc<ReferenceMailbox> {
        &self.w.mailbox
    }

    /// The executive.
    pub fn exec(&self) -> &AnyExecutive {
        &self.exec
    }

    /// The signal-stop requests.
    pub fn operator(&self) -> &Arc<OperatorRequests> {
        &self.w.operator
    }

    /// The last tick's output.
    pub fn last_output(&self) -> Option<&TickOutput> {
        self.last_out.as_ref()
    }

    /// The last replan.
    pub fn last_replan(&self) -> Option<ReplanReport> {
        self.last_replan
    }

    /// The last setpoint produced.
    pub fn last_setpoint(&self) -> Option<MotionSample> {
        self.last_setpoint
    }

    /// Ticks woken later than the slack after their deadline.
    pub fn lateness_misses(&self) -> u64 {
        self.lateness_misses
    }

    /// The histograms so far.
    pub fn latency(&self) -> &LatencyStats {
        &self.latency
    }

    /// Ends the loop: the histograms.
    pub fn into_latency(self) -> LatencyStats {
        self.latency
    }

    /// Requests a landing at the next tick.
    pub fn request_land(&mut self) {
        self.land_requested = true;
    }

    /// The mission-start pose references in [`ReferenceFrame::MissionStart`] are anchored at
    /// (position ENU m, yaw ENU rad), once known.
    pub fn anchor(&self) -> Option<(Vec3, f64)> {
        self.anchor
    }

    fn commands(&mut self, now_ns: u64) {
        if let Some(a) = self.w.operator.take() {
            match a {
                StopAction::Land => self.land_requested = true,
                StopAction::Hold => {
                    self.exec.hold(now_ns);
                    self.hold_seq += 1;
                }
            }
        }
        let Some(cmd) = self.w.inbox.as_ref().and_then(ControlInbox::try_recv) else {
            return;
        };
        match cmd {
            ControlCommand::Land => self.land_requested = true,
            ControlCommand::Hold => {
                self.exec.hold(now_ns);
                self.hold_seq += 1;
            }
            ControlCommand::Instruct { id, text } => match &self.w.instruct_tx {
                // hands the text on without waiting; a full queue drops it (logged)
                Some(tx) => {
                    if tx.try_send((id, text)).is_err() {
                        tracing::warn!(id, "instruction dropped: imagination busy");
                    } else {
                        tracing::info!(id, "instruction accepted");
                    }
                }
                None => tracing::warn!(
                    id,
                    "instruction ignored: no inference worker ([inference] enabled = false)"
                ),
            },
        }
    }

    /// Takes the newest reference; one in the mission-start frame waits for the anchor (the
    /// vehicle's pose on the ground once the autopilot is found) and is then moved onto it.
    fn references(&mut self, now_ns: u64, view: &LinkView) {
        if self
            .w
            .mailbox
            .take_newer(&mut self.reference_seen, &mut self.reference_buf)
        {
            self.awaiting_anchor = self.reference_buf.frame == ReferenceFrame::MissionStart;
            if !self.awaiting_anchor {
                self.offer(now_ns);
            }
        }
        if self.anchor.is_none() && view.autopilot == Autopilot::Found {
            if let Some(s) = view.snapshot {
                self.anchor = Some((s.p_enu_m, s.yaw_enu_rad));
                tracing::info!(
                    "mission start pose: ({:.2}, {:.2}, {:.2}) m ENU, yaw {:.1} deg",
                    s.p_enu_m.x,
                    s.p_enu_m.y,
                    s.p_enu_m.z,
                    s.yaw_enu_rad.to_degrees()
                );
            }
        }
        if self.awaiting_anchor {
            if let Some((p0, yaw0)) = self.anchor {
                self.reference_buf.anchor_at(p0, yaw0);
                self.awaiting_anchor = false;
                self.offer(now_ns);
            }
        }
    }

    fn offer(&mut self, now_ns: u64) {
        let before = self.exec.counters();
        self.exec.offer_reference(&self.reference_buf, now_ns);
        let after = self.exec.counters();
        let (seq, n) = (self.reference_buf.seq, self.reference_buf.points().len());
        if after.references > before.references {
            if after.references_fenced > before.references_fenced {
                tracing::warn!(seq, "reference cut at the geofence");
            }
            tracing::info!(seq, points = n, "reference accepted");
        } else {
            tracing::warn!(seq, "reference refused: it leaves the geofence at once");
        }
        self.pending_use = Some((self.reference_buf.seq, self.reference_buf.published_ns));
    }

    /// One tick at `now_ns` with the link's newest view and the newest map; `late_ns` is how
    /// late the tick woke after its deadline (threaded loop) or `None` (lockstep).
    pub fn tick<F: DistanceField>(
        &mut self,
        now_ns: u64,
        view: &LinkView,
        field: &F,
        late_ns: Option<u64>,
    ) -> LoopOut {
        let t0 = self.timing_clock.now_ns();
        if let Some(late) = late_ns {
            self.latency.record_ns(Stage::TickLateness, late);
            if late > self.w.deadline_slack_ns {
                self.lateness_misses += 1;
            }
        }
        self.commands(now_ns);
        self.references(now_ns, view);
        let beat = match &self.w.heartbeat {
            Heartbeat::Always => Some(now_ns),
            Heartbeat::Atomic(a) => Some(a.load(Ordering::Acquire)).filter(|&t| t != 0),
            Heartbeat::Worker(w) => {
                Some(w.heartbeat_ns.load(Ordering::Acquire)).filter(|&t| t != 0)
            }
        };
        let inputs = TickInputs {
            state: view.snapshot,
            field,
            link_last_heard_ns: view.link_last_heard_ns,
            offboard: offboard_state_of(view.offboard),
            armed: view.armed,
            landed: view.landed,
            inference_heartbeat_ns: beat,
            land_requested: self.land_requested,
        };
        let before = self.exec.phase();
        let out = self.exec.tick(now_ns, &inputs);
        self.tick_seq += 1;
        if out.command == Some(ExecCommand::Land) {
            self.land_seq += 1;
            self.land_requested = false;
        }
        if out.phase != before {
            tracing::info!("mission {} -> {}", before.name(), out.phase.name());
        }
        if let Some(ev) = out.failsafe.event {
            if ev.to.commands_setpoints() && ev.to <= FailsafeMode::HoverAtReferenceEnd {
                tracing::info!("failsafe {} -> {}", ev.from.name(), ev.to.name());
            } else {
                tracing::warn!("failsafe {} -> {}", ev.from.name(), ev.to.name());
            }
        }
        if let Some(r) = out.replan {
            self.latency.record_ns(Stage::Replan, r.duration_ns);
            if let Some((seq, published)) = self.pending_use {
                if r.reference_seq == seq && r.result == PlanResult::Accepted {
                    self.latency.record_ns(
                        Stage::PolylineArrivalToUse,
                        now_ns.saturating_sub(published),
                    );
                    self.pending_use = None;
                }
            }
            self.last_replan = Some(r);
        }
        if out.setpoint.is_some() {
            self.last_setpoint = out.setpoint;
        }
        self.log(now_ns, view, &out);
        self.last_view = *view;
        self.publish_status(now_ns, view, &out);
        self.last_out = Some(out);
        self.latency
            .record_ns(Stage::Tick, self.timing_clock.now_ns().saturating_sub(t0));
        LoopOut {
            tick_seq: self.tick_seq,
            tick_ns: now_ns,
            setpoint: out.setpoint,
            health: health_of(out.failsafe.mode, out.phase),
            land_seq: self.land_seq,
            phase: out.phase,
        }
    }

    fn log(&mut self, now_ns: u64, view: &LinkView, out: &TickOutput) {
        let Some(sink) = &self.w.sink else { return };
        let ts = now_ns / 1000;
        if let Some(s) = view
            .snapshot
            .filter(|s| s.stamp_ns != self.last_state_stamp)
        {
            self.last_state_stamp = s.stamp_ns;
            crate::ulog::tick::push_vehicle_state(sink, &s);
        }
        if let Some(r) = &out.replan {
            crate::ulog::tick::push_replan_timing(sink, ts, r);
        }
        let sent = self.tick_seq % u64::from(self.setpoint_every) == 0;
        crate::ulog::tick::push_setpoint_and_event(sink, ts, out, sent);
        if let Some(r) = self.exec.reference() {
            if self.logged_reference_seq != Some(r.seq) {
                self.logged_reference_seq = Some(r.seq);
                crate::ulog::tick::push_reference(sink, ts, r.seq as u32, r.points());
            }
        }
        if out.replan.is_some_and(|r| r.result == PlanResult::Accepted) {
            if let Some((t0_ns, cps, dt)) = self.exec.active_spline() {
                let id = self.exec.counters().replans_accepted as u32;
                crate::ulog::tick::push_trajectory(sink, ts, id, t0_ns / 1000, dt, cps);
            }
        }
    }

    /// Distance from the vehicle to the end of the reference in force, m.
    fn distance_to_go_m(&self, view: &LinkView) -> Option<f64> {
        let p = view.snapshot?.p_enu_m;
        self.exec.reference().map(|r| (r.end_enu_m() - p).norm())
    }

    fn publish_status(&self, now_ns: u64, view: &LinkView, out: &TickOutput) {
        let Some(slot) = &self.w.status else { return };
        let c = self.exec.counters();
        slot.publish(StatusSnapshot {
            time_ns: now_ns,
            phase: out.phase,
            mode: out.failsafe.mode,
            offboard: offboard_state_of(view.offboard),
            link_phase: view.offboard,
            autopilot: view.autopilot,
            px4_mode: view.px4_mode,
            armed: view.armed,
            p_enu_m: view
                .snapshot
                .map_or([0.0; 3], |s| [s.p_enu_m.x, s.p_enu_m.y, s.p_enu_m.z]),
            v_enu_mps: view
                .snapshot
                .map_or([0.0; 3], |s| [s.v_enu_mps.x, s.v_enu_mps.y, s.v_enu_mps.z]),
            distance_to_go_m: self.distance_to_go_m(view),
            ticks: c.ticks,
            deadline_misses: self.lateness_misses,
            replans: c.replans,
            budget_misses: c.deadline_misses,
            polylines_received: c.references,
            instruction_id: self.w.instruction_id.load(Ordering::Acquire),
            log_write_failed: self.w.sink.as_ref().is_some_and(LogSink::write_failed),
            imagination_off: self.w.instruct_tx.is_none(),
            land_seq: self.land_seq,
            land_acked_seq: view.land_acked_seq,
            hold_seq: self.hold_seq,
            link: view.stats,
        });
    }

    /// The link view of the last tick.
    pub fn last_view(&self) -> &LinkView {
        &self.last_view
    }
}
