//! The inference thread: lowest priority, newest-wins in and out, a watchdog the consumer reads.
//!
//! ## Contract
//! - [`InferenceHandle::submit`] never blocks: the request queue holds one request and a newer
//!   one replaces it (the replaced one is counted as dropped).
//! - A [`PolylineSink`] must never block either; [`ChannelSink`] is a bounded channel that drops
//!   its oldest polyline when full.
//! - Nothing reaches the sink unless the run succeeded, every model output was finite, the
//!   polyline passed [`validate`], and the run took no longer than the stall timeout (a late
//!   polyline is stale: the vehicle has moved on). Each refusal is counted in [`WorkerStats`]
//!   and reported as an [`InferenceEvent`].
//! - The thread updates a heartbeat at least every [`IDLE_POLL_NS`] while idle and marks when a
//!   run started, so the consumer (the realtime executive) can tell "stalled" ([`Health`]) from
//!   the injected [`Clock`] without ever waiting on this thread.
//! - Priority: nice +10 (`setpriority`) on the worker thread, best effort (a refusal is logged).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use crate::error::{InferenceError, Result};
use crate::frames::Frame256;
use crate::pipeline::Pipeline;
use crate::polyline::{validate, Polyline, PolylineLimits, Pose};

/// Longest the idle worker waits before refreshing its heartbeat, ns.
pub const IDLE_POLL_NS: u64 = 50_000_000;

/// One imagination request.
#[derive(Debug, Clone)]
pub struct Request {
    /// The camera frame o_t.
    pub frame: Box<Frame256>,
    /// The language instruction.
    pub instruction: String,
    /// The vehicle pose when o_t was captured.
    pub capture_pose: Pose,
    /// Capture time of o_t, ns.
    pub stamp_ns: u64,
    /// Noise seed (same seed, same inputs -> same polyline).
    pub seed: u64,
}

/// Something that turns a request into a polyline (the ONNX [`Pipeline`], a recorded source, or
/// a test double).
pub trait Imaginer: Send + 'static {
    /// Writes the polyline for `req` into `out`.
    ///
    /// # Errors
    /// Any [`InferenceError`]; the worker reports it and publishes nothing.
    fn imagine(&mut self, req: &Request, out: &mut Polyline) -> Result<()>;
}

impl Imaginer for Pipeline {
    fn imagine(&mut self, req: &Request, out: &mut Polyline) -> Result<()> {
        Pipeline::imagine(
            self,
            &req.frame,
            &req.instruction,
            &req.capture_pose,
            req.stamp_ns,
            req.seed,
            out,
        )
    }
}

/// Wraps an [`Imaginer`] and sleeps `delay` before each run: the artificially slow model of the
/// thread-integration tests (the planner loop's timing must not change while it runs).
#[derive(Debug, Clone)]
pub struct Delayed<I> {
    /// The wrapped imaginer.
    pub inner: I,
    /// Added to every run.
    pub delay: Duration,
}

impl<I: Imaginer> Imaginer for Delayed<I> {
    fn imagine(&mut self, req: &Request, out: &mut Polyline) -> Result<()> {
        std::thread::sleep(self.delay);
        self.inner.imagine(req, out)
    }
}

/// Receives published polylines. `publish` is called on the inference thread and must not block.
pub trait PolylineSink: Send + 'static {
    /// Hands over a validated polyline.
    fn publish(&self, p: Polyline);
}

/// Bounded channel sink, drop-oldest when full.
#[derive(Debug, Clone)]
pub struct ChannelSink {
    tx: Sender<Polyline>,
    rx: Receiver<Polyline>,
    dropped: Arc<AtomicU64>,
}

