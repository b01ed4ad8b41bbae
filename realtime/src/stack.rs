//! The lockstep driver: the whole stack — link, OFFBOARD protocol, mapping, reference mailbox,
//! executive, statistics — stepped by hand on one thread against an injected clock. Used by the
//! HIL simulator (`imagineuav sim`), the fault suite and tests; `fly` runs the same tick core on
//! threads.
//!
//! ## One step
//! The tick core ([`crate::loop_core`]) run in lockstep: [`LinkCore::poll`] (MAVLink in, the
//! autopilot's lifecycle, the OFFBOARD protocol) -> newest map -> [`LoopCore::tick`] (operator
//! requests, newest reference, the executive, histograms, log records, status) ->
//! [`LinkCore::forward`] (land, setpoint at `[link].setpoint_rate_hz`, heartbeat). `fly` runs the
//! same three calls on its `link` and `planner` threads. `step` never advances the clock: the
//! caller does (e.g. `SimClock::advance_ns(tick_period_ns)`).

use crate::clock::Clock;
use crate::config::Config;
use crate::control::ControlInbox;
use crate::executive::TickOutput;
use crate::loop_core::{
    AnyExecutive, Heartbeat, LinkCore, LoopCore, LoopOut, LoopWiring, OperatorRequests,
};
use crate::mapping::{map_channel, MapBuilder, MapView};
use crate::mission::MissionParams;
use crate::params;
use crate::reference::{Reference, ReferenceError, ReferenceFrame, ReferenceMailbox};
use crate::slot::LatestSlot;
use crate::stats::LatencyStats;
use crate::status::StatusSnapshot;
use crate::ulog::logger::LogSink;
use firmware_io::{Link, LinkError, VehicleState};
use planner::map::MapError;
use planner::{PlannerError, Vec3};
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

pub use crate::loop_core::{health_of, offboard_state_of, setpoint_of, snapshot_of};
pub use crate::summary::{link_line, FlightSummary, StackStatus};

