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
//! The run ends on SIGINT/SIGTERM, at the mission's end (landed or stopped), or after
//! `max_duration_s`; the latency histograms are printed and written to the log.

use crate::clock::{Clock, MonotonicClock};
use crate::config::Config;
use crate::control::{ControlCommand, ControlError, ControlServer, StatusSnapshot};
use crate::executive::motion::MotionSample;
use crate::executive::{ExecCommand, TickInputs, VehicleSnapshot};
use crate::mapping::map_channel;
use crate::mission::MissionParams;
use crate::params;
use crate::reference::{Reference, ReferenceMailbox};
use crate::slot::LatestSlot;
use crate::stack::{
    health_of, offboard_state_of, AnyExecutive, FlightSummary, StackError, StackStatus,
};
use crate::stats::{LatencyStats, Stage};
use crate::ulog::logger::{FlightLogger, LogError, LogSink, LoggerConfig};
use firmware_io::{Health, Link, Offboard};
use planner::Vec3;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

pub mod imagine;

/// A source of reference polylines (the inference worker, or recorded imagination).
pub trait ReferenceSource: Send {
    /// Blocks until the next polyline (world ENU) or until `stop` is set (`None`: no more).
    fn next_polyline(&mut self, stop: &AtomicBool) -> Option<Vec<Vec3>>;
}

/// A source of point clouds (a depth driver).
pub trait PointCloudSource: Send {
    /// Blocks until the next cloud (world ENU points, sensor origin) or until `stop` is set.
    fn next_cloud(&mut self, stop: &AtomicBool) -> Option<(Vec<Vec3>, Vec3)>;
}

/// Recorded polylines, released one after the other with a delay before each.
pub struct RecordedReferences {
    items: std::vec::IntoIter<(f64, Vec<Vec3>)>,
}

impl RecordedReferences {
    /// `(delay_s, polyline)` pairs, in order.
    pub fn new(items: Vec<(f64, Vec<Vec3>)>) -> RecordedReferences {
        RecordedReferences {
            items: items.into_iter(),
        }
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
}

mod link;
use link::link_thread;

static SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    SIGNALLED.store(true, Ordering::Release);
}

fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores into a static atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// What the link thread publishes.
#[derive(Debug, Clone, Copy, Default)]
struct LinkView {
    snapshot: Option<VehicleSnapshot>,
    link_last_heard_ns: Option<u64>,
    offboard: Option<firmware_io::Phase>,
    armed: bool,
    landed: bool,
    /// The link's counters, for `status`.
    stats: firmware_io::LinkStats,
}

/// What the loop publishes each tick.
#[derive(Debug, Clone, Copy)]
struct LoopOut {
    tick_seq: u64,
    tick_ns: u64,
    setpoint: Option<MotionSample>,
    health: Health,
    land_seq: u64,
}

struct Shared {
    stop: AtomicBool,
    clock: MonotonicClock,
    link_view: LatestSlot<LinkView>,
    loop_out: LatestSlot<LoopOut>,
    status: Arc<LatestSlot<StatusSnapshot>>,
    mailbox: Arc<ReferenceMailbox>,
    inference_beat_ns: AtomicU64,
    worker_stats: Option<Arc<inference::worker::WorkerStats>>,
    tick_period_ns: u64,
    /// Instructions from the control socket to the `imagination` thread (`None`: no worker).
    instruct_tx: Option<crossbeam::channel::Sender<(u64, String)>>,
    /// Id of the instruction last submitted for imagination (0: none).
    instruction_id: AtomicU64,
}

fn spawn<T: Send + 'static>(
    name: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<JoinHandle<T>, FlyError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(|e| FlyError::Thread(name, e.to_string()))
}

fn us(ns: u64) -> u64 {
    ns / 1000
}

struct LoopResult {
    status: StackStatus,
    latency: LatencyStats,
    sched_warnings: Vec<String>,
}

struct LoopParts {
    exec: AnyExecutive,
    map_view: crate::mapping::MapView,
    inbox: Option<crate::control::ControlInbox>,
    sink: Option<LogSink>,
    realtime_priority: u8,
    cpu_core: i32,
    watch_inference: bool,
    deadline_slack_ns: u64,
    spin_guard_ns: u64,
    hang_at_ns: Option<u64>,
}

