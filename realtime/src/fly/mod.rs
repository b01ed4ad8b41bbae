//! The flight driver: the stack's components on threads, against the monotonic clock.
//!
//! ## Threads
//! | thread | scheduling | does |
//! | --- | --- | --- |
//! | `planner` | SCHED_FIFO `[loop].realtime_priority`, pinned to `[loop].cpu_core` (when permitted) | sleeps to absolute deadlines (`clock_nanosleep`), measures its lateness, reads the state/reference/map slots, runs [`crate::executive::Executive::tick`], publishes the setpoint |
//! | `link` | SCHED_FIFO one below the loop (when the loop has a priority and it is permitted) | owns the MAVLink link and the OFFBOARD protocol; publishes telemetry into the state slot; forwards the loop's setpoints — it never makes one up, so a hung loop stops the stream and PX4's COM_OF_LOSS_T trips; its heartbeat reports CRITICAL when the loop stalled or a failsafe holds |
//! | `mapping` | normal | point clouds from a [`PointCloudSource`] into the triple-buffered map (none by default) |
//! | `inference` | nice 19 | polylines from a [`ReferenceSource`] into the reference mailbox, newest wins; beats the inference heartbeat. Or, with `[inference] enabled` and no other source, the ONNX inference worker (nice +10, [`imagine::Imagination`]) |
//! | `imagination` | normal | with the inference worker: keeps the control socket's instruction in force and submits (newest camera frame, instruction, pose) every `inference.reimagine_period_s` ([`imagine`]) |
//! | `logger` | normal | the ULog flight log ([`crate::ulog::logger::FlightLogger`]) |
//! | `control` | normal | the Unix-socket control interface ([`crate::control::ControlServer`]) |
//!
//! `planner` and `link` run the tick core ([`crate::loop_core`]) that the lockstep simulator
//! runs too: [`LoopCore::tick`] on the first, [`LinkCore::poll`]/[`LinkCore::forward`] on the
//! second.
//!
//! ## How a run ends ([`Outcome`], exit codes in `docs/px4.md`)
//! The main thread supervises: the mission landed and PX4 disarmed (completed); PX4 or the pilot
//! left OFFBOARD (aborted); the autopilot never found within `wait_autopilot_s`, or lost after we
//! armed it; `max_duration_s`. The first SIGINT/SIGTERM on the ground ends the run at once; in
//! the air it commands `on_signal` (land or hold) and the run goes on until the vehicle has
//! landed and disarmed (or PX4 took over); a second signal ends it at once. The latency
//! histograms are written to the log; the caller prints the summary once.

use crate::clock::{Clock, MonotonicClock};
use crate::config::Config;
use crate::control::{ControlError, ControlServer};
use crate::loop_core::{
    AnyExecutive, Heartbeat, LinkCore, LinkView, LoopCore, LoopOut, LoopWiring, OperatorRequests,
    StopAction,
};
use crate::mapping::{map_channel, MapBuilder, MappingStats};
use crate::mission::MissionParams;
use crate::params;
use crate::reference::{Reference, ReferenceFrame, ReferenceMailbox};
use crate::slot::LatestSlot;
use crate::stack::StackError;
use crate::stats::LatencyStats;
use crate::status::StatusSnapshot;
use crate::summary::{FlightSummary, Outcome, StackStatus};
use crate::ulog::logger::{FlightLogger, LogError, LoggerConfig};
use firmware_io::Link;
use planner::Vec3;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

pub mod imagine;

/// A source of reference polylines (the inference worker, or recorded imagination).
pub trait ReferenceSource: Send {
    /// Blocks until the next polyline (world ENU) or until `stop` is set (`None`: no more).
    fn next_polyline(&mut self, stop: &AtomicBool) -> Option<Vec<Vec3>>;
    /// The frame the polylines are given in.
    fn frame(&self) -> ReferenceFrame {
        ReferenceFrame::Local
    }
}