impl ChannelSink {
    /// Polylines dropped because the consumer was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A sink holding at most `capacity` (>= 1) polylines and the consumer's end.
pub fn polyline_channel(capacity: usize) -> (ChannelSink, Receiver<Polyline>) {
    let (tx, rx) = crossbeam::channel::bounded(capacity.max(1));
    (
        ChannelSink {
            tx,
            rx: rx.clone(),
            dropped: Arc::new(AtomicU64::new(0)),
        },
        rx,
    )
}

/// Sends without blocking; drops the oldest queued item while full. Returns whether one was dropped.
fn send_drop_oldest<T>(tx: &Sender<T>, rx: &Receiver<T>, item: T) -> bool {
    let mut item = item;
    let mut dropped = false;
    loop {
        match tx.try_send(item) {
            Ok(()) => return dropped,
            Err(TrySendError::Full(back)) => {
                item = back;
                dropped |= rx.try_recv().is_ok();
            }
            Err(TrySendError::Disconnected(_)) => return true,
        }
    }
}

impl PolylineSink for ChannelSink {
    fn publish(&self, p: Polyline) {
        if send_drop_oldest(&self.tx, &self.rx, p) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Monotonic time in ns, injected so that tests and `hil` can drive it.
pub trait Clock: Send + Sync + 'static {
    /// Now, ns since an arbitrary origin; never decreases.
    fn now_ns(&self) -> u64;
}

/// [`Clock`] over `std::time::Instant`.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    origin: Instant,
}

impl Default for MonotonicClock {
    fn default() -> Self {
        MonotonicClock {
            origin: Instant::now(),
        }
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        self.origin.elapsed().as_nanos() as u64
    }
}

/// Worker settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkerConfig {
    /// A run longer than this is a stall (`inference.stall_timeout_s`), ns.
    pub stall_timeout_ns: u64,
    /// Nice value of the worker thread (10 = lowest useful priority; 0 leaves it).
    pub nice: i32,
    /// Capacity of the event channel (drop-newest when full, counted).
    pub event_capacity: usize,
    /// Bounds the polyline must meet (checked again here, whatever the imaginer did).
    pub limits: PolylineLimits,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        WorkerConfig {
            stall_timeout_ns: 30_000_000_000,
            nice: 10,
            event_capacity: 64,
            limits: PolylineLimits::default(),
        }
    }
}

/// Why a run's polyline was not published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// A model output held NaN or infinity.
    NonFinite,
    /// The polyline failed validation.
    Invalid,
    /// The run took longer than the stall timeout.
    Stalled,
    /// Any other error.
    Failed,
}

/// What the worker reports.
#[derive(Debug, Clone, PartialEq)]
pub enum InferenceEvent {
    /// A polyline was published.
    Published {
        /// Its capture stamp, ns.
        stamp_ns: u64,
        /// Run time, ns.
        run_ns: u64,
    },
    /// A run produced nothing publishable.
    Rejected {
        /// The request's capture stamp, ns.
        stamp_ns: u64,
        /// Why.
        reason: RejectReason,
        /// Run time, ns.
        run_ns: u64,
        /// The error's message.
        message: String,
    },
}

/// Counters and the watchdog timestamps, shared with the consumer (all lock-free).
#[derive(Debug, Default)]
pub struct WorkerStats {
    /// Requests submitted.
    pub submitted: AtomicU64,
    /// Requests replaced by a newer one before they ran.
    pub requests_dropped: AtomicU64,
    /// Runs finished.
    pub runs: AtomicU64,
    /// Polylines published.
    pub published: AtomicU64,
    /// Runs rejected for NaN/Inf.
    pub rejected_nonfinite: AtomicU64,
    /// Runs rejected by validation.
    pub rejected_invalid: AtomicU64,
    /// Runs longer than the stall timeout.
    pub stalled: AtomicU64,
    /// Runs failed otherwise.
    pub failed: AtomicU64,
    /// Events lost because the event channel was full.
    pub events_dropped: AtomicU64,
    /// Last sign of life of the worker, ns ([`Clock`]).
    pub heartbeat_ns: AtomicU64,
    /// Start of the run in progress, ns; 0 when idle.
    pub busy_since_ns: AtomicU64,
    /// Whether the nice value was applied.
    pub nice_applied: AtomicBool,
}

