//! The lockstep driver: the whole stack — link, OFFBOARD protocol, mapping, reference mailbox,
//! executive, statistics — stepped by hand on one thread against an injected clock. Used by the
//! HIL simulator (`imagineuav sim`) and by tests; `fly` runs the same components on threads.
//!
//! ## One step
//! `link.poll` -> OFFBOARD state machine (its command, if any, is sent) -> newest reference from
//! the mailbox -> newest map -> [`Executive::tick`] -> setpoint to the link (at
//! `[link].setpoint_rate_hz`) -> heartbeat when due, reporting CRITICAL while a failsafe holds.
//! `step` never advances the clock: the caller does (e.g. `SimClock::advance_ns(tick_period_ns)`).

use crate::clock::Clock;
use crate::config::Config;
use crate::executive::backend::{PlannerBackend, WaypointFollower};
use crate::executive::motion::MotionSample;
use crate::executive::{
    ExecCommand, ExecCounters, Executive, ReplanReport, TickInputs, TickOutput, VehicleSnapshot,
};
use crate::failsafe::{FailsafeMode, OffboardState};
use crate::mapping::{map_channel, MapBuilder, MapView, MappingStats};
use crate::mission::{MissionParams, Phase};
use crate::params;
use crate::reference::{Reference, ReferenceError, ReferenceMailbox};
use crate::stats::{LatencyStats, Stage};
use firmware_io::{
    Health, LandedState, Link, LinkError, LinkStats, Offboard, Setpoint, VehicleState,
};
use planner::map::MapError;
use planner::{DistanceField, PlannerError, Vec3};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Options of a [`Stack`] beyond the deployment file.
#[derive(Debug, Clone, PartialEq)]
pub struct StackOptions {
    /// The paper's ablation: fly straight along the reference waypoints instead of planning.
    pub no_planner: bool,
    /// The mission (take-off altitude, land at the end, ...).
    pub mission: MissionParams,
    /// Replace `[link].url` (e.g. the simulator's port).
    pub link_url: Option<String>,
    /// Watch the inference heartbeat ([`Stack::inference_heartbeat`]); `false` (recorded
    /// references) treats the reference source as always alive.
    pub watch_inference: bool,
    /// Start the OFFBOARD sequence (prestream, mode, arm) on the first step.
    pub autostart: bool,
}

impl Default for StackOptions {
    fn default() -> Self {
        StackOptions {
            no_planner: false,
            mission: MissionParams::default(),
            link_url: None,
            watch_inference: false,
            autostart: true,
        }
    }
}

/// Why a stack could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StackError {
    /// The link could not be configured or opened.
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// The planner refused its parameters.
    #[error("planner: {0}")]
    Planner(#[from] PlannerError),
    /// The map refused its configuration.
    #[error("map: {0}")]
    Map(#[from] MapError),
}

/// Where the stack is (cheap to take every step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackStatus {
    /// Clock time of the last step, ns.
    pub now_ns: u64,
    /// Mission phase.
    pub phase: Phase,
    /// OFFBOARD protocol phase.
    pub offboard: firmware_io::Phase,
    /// Failsafe mode.
    pub failsafe: FailsafeMode,
    /// Executive counters.
    pub counters: ExecCounters,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Commands sent (attempts included).
    pub commands_sent: u64,
    /// Link counters.
    pub link: LinkStats,
    /// Mapping counters.
    pub mapping: MappingStats,
    /// The vehicle as last received (`None` before the first state).
    pub vehicle: Option<VehicleSnapshot>,
    /// The last setpoint produced.
    pub last_setpoint: Option<MotionSample>,
    /// The last replan, if any ran.
    pub last_replan: Option<ReplanReport>,
}

/// What a flight came to: counters and latency histograms.
#[derive(Debug, Clone)]
pub struct FlightSummary {
    /// The status at the end.
    pub status: StackStatus,
    /// Per-stage latency histograms (replan, tick, polyline arrival to use, link round trip,
    /// tick lateness where measured).
    pub latency: LatencyStats,
    /// The flight log's write error, when it had one (the flight went on without the log).
    pub log_error: Option<String>,
}