/// A source of point clouds (a depth driver).
pub trait PointCloudSource: Send {
    /// Blocks until the next cloud (world ENU points, sensor origin) or until `stop` is set.
    fn next_cloud(&mut self, stop: &AtomicBool) -> Option<(Vec<Vec3>, Vec3)>;
}

/// Recorded polylines, released one after the other with a delay before each.
pub struct RecordedReferences {
    items: std::vec::IntoIter<(f64, Vec<Vec3>)>,
    frame: ReferenceFrame,
}

impl RecordedReferences {
    /// `(delay_s, polyline)` pairs, in order, in the autopilot's local frame.
    pub fn new(items: Vec<(f64, Vec<Vec3>)>) -> RecordedReferences {
        RecordedReferences {
            items: items.into_iter(),
            frame: ReferenceFrame::Local,
        }
    }

    /// The same, given in `frame` (e.g. relative to the mission-start pose).
    pub fn in_frame(mut self, frame: ReferenceFrame) -> RecordedReferences {
        self.frame = frame;
        self
    }
}

fn sleep_or_stop(s: f64, stop: &AtomicBool) -> bool {
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(s.max(0.0));
    while std::time::Instant::now() < end {
        if stop.load(Ordering::Acquire) {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    true
}

impl ReferenceSource for RecordedReferences {
    fn next_polyline(&mut self, stop: &AtomicBool) -> Option<Vec<Vec3>> {
        let (delay_s, p) = self.items.next()?;
        sleep_or_stop(delay_s, stop).then_some(p)
    }
    fn frame(&self) -> ReferenceFrame {
        self.frame
    }
}

/// Options of a flight beyond the deployment file.
pub struct FlyOptions {
    /// The `--no-planner` ablation.
    pub no_planner: bool,
    /// The mission.
    pub mission: MissionParams,
    /// Where polylines come from (`None`: only the control interface's instructions, which need
    /// an inference source to become polylines).
    pub references: Option<Box<dyn ReferenceSource>>,
    /// Where point clouds come from (`None`: an empty map).
    pub point_clouds: Option<Box<dyn PointCloudSource>>,
    /// Stop after this long (`None`: at the mission's end or on a signal).
    pub max_duration_s: Option<f64>,
    /// Replace `[link].url`.
    pub link_url: Option<String>,
    /// An inference worker publishing into a mailbox (see [`crate::reference::MailboxSink`],
    /// built with [`crate::reference::WorkerClock`] over a [`MonotonicClock`]): the loop reads
    /// that mailbox and watches the worker's heartbeat. Takes precedence over `references`.
    pub inference: Option<InferenceLink>,
    /// The inference worker with its frame source, fed with the control socket's instructions
    /// (see [`imagine`]). `None` with `[inference] enabled` and no `references`/`inference`:
    /// built from the config by [`imagine::Imagination::from_config`]. Takes precedence over
    /// `references` and `inference`.
    pub imagination: Option<imagine::Imagination>,
    /// Write the ULog flight log.
    pub write_log: bool,
    /// Serve the control socket.
    pub control: bool,
    /// Fault injection (tests, HIL): the planner loop hangs this long after the start — it stops
    /// ticking and publishing, as a hung planner would. The link thread must then stop the
    /// setpoint stream and report CRITICAL.
    pub fault_hang_loop_after_s: Option<f64>,
    /// Give up when no autopilot heartbeat arrived within this long (`None`: wait forever).
    pub wait_autopilot_s: Option<f64>,
    /// What the first SIGINT/SIGTERM in the air commands (`[failsafe] on_signal`).
    pub on_signal: StopAction,
    /// Print a one-line status every second (phase, PX4 mode, position, speed, distance to go).
    pub progress: bool,
    /// Called first thing on each thread the run starts, with its name (`planner`, `link`, ...):
    /// for tests that count allocations per thread.
    pub thread_hook: Option<fn(&'static str)>,
}

impl Default for FlyOptions {
    fn default() -> Self {
        FlyOptions {
            no_planner: false,
            mission: MissionParams::default(),
            references: None,
            inference: None,
            imagination: None,
            point_clouds: None,
            max_duration_s: None,
            link_url: None,
            write_log: true,
            control: true,
            fault_hang_loop_after_s: None,
            wait_autopilot_s: None,
            on_signal: StopAction::Land,
            progress: false,
            thread_hook: None,
        }
    }
}

/// The loop's side of an inference worker.
pub struct InferenceLink {
    /// The mailbox the worker's [`crate::reference::MailboxSink`] publishes into.
    pub mailbox: Arc<ReferenceMailbox>,
    /// The worker's counters (its `heartbeat_ns` on the monotonic clock).
    pub stats: Arc<inference::worker::WorkerStats>,
}

/// Why a flight could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FlyError {
    /// A component refused its configuration.
    #[error(transparent)]
    Stack(#[from] StackError),
    /// The flight log could not be created.
    #[error("flight log: {0}")]
    Log(#[from] LogError),
    /// The control socket could not be served.
    #[error("control socket: {0}")]
    Control(#[from] ControlError),
    /// A thread could not be started or panicked.
    #[error("thread {0}: {1}")]
    Thread(&'static str, String),
    /// The imagination (inference worker, models, frames) could not be set up.
    #[error("imagination: {0}")]
    Imagination(#[from] imagine::ImaginationError),
    /// The planner refused its parameters.
    #[error("planner: {0}")]
    Planner(#[from] planner::PlannerError),
}

mod link;
mod supervise;
use link::link_thread;

static SIGNALS: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(_sig: libc::c_int) {
    SIGNALS.fetch_add(1, Ordering::AcqRel);
}

fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only adds to a static atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

struct Shared {
    stop: AtomicBool,
    clock: MonotonicClock,
    link_view: LatestSlot<LinkView>,
    loop_out: LatestSlot<LoopOut>,
    status: Arc<LatestSlot<StatusSnapshot>>,
    /// Id of the instruction last submitted for imagination (0: none).
    instruction_id: Arc<AtomicU64>,
    thread_hook: Option<fn(&'static str)>,
}

fn spawn<T: Send + 'static>(
    sh: &Arc<Shared>,
    name: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<JoinHandle<T>, FlyError> {
    let hook = sh.thread_hook;
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            if let Some(h) = hook {
                h(name);
            }
            f()
        })
        .map_err(|e| FlyError::Thread(name, e.to_string()))
}

fn us(ns: u64) -> u64 {
    ns / 1000
}

struct LoopParts {
    core: LoopCore,
    map_view: crate::mapping::MapView,
    realtime_priority: u8,
    cpu_core: i32,
    spin_guard_ns: u64,
    tick_period_ns: u64,
    hang_at_ns: Option<u64>,
}

struct LoopResult {
    core: LoopCore,
    sched_warnings: Vec<String>,
}

/// The `planner` thread: the tick core at absolute deadlines.
fn planner_thread(sh: Arc<Shared>, mut p: LoopParts) -> LoopResult {
    let sched = crate::sched::make_realtime(p.realtime_priority, p.cpu_core);
    let period = p.tick_period_ns;
    let mut next = sh.clock.now_ns() + period;
    while !sh.stop.load(Ordering::Acquire) {
        sh.clock.sleep_until_spin_ns(next, p.spin_guard_ns);
        let wake = sh.clock.now_ns();
        if p.hang_at_ns.is_some_and(|t| wake >= t) {
            // injected fault: hang until the run is stopped
            while !sh.stop.load(Ordering::Acquire) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            break;
        }
        let view = sh.link_view.read().map(|s| s.value).unwrap_or_default();
        p.map_view.refresh();
        let out = p.core.tick(
            wake,
            &view,
            p.map_view.map(),
            Some(wake.saturating_sub(next)),
        );
        sh.loop_out.publish(out);
        next += period;
        let now = sh.clock.now_ns();
        if now > next + period {
            // overran by more than a period: skip the missed deadlines rather than burst
            next = now + period - (now - next) % period;
        }
    }
    LoopResult {
        core: p.core,
        sched_warnings: sched.warnings,
    }
}

/// The threads that feed the loop: point clouds into the map, recorded references into the
/// mailbox, instructions into the imagination worker (each only when there is one).
struct Sources {
    mapping: Option<JoinHandle<MappingStats>>,
    inference: Option<JoinHandle<()>>,
    imagination: Option<JoinHandle<u64>>,
}

fn spawn_sources(
    sh: &Arc<Shared>,
    point_clouds: Option<Box<dyn PointCloudSource>>,
    mut map_builder: MapBuilder,
    references: Option<Box<dyn ReferenceSource>>,
    mailbox: &Arc<ReferenceMailbox>,
    inference_beat: &Arc<AtomicU64>,
    imagination: Option<(
        imagine::Imagination,
        crossbeam::channel::Receiver<(u64, String)>,
    )>,
) -> Result<Sources, FlyError> {
    let mapping = match point_clouds {
        Some(mut src) => {
            let s = sh.clone();
            Some(spawn(sh, "mapping", move || {
                while let Some((points, origin)) = src.next_cloud(&s.stop) {
                    map_builder.push_point_cloud(&points, &origin);
                }
                map_builder.stats()
            })?)
        }
        None => None,
    };
    let inference = match references {
        Some(mut src) => {
            let s = sh.clone();
            let beat = inference_beat.clone();
            let mailbox = mailbox.clone();
            Some(spawn(sh, "inference", move || {
                crate::sched::make_background(19);
                let mut seq = 0u64;
                let frame = src.frame();
                while let Some(points) = src.next_polyline(&s.stop) {
                    let now = s.clock.now_ns();
                    seq += 1;
                    match Reference::new(&points, now, seq) {
                        Ok(r) => mailbox.publish(r.in_frame(frame), now),
                        Err(e) => tracing::warn!("reference refused: {e}"),
                    }
                    beat.store(now, Ordering::Release);
                }
            })?)
        }
        None => None,
    };
    let imagination = match imagination {
        Some((im, rx)) => {
            let s = sh.clone();
            Some(spawn(sh, "imagination", move || {
                let imagine::Imagination {
                    handle,
                    mut frames,
                    period_ns,
                    ..
                } = im;
                let n = imagine::run_requester(&s, &rx, &mut *frames, &handle, period_ns);
                handle.shutdown();
                n
            })?)
        }
        None => None,
    };
    Ok(Sources {
        mapping,
        inference,
        imagination,
    })
}

impl Sources {
    /// Joins them (after `stop`); the mapping thread's counters.
    fn join(self) -> Result<MappingStats, FlyError> {
        let map_stats = match self.mapping {
            Some(h) => h
                .join()
                .map_err(|_| FlyError::Thread("mapping", "panicked".into()))?,
            None => Default::default(),
        };
        if let Some(h) = self.inference {
            // a source blocked inside a long inference run is left to finish on its own
            if h.is_finished() {
                h.join()
                    .map_err(|_| FlyError::Thread("inference", "panicked".into()))?;
            }
        }
        if let Some(h) = self.imagination {
            let n = h
                .join()
                .map_err(|_| FlyError::Thread("imagination", "panicked".into()))?;
            tracing::info!("imagination requests submitted: {n}");
        }
        Ok(map_stats)
    }
}

/// The flight summary from the loop's and the link's final state.
fn summarise(
    clock: &MonotonicClock,
    core: LoopCore,
    link_core: &LinkCore,
    map_stats: MappingStats,
    outcome: Outcome,
) -> FlightSummary {
    let totals = link_core.totals();
    let e = core.exec();
    let status = StackStatus {
        now_ns: clock.now_ns(),
        phase: e.phase(),
        offboard: totals.offboard,
        failsafe: e.failsafe_mode(),
        counters: e.counters(),
        setpoints_sent: totals.setpoints_sent,
        commands_sent: totals.commands_sent,
        link: totals.link,
        mapping: map_stats,
        vehicle: core.last_view().snapshot,
        last_setpoint: core.last_setpoint(),
        last_replan: core.last_replan(),
    };
    let mut latency: LatencyStats = core.into_latency();
    latency.merge(link_core.round_trips());
    FlightSummary {
        status,
        latency,
        log_error: None,
        outcome: Some(outcome),
    }
}

/// Flies `cfg`: starts the threads (see the module doc), supervises the run until it ends (see
/// "How a run ends"), stops everything and writes the latency histograms to the flight log.
/// The summary's `outcome` says how it ended.
///
/// # Errors
/// A component refused its configuration, the log or the control socket could not be created,
/// or a thread could not be started or panicked.
pub fn run(cfg: &Config, opts: FlyOptions) -> Result<FlightSummary, FlyError> {
    install_signal_handlers();
    SIGNALS.store(0, Ordering::Release);
    if cfg.loop_.realtime_priority > 0 {
        // page faults must not stall the loop: everything mapped now stays in RAM
        if let Err(e) = crate::sched::lock_memory() {
            tracing::warn!("{e}");
        }
    }
    let clock = MonotonicClock::new();
    let t_start = clock.now_ns();
    let dyn_clock: Arc<dyn Clock> = Arc::new(clock);
    let mut link_cfg = params::link_config(cfg).map_err(StackError::from)?;
    if let Some(url) = &opts.link_url {
        link_cfg.url = url.clone();
    }
    let url = link_cfg.url.clone();
    let link = Link::open(link_cfg).map_err(StackError::from)?;
    let (map_builder, map_view) = map_channel(params::map_config(cfg)).map_err(StackError::from)?;
    let exec = AnyExecutive::build(
        cfg,
        opts.no_planner,
        opts.mission,
        dyn_clock.clone(),
        t_start,
    )?;
    let mut opts = opts;
    if opts.imagination.is_none()
        && opts.inference.is_none()
        && opts.references.is_none()
        && cfg.inference.enabled
    {
        opts.imagination = Some(imagine::Imagination::from_config(cfg, dyn_clock.clone())?);
    }
    let (instruct_tx, instruct_rx) = match &opts.imagination {
        Some(_) => {
            let (tx, rx) = crossbeam::channel::bounded(4);
            (Some(tx), Some(rx))
        }
        None => (None, None),
    };
    if let Some(im) = &opts.imagination {
        opts.inference = Some(InferenceLink {
            mailbox: im.mailbox.clone(),
            stats: im.handle.stats().clone(),
        });
    }
    let status = Arc::new(LatestSlot::new(StatusSnapshot::default()));
    let instruction_id = Arc::new(AtomicU64::new(0));
    let inference_beat = Arc::new(AtomicU64::new(0));
    let sh = Arc::new(Shared {
        stop: AtomicBool::new(false),
        clock,
        link_view: LatestSlot::new(LinkView::default()),
        loop_out: LatestSlot::new(LoopOut::initial(t_start)),
        status: status.clone(),
        instruction_id: instruction_id.clone(),
        thread_hook: opts.thread_hook,
    });
    let (logger, sink) = if opts.write_log {
        let (l, s) = FlightLogger::start(LoggerConfig::from_config(cfg, us(t_start))?)?;
        (Some(l), Some(s))
    } else {
        (None, None)
    };
    let (control, inbox) = if opts.control {
        let (c, i) = ControlServer::start(&cfg.control.socket_path, status.clone(), 16)?;
        (Some(c), Some(i))
    } else {
        (None, None)
    };
    let heartbeat = match &opts.inference {
        Some(i) => Heartbeat::Worker(i.stats.clone()),
        None if opts.references.is_some() && cfg.inference.enabled => {
            Heartbeat::Atomic(inference_beat.clone())
        }
        None => Heartbeat::Always,
    };
    let operator = Arc::new(OperatorRequests::default());
    let wiring = LoopWiring {
        mailbox: opts
            .inference
            .as_ref()
            .map_or_else(|| Arc::new(ReferenceMailbox::new()), |i| i.mailbox.clone()),
        heartbeat,
        inbox,
        instruct_tx,
        instruction_id,
        operator: operator.clone(),
        sink: sink.clone(),
        status: Some(status.clone()),
        deadline_slack_ns: 200_000,
    };
    let mailbox = wiring.mailbox.clone();
    let references = if opts.inference.is_some() {
        None
    } else {
        opts.references
    };
    let parts = LoopParts {
        core: LoopCore::new(cfg, exec, dyn_clock.clone(), wiring),
        map_view,
        realtime_priority: cfg.loop_.realtime_priority,
        cpu_core: cfg.loop_.cpu_core,
        spin_guard_ns: params::spin_guard_ns(cfg),
        tick_period_ns: params::tick_period_ns(cfg),
        hang_at_ns: opts
            .fault_hang_loop_after_s
            .map(|s| t_start + (s.max(0.0) * 1e9) as u64),
    };
    tracing::info!("waiting for the autopilot on {url}");
    let s = sh.clone();
    let planner = spawn(&sh, "planner", move || planner_thread(s, parts))?;
    let s = sh.clone();
    let link_core = LinkCore::new(link, cfg, true, t_start);
    let link_priority = cfg.loop_.realtime_priority.saturating_sub(1);
    let link_h = spawn(&sh, "link", move || {
        // SCHED_FIFO just below the planner loop (when permitted), not pinned
        if link_priority > 0 {
            crate::sched::make_realtime(link_priority, -1);
        }
        link_thread(&s, link_core)
    })?;
    let sources = spawn_sources(
        &sh,
        opts.point_clouds,
        map_builder,
        references,
        &mailbox,
        &inference_beat,
        opts.imagination.zip(instruct_rx),
    )?;
    let sup = supervise::Supervisor {
        sh: &sh,
        operator: &operator,
        signals: &SIGNALS,
        t_start_ns: t_start,
        deadline_ns: opts
            .max_duration_s
            .map(|d| t_start + (d.max(0.0) * 1e9) as u64),
        wait_autopilot_ns: opts.wait_autopilot_s.map(|s| (s.max(0.0) * 1e9) as u64),
        on_signal: opts.on_signal,
        progress: opts.progress,
        url: &url,
    };
    let outcome = sup.run();
    sh.stop.store(true, Ordering::Release);
    let loop_res = planner
        .join()
        .map_err(|_| FlyError::Thread("planner", "panicked".into()))?;
    let link_core = link_h
        .join()
        .map_err(|_| FlyError::Thread("link", "panicked".into()))?;
    let map_stats = sources.join()?;
    if let Some(c) = control {
        c.shutdown();
    }
    let mut summary = summarise(&clock, loop_res.core, &link_core, map_stats, outcome);
    // The caller prints the summary (once); the scheduling warnings belong to this run.
    for w in &loop_res.sched_warnings {
        println!("warning: {w}");
    }
    if let Some(l) = logger {
        // The latency lines close the log once, written by the logger after the queue drained.
        // A write error was reported when it happened; it is kept in the summary, which is
        // not lost with the log.
        let end = us(clock.now_ns());
        if let Err(e) = l.finish(end, &summary.latency.log_lines()) {
            summary.log_error = Some(e.to_string());
        }
    }
    Ok(summary)
}