/// The lockstep stack; see the module doc.
pub struct Stack {
    clock: Arc<dyn Clock>,
    link: LinkCore,
    core: LoopCore,
    map_builder: MapBuilder,
    map_view: MapView,
    mailbox: Arc<ReferenceMailbox>,
    inference_beat_ns: Arc<AtomicU64>,
    reference_seq: u64,
    last_loop_out: Option<LoopOut>,
    now_ns: u64,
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
        let exec = AnyExecutive::build(cfg, opts.no_planner, opts.mission, clock.clone(), now_ns)?;
        let inference_beat_ns = Arc::new(AtomicU64::new(0));
        let mut wiring = LoopWiring::minimal();
        if opts.watch_inference {
            wiring.heartbeat = Heartbeat::Atomic(inference_beat_ns.clone());
        }
        let mailbox = wiring.mailbox.clone();
        Ok(Stack {
            link: LinkCore::new(link, cfg, opts.autostart, now_ns),
            core: LoopCore::new(cfg, exec, clock.clone(), wiring),
            clock,
            map_builder,
            map_view,
            mailbox,
            inference_beat_ns,
            reference_seq: 0,
            last_loop_out: None,
            now_ns,
        })
    }

    /// Sets the clock that bounds replans and times the replan and tick histograms (default:
    /// the stack's clock — deterministic, but a simulated clock stands still during a step, so
    /// budgets never expire and those durations read 0). A [`crate::clock::MonotonicClock`] in
    /// HIL gives real budgets and real latencies, and gives up bit-identical replays.
    pub fn set_timing_clock(&mut self, clock: Arc<dyn Clock>) {
        self.core.set_timing_clock(clock);
    }

    /// Writes the flight-log records of every step into `sink` (the same records as `fly`'s:
    /// vehicle state, setpoint, failsafe events, replan timing, reference, accepted trajectory).
    pub fn set_log_sink(&mut self, sink: Option<LogSink>) {
        self.core.set_sink(sink);
    }

    /// Serves `status` into `slot` and takes commands from `inbox` (a control socket on the
    /// lockstep stack, as `fly` has).
    pub fn set_control(
        &mut self,
        slot: Option<Arc<LatestSlot<StatusSnapshot>>>,
        inbox: Option<ControlInbox>,
    ) {
        self.core.set_control(slot, inbox);
    }

    /// The signal-stop requests (what `fly` does on SIGINT, for tests of the same path).
    pub fn operator(&self) -> Arc<OperatorRequests> {
        self.core.operator().clone()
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
        self.set_reference_in(polyline_enu_m, ReferenceFrame::Local)
    }

    /// Publishes a new reference polyline given in `frame` (see [`ReferenceFrame`]).
    ///
    /// # Errors
    /// The polyline is empty, too long or not finite.
    pub fn set_reference_in(
        &mut self,
        polyline_enu_m: &[Vec3],
        frame: ReferenceFrame,
    ) -> Result<(), ReferenceError> {
        let now = self.clock.now_ns();
        self.reference_seq += 1;
        let r = Reference::new(polyline_enu_m, now, self.reference_seq)?.in_frame(frame);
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
        self.core.request_land();
    }

    /// Tick period of the loop, ns.
    pub fn tick_period_ns(&self) -> u64 {
        self.core.exec().tick_period_ns()
    }

    /// The accepted planned trajectory in force (start ns, control points ENU m, knot span s);
    /// see [`crate::executive::Executive::active_spline`].
    pub fn active_spline(&self) -> Option<(u64, &[Vec3], f64)> {
        self.core.exec().active_spline()
    }

    /// The reference in force (`None` before the first).
    pub fn reference(&self) -> Option<&Reference> {
        self.core.exec().reference()
    }

    /// The last tick's output.
    pub fn last_output(&self) -> Option<&TickOutput> {
        self.core.last_output()
    }

    /// The vehicle state as the link decoded it.
    pub fn vehicle_state(&self) -> &VehicleState {
        self.link.vehicle_state()
    }

    /// The autopilot's lifecycle as the link sees it.
    pub fn autopilot(&self) -> crate::status::Autopilot {
        self.link.autopilot()
    }

    /// One lockstep step at the clock's current time: [`LinkCore::poll`], [`LoopCore::tick`],
    /// [`LinkCore::forward`] — the same code `fly` runs on its two threads.
    pub fn step(&mut self) {
        let now = self.clock.now_ns();
        self.now_ns = now;
        let view = self.link.poll(now);
        self.map_view.refresh();
        let out = self.core.tick(now, &view, self.map_view.map(), None);
        self.link.forward(now, Some(&out));
        self.last_loop_out = Some(out);
    }

    /// Where the stack is.
    pub fn status(&self) -> StackStatus {
        let e = self.core.exec();
        let t = self.link.totals();
        StackStatus {
            now_ns: self.now_ns,
            phase: e.phase(),
            offboard: t.offboard,
            failsafe: e.failsafe_mode(),
            counters: e.counters(),
            setpoints_sent: t.setpoints_sent,
            commands_sent: t.commands_sent,
            link: t.link,
            mapping: self.map_builder.stats(),
            vehicle: snapshot_of(self.link.vehicle_state()),
            last_setpoint: self.core.last_setpoint(),
            last_replan: self.core.last_replan(),
        }
    }

    /// Whether the mission has ended (landed or stopped).
    pub fn finished(&self) -> bool {
        self.core.exec().phase().is_final()
    }

    /// Ends the flight: the status and the latency histograms (the loop's and the link's).
    pub fn finish(self) -> FlightSummary {
        let status = self.status();
        let mut latency = self.core.latency().clone();
        latency.merge(self.link.round_trips());
        FlightSummary {
            status,
            latency,
            log_error: None,
            outcome: None,
        }
    }

    /// The latency histograms so far (the loop's; link round trips at [`Stack::finish`]).
    pub fn latency(&self) -> &LatencyStats {
        self.core.latency()
    }
}