fn planner_thread(sh: Arc<Shared>, mut p: LoopParts) -> LoopResult {
    let sched = crate::sched::make_realtime(p.realtime_priority, p.cpu_core);
    let mut latency = LatencyStats::new();
    let mut reference_buf = Reference::placeholder();
    let (mut seen, mut land_seq, mut tick_seq, mut lateness_misses) = (0u64, 0u64, 0u64, 0u64);
    let mut pending_use: Option<(u64, u64)> = None;
    let mut last_state_stamp = 0u64;
    let mut logged_reference_seq = None;
    let mut final_since: Option<u64> = None;
    let mut land_requested = false;
    let period = sh.tick_period_ns;
    let mut last_out = None;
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
        let late = wake.saturating_sub(next);
        latency.record_ns(Stage::TickLateness, late);
        if late > p.deadline_slack_ns {
            lateness_misses += 1;
        }
        let view = sh.link_view.read().map(|s| s.value).unwrap_or_default();
        if sh.mailbox.take_newer(&mut seen, &mut reference_buf) {
            p.exec.offer_reference(&reference_buf, wake);
            pending_use = Some((reference_buf.seq, reference_buf.published_ns));
        }
        p.map_view.refresh();
        if let Some(inbox) = &p.inbox {
            if let Some(cmd) = inbox.try_recv() {
                match cmd {
                    ControlCommand::Land => land_requested = true,
                    ControlCommand::Hold => crate::stack::exec_hold(&mut p.exec, wake),
                    ControlCommand::Instruct { id, text } => match &sh.instruct_tx {
                        // hands the text on without waiting; a full queue drops it (logged)
                        Some(tx) => {
                            if tx.try_send((id, text)).is_err() {
                                tracing::warn!(id, "instruction dropped: imagination busy");
                            }
                        }
                        None => tracing::warn!(
                            id,
                            "instruction ignored: no inference worker ([inference] enabled = false)"
                        ),
                    },
                }
            }
        }
        let beat = if p.watch_inference {
            let t = match &sh.worker_stats {
                Some(w) => w.heartbeat_ns.load(Ordering::Acquire),
                None => sh.inference_beat_ns.load(Ordering::Acquire),
            };
            match t {
                0 => None,
                t => Some(t),
            }
        } else {
            Some(wake)
        };
        let inputs = TickInputs {
            state: view.snapshot,
            field: p.map_view.map(),
            link_last_heard_ns: view.link_last_heard_ns,
            offboard: view
                .offboard
                .map_or(crate::failsafe::OffboardState::Engaging, offboard_state_of),
            armed: view.armed,
            landed: view.landed,
            inference_heartbeat_ns: beat,
            land_requested,
        };
        let out = p.exec.tick(wake, &inputs);
        tick_seq += 1;
        if out.command == Some(ExecCommand::Land) {
            land_seq += 1;
            land_requested = false;
        }
        sh.loop_out.publish(LoopOut {
            tick_seq,
            tick_ns: wake,
            setpoint: out.setpoint,
            health: health_of(out.failsafe.mode, out.phase),
            land_seq,
        });
        let ts = us(wake);
        if let Some(r) = out.replan {
            latency.record_ns(Stage::Replan, r.duration_ns);
            if let Some((seq, published)) = pending_use {
                if r.reference_seq == seq
                    && r.result == crate::executive::backend::PlanResult::Accepted
                {
                    latency.record_ns(Stage::PolylineArrivalToUse, wake.saturating_sub(published));
                    pending_use = None;
                }
            }
            if let Some(sink) = &p.sink {
                crate::ulog::tick::push_replan_timing(sink, ts, &r);
            }
        }
        if let Some(sink) = &p.sink {
            if let Some(s) = view.snapshot.filter(|s| s.stamp_ns != last_state_stamp) {
                last_state_stamp = s.stamp_ns;
                crate::ulog::tick::push_vehicle_state(sink, &s);
            }
            crate::ulog::tick::push_setpoint_and_event(sink, ts, &out, tick_seq % 2 == 0);
            crate::ulog::tick::push_plan_records(
                sink,
                ts,
                &p.exec,
                &mut logged_reference_seq,
                &out,
            );
        }
        let c = p.exec.counters();
        sh.status.publish(StatusSnapshot {
            time_ns: wake,
            mode: out.failsafe.mode,
            offboard: inputs.offboard,
            armed: view.armed,
            p_enu_m: view
                .snapshot
                .map_or([0.0; 3], |s| [s.p_enu_m.x, s.p_enu_m.y, s.p_enu_m.z]),
            v_enu_mps: view
                .snapshot
                .map_or([0.0; 3], |s| [s.v_enu_mps.x, s.v_enu_mps.y, s.v_enu_mps.z]),
            ticks: c.ticks,
            deadline_misses: lateness_misses,
            replans: c.replans,
            budget_misses: c.deadline_misses,
            polylines_received: c.references,
            instruction_id: sh.instruction_id.load(Ordering::Acquire),
            log_write_failed: p.sink.as_ref().is_some_and(|s| s.write_failed()),
            imagination_off: sh.instruct_tx.is_none(),
            link: view.stats,
        });
        last_out = Some(out);
        latency.record_ns(Stage::Tick, sh.clock.now_ns().saturating_sub(wake));
        // the mission ended: keep streaming 1 s so the vehicle settles, then stop the run
        if out.phase.is_final() {
            let since = *final_since.get_or_insert(wake);
            if wake.saturating_sub(since) > 1_000_000_000 {
                sh.stop.store(true, Ordering::Release);
            }
        }
        next += period;
        let now = sh.clock.now_ns();
        if now > next + period {
            // overran by more than a period: skip the missed deadlines rather than burst
            next = now + period - (now - next) % period;
        }
    }
    let counters = p.exec.counters();
    LoopResult {
        status: StackStatus {
            now_ns: sh.clock.now_ns(),
            phase: p.exec.phase(),
            offboard: firmware_io::Phase::Idle,
            failsafe: p.exec.failsafe_mode(),
            counters,
            setpoints_sent: 0,
            commands_sent: 0,
            link: firmware_io::LinkStats::default(),
            mapping: Default::default(),
            vehicle: sh.link_view.read().and_then(|s| s.value.snapshot),
            last_setpoint: last_out.and_then(|o| o.setpoint),
            last_replan: last_out.and_then(|o| o.replan),
        },
        latency,
        sched_warnings: sched.warnings,
    }
}