impl FlightSummary {
    /// A human-readable table of the counters and the histograms.
    pub fn report(&self) -> String {
        let c = &self.status.counters;
        format!(
            "phase {} | offboard {:?} | failsafe {}\nticks {} replans {} accepted {} deadline misses {} failed {} references {} failsafe events {}\nsetpoints sent {} commands sent {}\n{}\n{}{}",
            self.status.phase.name(),
            self.status.offboard,
            self.status.failsafe.name(),
            c.ticks,
            c.replans,
            c.replans_accepted,
            c.deadline_misses,
            c.replans_failed,
            c.references,
            c.failsafe_events,
            self.status.setpoints_sent,
            self.status.commands_sent,
            link_line(&self.status.link),
            self.log_error
                .as_ref()
                .map_or(String::new(), |e| format!("flight log: FAILED: {e}\n")),
            self.latency.table()
        )
    }
}

/// One line of link counters for the summary: what came in, what was dropped and why.
pub fn link_line(l: &LinkStats) -> String {
    format!(
        "link: {} frames in ({} decoded), dropped: {} bad CRC, {} garbage bytes, {} truncated bytes, \
         {} unknown id, {} foreign ids, {} unsigned, {} bad signature, {} replayed, {} from refused \
         senders ({} peer moves); {} frames out, {} not sent",
        l.rx_frames,
        l.decoded,
        l.bad_crc,
        l.garbage_bytes,
        l.truncated_bytes,
        l.unknown_id,
        l.ignored_foreign,
        l.unsigned_rejected,
        l.bad_signature,
        l.replayed,
        l.peer_refused,
        l.peer_moves,
        l.tx_frames,
        l.tx_dropped
    )
}