/// The consumer's view of the worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// Last heartbeat, ns.
    pub heartbeat_ns: u64,
    /// Start of the run in progress, if any, ns.
    pub busy_since_ns: Option<u64>,
    /// A run has been going for longer than the stall timeout, or the heartbeat is older than
    /// the stall timeout.
    pub stalled: bool,
}

/// The consumer's handle. Dropping it asks the worker to stop after its current run without
/// waiting for it (never blocks); [`InferenceHandle::shutdown`] waits.
pub struct InferenceHandle {
    req_tx: Sender<Request>,
    req_rx: Receiver<Request>,
    events: Receiver<InferenceEvent>,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn Clock>,
    stall_timeout_ns: u64,
    join: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for InferenceHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InferenceHandle")
            .field("stats", &self.stats)
            .finish()
    }
}

impl InferenceHandle {
    /// Queues a request without blocking; a request still waiting is replaced (newest wins).
    /// Returns whether an older request was dropped.
    pub fn submit(&self, req: Request) -> bool {
        self.stats.submitted.fetch_add(1, Ordering::Relaxed);
        let dropped = send_drop_oldest(&self.req_tx, &self.req_rx, req);
        if dropped {
            self.stats.requests_dropped.fetch_add(1, Ordering::Relaxed);
        }
        dropped
    }

    /// The worker's events (published / rejected).
    pub fn events(&self) -> &Receiver<InferenceEvent> {
        &self.events
    }

    /// The shared counters.
    pub fn stats(&self) -> &Arc<WorkerStats> {
        &self.stats
    }

    /// Watchdog view at the clock's now. Never blocks.
    pub fn health(&self) -> Health {
        let now = self.clock.now_ns();
        let heartbeat_ns = self.stats.heartbeat_ns.load(Ordering::Acquire);
        let busy = self.stats.busy_since_ns.load(Ordering::Acquire);
        let busy_since_ns = (busy != 0).then_some(busy);
        let late = |t: u64| now.saturating_sub(t) > self.stall_timeout_ns;
        Health {
            heartbeat_ns,
            busy_since_ns,
            stalled: busy_since_ns.is_some_and(late)
                || (busy_since_ns.is_none() && late(heartbeat_ns)),
        }
    }

    /// Stops the worker and waits for its current run to end.
    pub fn shutdown(mut self) {
        self.stop_and_join();
    }