/// Flies `cfg`: starts the threads (see the module doc), waits for a signal, the mission's end
/// or `opts.max_duration_s`, stops everything, prints the latency histograms and writes them to
/// the flight log.
///
/// # Errors
/// A component refused its configuration, the log or the control socket could not be created,
/// or a thread could not be started or panicked.
pub fn run(cfg: &Config, opts: FlyOptions) -> Result<FlightSummary, FlyError> {
    install_signal_handlers();
    SIGNALLED.store(false, Ordering::Release);
    let clock = MonotonicClock::new();
    let t_start = clock.now_ns();
    let dyn_clock: Arc<dyn Clock> = Arc::new(clock);
    let mut link_cfg = params::link_config(cfg).map_err(StackError::from)?;
    if let Some(url) = &opts.link_url {
        link_cfg.url = url.clone();
    }
    let link = Link::open(link_cfg).map_err(StackError::from)?;
    let (mut map_builder, map_view) =
        map_channel(params::map_config(cfg)).map_err(StackError::from)?;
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
    let sh = Arc::new(Shared {
        stop: AtomicBool::new(false),
        clock,
        link_view: LatestSlot::new(LinkView::default()),
        loop_out: LatestSlot::new(LoopOut {
            tick_seq: 0,
            tick_ns: t_start,
            setpoint: None,
            health: Health::Boot,
            land_seq: 0,
        }),
        status: Arc::new(LatestSlot::new(StatusSnapshot::default())),
        mailbox: opts
            .inference
            .as_ref()
            .map_or_else(|| Arc::new(ReferenceMailbox::new()), |i| i.mailbox.clone()),
        inference_beat_ns: AtomicU64::new(0),
        worker_stats: opts.inference.as_ref().map(|i| i.stats.clone()),
        tick_period_ns: params::tick_period_ns(cfg),
        instruct_tx,
        instruction_id: AtomicU64::new(0),
    });
    let (logger, sink) = if opts.write_log {
        let (l, s) = FlightLogger::start(LoggerConfig::from_config(cfg, us(t_start))?)?;
        (Some(l), Some(s))
    } else {
        (None, None)
    };
    let (control, inbox) = if opts.control {
        let (c, i) = ControlServer::start(&cfg.control.socket_path, sh.status.clone(), 16)?;
        (Some(c), Some(i))
    } else {
        (None, None)
    };
    let watch_inference =
        opts.inference.is_some() || (opts.references.is_some() && cfg.inference.enabled);
    let references = if opts.inference.is_some() {
        None
    } else {
        opts.references
    };
    let parts = LoopParts {
        exec,
        map_view,
        inbox,
        sink: sink.clone(),
        realtime_priority: cfg.loop_.realtime_priority,
        cpu_core: cfg.loop_.cpu_core,
        watch_inference,
        deadline_slack_ns: 200_000,
        spin_guard_ns: params::spin_guard_ns(cfg),
        hang_at_ns: opts
            .fault_hang_loop_after_s
            .map(|s| t_start + (s.max(0.0) * 1e9) as u64),
    };
    let s = sh.clone();
    let planner = spawn("planner", move || planner_thread(s, parts))?;
    let s = sh.clone();
    let offboard = Offboard::new(params::offboard_config(cfg));
    let every = params::setpoint_every_ticks(cfg);
    let link_priority = cfg.loop_.realtime_priority.saturating_sub(1);
    let link_h = spawn("link", move || {
        // SCHED_FIFO just below the planner loop (when permitted), not pinned
        if link_priority > 0 {
            crate::sched::make_realtime(link_priority, -1);
        }
        link_thread(s, link, offboard, every)
    })?;
    let mapping = match opts.point_clouds {
        Some(mut src) => {
            let s = sh.clone();
            Some(spawn("mapping", move || {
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
            Some(spawn("inference", move || {
                crate::sched::make_background(19);
                let mut seq = 0u64;
                while let Some(points) = src.next_polyline(&s.stop) {
                    let now = s.clock.now_ns();
                    seq += 1;
                    match Reference::new(&points, now, seq) {
                        Ok(r) => s.mailbox.publish(r, now),
                        Err(e) => tracing::warn!("reference refused: {e}"),
                    }
                    s.inference_beat_ns.store(now, Ordering::Release);
                }
            })?)
        }
        None => None,
    };
    let imagination = match (opts.imagination, instruct_rx) {
        (Some(im), Some(rx)) => {
            let s = sh.clone();
            Some(spawn("imagination", move || {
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
        _ => None,
    };
    let deadline = opts
        .max_duration_s
        .map(|d| t_start + (d.max(0.0) * 1e9) as u64);
    while !sh.stop.load(Ordering::Acquire) {
        if SIGNALLED.load(Ordering::Acquire) || deadline.is_some_and(|d| clock.now_ns() >= d) {
            sh.stop.store(true, Ordering::Release);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let loop_res = planner
        .join()
        .map_err(|_| FlyError::Thread("planner", "panicked".into()))?;
    let link_res = link_h
        .join()
        .map_err(|_| FlyError::Thread("link", "panicked".into()))?;
    let map_stats = match mapping {
        Some(h) => h
            .join()
            .map_err(|_| FlyError::Thread("mapping", "panicked".into()))?,
        None => Default::default(),
    };
    if let Some(h) = inference {
        // a source blocked inside a long inference run is left to finish on its own
        if h.is_finished() {
            h.join()
                .map_err(|_| FlyError::Thread("inference", "panicked".into()))?;
        }
    }
    if let Some(h) = imagination {
        let n = h
            .join()
            .map_err(|_| FlyError::Thread("imagination", "panicked".into()))?;
        tracing::info!("imagination requests submitted: {n}");
    }
    if let Some(c) = control {
        c.shutdown();
    }
    let mut latency = loop_res.latency;
    latency.merge(&link_res.rtt);
    let mut status = loop_res.status;
    status.offboard = link_res.offboard;
    status.setpoints_sent = link_res.setpoints_sent;
    status.commands_sent = link_res.commands_sent;
    status.link = link_res.link;
    status.mapping = map_stats;
    let mut summary = FlightSummary {
        status,
        latency,
        log_error: None,
    };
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