/// The executive with either backend (the ablation differs in the planner only).
pub(crate) enum AnyExecutive {
    Planner(Box<Executive<PlannerBackend>>),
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
    pub(crate) fn build(
        cfg: &Config,
        opts_no_planner: bool,
        mission: MissionParams,
        clock: Arc<dyn Clock>,
        now_ns: u64,
    ) -> Result<AnyExecutive, StackError> {
        let ep = params::executive_params(cfg, mission);
        let fs = params::failsafe_config(cfg);
        Ok(if opts_no_planner {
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
    pub(crate) fn tick<F: DistanceField>(
        &mut self,
        now_ns: u64,
        i: &TickInputs<'_, F>,
    ) -> TickOutput {
        with_exec!(self, e => e.tick(now_ns, i))
    }
    pub(crate) fn offer_reference(&mut self, r: &Reference, now_ns: u64) {
        with_exec!(self, e => e.offer_reference(r, now_ns))
    }
    pub(crate) fn counters(&self) -> ExecCounters {
        with_exec!(self, e => e.counters())
    }
    pub(crate) fn active_spline(&self) -> Option<(u64, &[Vec3], f64)> {
        with_exec!(self, e => e.active_spline())
    }
    pub(crate) fn reference(&self) -> Option<&Reference> {
        with_exec!(self, e => e.reference())
    }
    pub(crate) fn phase(&self) -> Phase {
        with_exec!(self, e => e.phase())
    }
    pub(crate) fn failsafe_mode(&self) -> FailsafeMode {
        with_exec!(self, e => e.failsafe_mode())
    }
}

/// Operator hold on either executive.
pub(crate) fn exec_hold(e: &mut AnyExecutive, now_ns: u64) {
    with_exec!(e, x => x.request_hold(now_ns))
}

/// The vehicle as the loop sees it, from the link's decoded state: ODOMETRY where PX4 sends it,
/// else LOCAL_POSITION_NED (both already ENU).
pub fn snapshot_of(st: &VehicleState) -> Option<VehicleSnapshot> {
    let k = if st.odometry.rx_ns.is_some() {
        &st.odometry
    } else {
        &st.local_position
    };
    let stamp_ns = k.rx_ns?;
    let yaw_enu_rad = if st.attitude.rx_ns.is_some() {
        st.attitude.q_enu_flu.euler_angles().2
    } else {
        0.0
    };
    Some(VehicleSnapshot {
        stamp_ns,
        p_enu_m: k.p_enu_m,
        v_enu_mps: k.v_enu_mps,
        yaw_enu_rad,
    })
}

/// The failsafe machine's view of the OFFBOARD protocol phase.
pub fn offboard_state_of(p: firmware_io::Phase) -> OffboardState {
    match p {
        firmware_io::Phase::Active => OffboardState::Active,
        // the autopilot is not in our OFFBOARD any more: after a link loss PX4 has left it by
        // its own offboard-loss failsafe (COM_OF_LOSS_T), so recovery is the pilot's call
        firmware_io::Phase::OffboardLost(_) | firmware_io::Phase::LinkLost => OffboardState::Lost,
        _ => OffboardState::Engaging,
    }
}

/// The heartbeat's health for a failsafe mode.
pub fn health_of(mode: FailsafeMode, phase: Phase) -> Health {
    match mode {
        FailsafeMode::Nominal
        | FailsafeMode::KeepLastReference
        | FailsafeMode::HoverAtReferenceEnd => {
            if phase == Phase::WaitingOffboard {
                Health::Standby
            } else {
                Health::Active
            }
        }
        _ => Health::Critical,
    }
}

/// A setpoint for the link from a trajectory sample.
pub fn setpoint_of(s: &MotionSample) -> Setpoint {
    Setpoint {
        p_enu_m: s.p_enu_m,
        v_enu_mps: Some(s.v_enu_mps),
        a_enu_mps2: Some(s.a_enu_mps2),
        yaw_enu_rad: Some(s.yaw_enu_rad),
        yaw_rate_enu_radps: None,
    }
}

/// The lockstep stack; see the module doc.
pub struct Stack {
    clock: Arc<dyn Clock>,
    timing_clock: Arc<dyn Clock>,
    link: Link,
    offboard: Offboard,
    vstate: VehicleState,
    exec: AnyExecutive,
    map_builder: MapBuilder,
    map_view: MapView,
    mailbox: Arc<ReferenceMailbox>,
    reference_seen: u64,
    reference_buf: Reference,
    reference_seq: u64,
    pending_use: Option<(u64, u64)>,
    inference_beat_ns: Arc<AtomicU64>,
    watch_inference: bool,
    autostart: bool,
    started: bool,
    land_requested: bool,
    setpoint_every: u32,
    steps: u64,
    setpoints_sent: u64,
    commands_sent: u64,
    command_sent_ns: Option<(u16, u64)>,
    last_output: Option<TickOutput>,
    logged_reference_seq: Option<u64>,
    last_replan: Option<ReplanReport>,
    last_setpoint: Option<MotionSample>,
    now_ns: u64,
    latency: LatencyStats,
}

impl Stack {
    /// Builds the stack for `cfg` on `clock`: opens the link, builds the planner (or the
    /// waypoint follower with `opts.no_planner`), the maps and the executive. Everything the
    /// steady state uses is allocated here.
    ///
    /// # Errors
    /// The link, the planner or the map refused their configuration.
    pub fn new(
        cfg: &Config,
        clock: Arc<dyn Clock>,
        opts: StackOptions,
    ) -> Result<Stack, StackError> {
        let now_ns = clock.now_ns();
        let mut link_cfg = params::link_config(cfg)?;
        if let Some(url) = &opts.link_url {
            link_cfg.url = url.clone();
        }
        let link = Link::open(link_cfg)?;
        let (map_builder, map_view) = map_channel(params::map_config(cfg))?;
        let timing_clock = clock.clone();
        let exec = AnyExecutive::build(
            cfg,
            opts.no_planner,
            opts.mission,
            timing_clock.clone(),
            now_ns,
        )?;
        Ok(Stack {
            clock,
            timing_clock,
            link,
            offboard: Offboard::new(params::offboard_config(cfg)),
            vstate: VehicleState::default(),
            exec,
            map_builder,
            map_view,
            mailbox: Arc::new(ReferenceMailbox::new()),
            reference_seen: 0,
            reference_buf: Reference::placeholder(),
            reference_seq: 0,
            pending_use: None,
            inference_beat_ns: Arc::new(AtomicU64::new(0)),
            watch_inference: opts.watch_inference,
            autostart: opts.autostart,
            started: false,
            land_requested: false,
            setpoint_every: params::setpoint_every_ticks(cfg),
            steps: 0,
            setpoints_sent: 0,
            commands_sent: 0,
            command_sent_ns: None,
            last_output: None,
            logged_reference_seq: None,
            last_replan: None,
            last_setpoint: None,
            now_ns,
            latency: LatencyStats::new(),
        })
    }

    /// Sets the clock that bounds replans and times the replan and tick histograms (default:
    /// the stack's clock — deterministic, but a simulated clock stands still during a step, so
    /// budgets never expire and those durations read 0). A [`crate::clock::MonotonicClock`] in
    /// HIL gives real budgets and real latencies, and gives up bit-identical replays.
    pub fn set_timing_clock(&mut self, clock: Arc<dyn Clock>) {
        with_exec!(&mut self.exec, e => e.set_deadline_clock(clock.clone()));
        self.timing_clock = clock;
    }

    /// The local UDP address of the link (to point a simulator at an ephemeral port).
    pub fn link_local_addr(&self) -> Option<std::net::SocketAddr> {
        self.link.local_addr()
    }

    /// Integrates a point cloud (world ENU) seen from `sensor_origin_enu_m` into the map:
    /// recentre, insert, ESDF update, publish to the loop (double-buffered).
    pub fn push_point_cloud(&mut self, points_enu_m: &[Vec3], sensor_origin_enu_m: Vec3) -> usize {
        self.map_builder
            .push_point_cloud(points_enu_m, &sensor_origin_enu_m)
    }

    /// Publishes a new reference polyline (world ENU); the loop uses it at its next step.
    ///
    /// # Errors
    /// The polyline is empty, too long or not finite.
    pub fn set_reference(&mut self, polyline_enu_m: &[Vec3]) -> Result<(), ReferenceError> {
        let now = self.clock.now_ns();
        self.reference_seq += 1;
        let r = Reference::new(polyline_enu_m, now, self.reference_seq)?;
        self.mailbox.publish(r, now);
        self.inference_beat_ns.store(now, Ordering::Release);
        Ok(())
    }

    /// The reference mailbox, for a producer on another thread (one producer at a time).
    pub fn reference_mailbox(&self) -> Arc<ReferenceMailbox> {
        self.mailbox.clone()
    }

    /// The inference heartbeat (ns on the stack's clock, 0 = never) a producer thread stores
    /// into; read each step when `watch_inference`.
    pub fn inference_heartbeat(&self) -> Arc<AtomicU64> {
        self.inference_beat_ns.clone()
    }

    /// Requests a landing (mission Landing at the next step).
    pub fn request_land(&mut self) {
        self.land_requested = true;
    }

    /// Tick period of the loop, ns.
    pub fn tick_period_ns(&self) -> u64 {
        with_exec!(&self.exec, e => e.params().tick_period_ns)
    }

    /// The accepted planned trajectory in force (start ns, control points ENU m, knot span s);
    /// see [`crate::executive::Executive::active_spline`].
    pub fn active_spline(&self) -> Option<(u64, &[Vec3], f64)> {
        self.exec.active_spline()
    }

    /// The reference in force (`None` before the first).
    pub fn reference(&self) -> Option<&Reference> {
        self.exec.reference()
    }

    /// Logs what the last tick changed beyond its setpoint: a reference taken in, an accepted
    /// trajectory (`reference_polyline`, `active_trajectory`; the same records as `fly`'s).
    /// No allocation.
    pub fn log_plan_records(&mut self, sink: &crate::ulog::logger::LogSink, timestamp_us: u64) {
        if let Some(out) = &self.last_output {
            crate::ulog::tick::push_plan_records(
                sink,
                timestamp_us,
                &self.exec,
                &mut self.logged_reference_seq,
                out,
            );
        }
    }

    /// The last tick's output.
    pub fn last_output(&self) -> Option<&TickOutput> {
        self.last_output.as_ref()
    }

    /// The vehicle state as the link decoded it.
    pub fn vehicle_state(&self) -> &VehicleState {
        &self.vstate
    }

    /// One lockstep step at the clock's current time; see the module doc.
    pub fn step(&mut self) {
        let t0 = self.timing_clock.now_ns();
        let now = self.clock.now_ns();
        self.now_ns = now;
        self.steps += 1;
        self.link.poll(now, &mut self.vstate);
        if let (Some((id, sent)), Some(ack)) = (self.command_sent_ns, self.vstate.last_ack) {
            if ack.command == id && ack.rx_ns >= sent {
                self.latency
                    .record_ns(Stage::LinkRoundTrip, ack.rx_ns - sent);
                self.command_sent_ns = None;
            }
        }
        if self.autostart && !self.started {
            self.offboard.start(now);
            self.started = true;
        }
        let off = self.offboard.step(now, &self.vstate);
        if let Some((cmd, attempt)) = off.command {
            if self.link.send_command(cmd, attempt, now).unwrap_or(false) {
                self.commands_sent += 1;
                self.command_sent_ns = Some((cmd.id(), now));
            }
        }
        if self
            .mailbox
            .take_newer(&mut self.reference_seen, &mut self.reference_buf)
        {
            self.exec.offer_reference(&self.reference_buf, now);
            self.pending_use = Some((self.reference_buf.seq, self.reference_buf.published_ns));
        }
        self.map_view.refresh();
        let beat = if self.watch_inference {
            match self.inference_beat_ns.load(Ordering::Acquire) {
                0 => None,
                t => Some(t),
            }
        } else {
            Some(now)
        };
        let inputs = TickInputs {
            state: snapshot_of(&self.vstate),
            field: self.map_view.map(),
            link_last_heard_ns: self.vstate.last_rx_ns,
            offboard: offboard_state_of(self.offboard.phase()),
            armed: self.vstate.armed(),
            landed: self.vstate.landed == LandedState::OnGround,
            inference_heartbeat_ns: beat,
            land_requested: self.land_requested,
        };
        let out = self.exec.tick(now, &inputs);
        if out.command == Some(ExecCommand::Land) {
            self.offboard.land(now);
            self.land_requested = false;
        }
        if let Some(r) = out.replan {
            self.latency.record_ns(Stage::Replan, r.duration_ns);
            if let Some((seq, published)) = self.pending_use {
                if r.reference_seq == seq
                    && r.result == crate::executive::backend::PlanResult::Accepted
                {
                    self.latency
                        .record_ns(Stage::PolylineArrivalToUse, now.saturating_sub(published));
                    self.pending_use = None;
                }
            }
            self.last_replan = Some(r);
        }
        if let Some(sp) = out.setpoint {
            self.last_setpoint = Some(sp);
            let due = self.steps % u64::from(self.setpoint_every) == 0;
            if off.stream_setpoints
                && due
                && self
                    .link
                    .send_setpoint(&setpoint_of(&sp), now)
                    .unwrap_or(false)
            {
                self.offboard.note_setpoint_sent(now);
                self.setpoints_sent += 1;
            }
        }
        if self.link.heartbeat_due(now) {
            let _ = self
                .link
                .send_heartbeat(health_of(out.failsafe.mode, out.phase), now);
        }
        self.last_output = Some(out);
        self.latency
            .record_ns(Stage::Tick, self.clock.now_ns().saturating_sub(t0));
    }

    /// Where the stack is.
    pub fn status(&self) -> StackStatus {
        StackStatus {
            now_ns: self.now_ns,
            phase: self.exec.phase(),
            offboard: self.offboard.phase(),
            failsafe: self.exec.failsafe_mode(),
            counters: self.exec.counters(),
            setpoints_sent: self.setpoints_sent,
            commands_sent: self.commands_sent,
            link: *self.link.stats(),
            mapping: self.map_builder.stats(),
            vehicle: snapshot_of(&self.vstate),
            last_setpoint: self.last_setpoint,
            last_replan: self.last_replan,
        }
    }

    /// Whether the mission has ended (landed or stopped).
    pub fn finished(&self) -> bool {
        self.exec.phase().is_final()
    }

    /// Ends the flight: the status and the latency histograms.
    pub fn finish(self) -> FlightSummary {
        FlightSummary {
            status: self.status(),
            latency: self.latency,
            log_error: None,
        }
    }

    /// The latency histograms so far.
    pub fn latency(&self) -> &LatencyStats {
        &self.latency
    }
}