    fn stop_and_join(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

impl Drop for InferenceHandle {
    fn drop(&mut self) {
        // no join here: a run can take seconds and the dropping thread may be the executive
        self.stop.store(true, Ordering::Release);
    }
}

/// Lowers the calling thread's priority to `nice`.
fn lower_priority(nice: i32) -> bool {
    if nice == 0 {
        return false;
    }
    // SAFETY: setpriority takes plain integers; `who = 0` with PRIO_PROCESS is the calling thread
    // on Linux (per-thread nice values). No memory is touched.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) };
    if rc != 0 {
        tracing::warn!(
            nice,
            "setpriority refused; the inference thread keeps its priority"
        );
    }
    rc == 0
}

/// Starts the inference thread. It runs `imaginer` on the newest request, publishes accepted
/// polylines to `sink`, and reports through the handle.
///
/// # Errors
/// The OS error when the thread cannot be spawned.
pub fn spawn_inference<I: Imaginer, S: PolylineSink>(
    imaginer: I,
    sink: S,
    cfg: WorkerConfig,
    clock: Arc<dyn Clock>,
) -> std::io::Result<InferenceHandle> {
    let (req_tx, req_rx) = crossbeam::channel::bounded::<Request>(1);
    let (ev_tx, ev_rx) = crossbeam::channel::bounded(cfg.event_capacity.max(1));
    let stats = Arc::new(WorkerStats::default());
    stats.heartbeat_ns.store(clock.now_ns(), Ordering::Release);
    let stop = Arc::new(AtomicBool::new(false));
    let ctx = WorkerCtx {
        rx: req_rx.clone(),
        events: ev_tx,
        stats: Arc::clone(&stats),
        stop: Arc::clone(&stop),
        clock: Arc::clone(&clock),
        cfg,
    };
    let join = std::thread::Builder::new()
        .name("inference".into())
        .spawn(move || ctx.run(imaginer, sink))?;
    Ok(InferenceHandle {
        req_tx,
        req_rx,
        events: ev_rx,
        stats,
        stop,
        clock,
        stall_timeout_ns: cfg.stall_timeout_ns,
        join: Some(join),
    })
}

struct WorkerCtx {
    rx: Receiver<Request>,
    events: Sender<InferenceEvent>,
    stats: Arc<WorkerStats>,
    stop: Arc<AtomicBool>,
    clock: Arc<dyn Clock>,
    cfg: WorkerConfig,
}

impl WorkerCtx {
    fn event(&self, e: InferenceEvent) {
        if self.events.try_send(e).is_err() {
            self.stats.events_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn run<I: Imaginer, S: PolylineSink>(self, mut imaginer: I, sink: S) {
        self.stats
            .nice_applied
            .store(lower_priority(self.cfg.nice), Ordering::Relaxed);
        let mut out = Polyline::new(0, Pose::IDENTITY);
        while !self.stop.load(Ordering::Acquire) {
            self.stats
                .heartbeat_ns
                .store(self.clock.now_ns(), Ordering::Release);
            let req = match self.rx.recv_timeout(Duration::from_nanos(IDLE_POLL_NS)) {
                Ok(r) => r,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            let t0 = self.clock.now_ns().max(1);
            self.stats.busy_since_ns.store(t0, Ordering::Release);
            let res = imaginer
                .imagine(&req, &mut out)
                .and_then(|()| validate(&out, &self.cfg.limits).map_err(InferenceError::from));
            let now = self.clock.now_ns();
            let run_ns = now.saturating_sub(t0);
            self.stats.busy_since_ns.store(0, Ordering::Release);
            self.stats.heartbeat_ns.store(now, Ordering::Release);
            self.stats.runs.fetch_add(1, Ordering::Relaxed);
            let verdict = match res {
                Ok(()) if run_ns > self.cfg.stall_timeout_ns => Err((
                    RejectReason::Stalled,
                    format!(
                        "run took {run_ns} ns, stall timeout {} ns",
                        self.cfg.stall_timeout_ns
                    ),
                )),
                Ok(()) => Ok(()),
                Err(e @ InferenceError::NonFinite { .. }) => {
                    Err((RejectReason::NonFinite, e.to_string()))
                }
                Err(e @ InferenceError::Invalid(_)) => Err((RejectReason::Invalid, e.to_string())),
                Err(e) => Err((RejectReason::Failed, e.to_string())),
            };
            match verdict {
                Ok(()) => {
                    sink.publish(out.clone());
                    self.stats.published.fetch_add(1, Ordering::Relaxed);
                    self.event(InferenceEvent::Published {
                        stamp_ns: req.stamp_ns,
                        run_ns,
                    });
                }
                Err((reason, message)) => {
                    let counter = match reason {
                        RejectReason::NonFinite => &self.stats.rejected_nonfinite,
                        RejectReason::Invalid => &self.stats.rejected_invalid,
                        RejectReason::Stalled => &self.stats.stalled,
                        RejectReason::Failed => &self.stats.failed,
                    };
                    counter.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(?reason, %message, "inference result not published");
                    self.event(InferenceEvent::Rejected {
                        stamp_ns: req.stamp_ns,
                        reason,
                        run_ns,
                        message,
                    });
                }
            }
        }
    }
}
