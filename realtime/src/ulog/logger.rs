//! The logger thread: drains a bounded queue of [`Record`]s into a ULog file and flushes it at
//! least every `flush_interval`.
//!
//! ## Why this shape
//! Producers (the planner loop among them) must never block or allocate: [`LogSink::push`] is a
//! lock-free `ArrayQueue::push` of a fixed-size `Copy` record; when the queue is full the record
//! is dropped and counted (the logger then writes a ULog dropout `O` message and a warning).
//! The thread polls the queue every [`POLL_INTERVAL`] and, at least every `flush_interval`, hands
//! the buffered bytes to the kernel (`write`) and calls `fdatasync` (`File::sync_data`). Bytes in
//! the kernel survive a `kill -9` of the process; `sync_data` also bounds what a power loss costs.
//! Flush cadence uses the real monotonic clock (I/O happens in real time, also under a simulated
//! executive clock); record timestamps come from the producers' clock.

use super::writer::{UlogHeader, UlogWriter, WriterCounts};
use super::{LogLevel, LogRec, Record};
use crate::clock::monotonic_now_ns;
use crossbeam::queue::ArrayQueue;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// How often the thread looks at the queue when it is empty.
pub const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Settings of the flight logger.
#[derive(Debug, Clone)]
pub struct LoggerConfig {
    /// The ULog file to create (its folder must exist).
    pub path: PathBuf,
    /// Flush (write + fdatasync) at least this often, ns (the config's `log.flush_interval_ms`).
    pub flush_interval_ns: u64,
    /// Capacity of the record queue (records; ~0.4 KiB each).
    pub queue_capacity: usize,
    /// Definitions section (start timestamp, infos, parameters).
    pub header: UlogHeader,
}

/// Default queue capacity: 4096 records (~1.7 MiB), about 10 s of a 100 Hz loop's records.
pub const DEFAULT_QUEUE_CAPACITY: usize = 4096;

impl LoggerConfig {
    /// The logger of a deployment: creates `log.dir` if needed, names the file
    /// `<deployment.name>_<unix seconds>.ulg` (wall time only names the file; the log's timestamps
    /// are `start_timestamp_us` and the records' on the executive clock), flushes every
    /// `log.flush_interval_ms`, and puts the deployment name and the loop, planner and failsafe
    /// limits into the definitions section.
    ///
    /// # Errors
    /// [`LogError::Create`] naming the folder when it cannot be created.
    pub fn from_config(
        cfg: &crate::config::Config,
        start_timestamp_us: u64,
    ) -> Result<Self, LogError> {
        std::fs::create_dir_all(&cfg.log.dir).map_err(|source| LogError::Create {
            path: cfg.log.dir.clone(),
            source,
        })?;
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let safe: String = cfg
            .deployment
            .name
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let path = cfg.log.dir.join(format!("{safe}_{unix_s}.ulg"));
        let p = |k: &str, v: f64| (k.to_string(), v as f32);
        Ok(LoggerConfig {
            path,
            flush_interval_ns: (cfg.log.flush_interval_ms * 1e6) as u64,
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            header: UlogHeader {
                start_timestamp_us,
                info: vec![
                    ("sys_name".into(), "ImagineUAV".into()),
                    ("deployment".into(), cfg.deployment.name.clone()),
                    ("ver_sw".into(), env!("CARGO_PKG_VERSION").into()),
                ],
                params_f32: vec![
                    p("LOOP_RATE_HZ", cfg.loop_.rate_hz),
                    p("LOOP_REPLAN_EVERY", cfg.loop_.replan_every_ticks as f64),
                    p("LOOP_BUDGET_MS", cfg.loop_.replan_budget_ms),
                    p("PLAN_V_MAX_MPS", cfg.planner.v_max_mps),
                    p("PLAN_A_MAX_MPS2", cfg.planner.a_max_mps2),
                    p("FS_ODOM_STALE_S", cfg.failsafe.odometry_stale_s),
                    p("FS_REF_STALE_S", cfg.failsafe.reference_stale_s),
                    p("FS_INFER_DEAD_S", cfg.failsafe.inference_dead_s),
                    p("LOG_FLUSH_MS", cfg.log.flush_interval_ms),
                ],
            },
        })
    }
}

/// Why the logger failed.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// Creating the file.
    #[error("flight log {path}: cannot create: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// Writing, flushing or syncing.
    #[error("flight log {path}: write failed: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// The logger thread could not be started or panicked.
    #[error("flight log {path}: logger thread: {what}")]
    Thread {
        /// The file.
        path: PathBuf,
        /// What happened.
        what: String,
    },
}

/// The producers' handle: cheap to clone, never blocks, never allocates.
#[derive(Clone)]
pub struct LogSink {
    q: Arc<ArrayQueue<Record>>,
    dropped: Arc<AtomicU64>,
    write_failed: Arc<AtomicBool>,
}

impl LogSink {
    /// A sink whose queue nobody drains (tests, benches, or a disabled log): records are kept up
    /// to `capacity` and then dropped and counted.
    pub fn detached(capacity: usize) -> Self {
        LogSink {
            q: Arc::new(ArrayQueue::new(capacity.max(1))),
            dropped: Arc::new(AtomicU64::new(0)),
            write_failed: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Queue `r`; `false` (and the drop counted) when the queue is full.
    pub fn push(&self, r: Record) -> bool {
        match self.q.push(r) {
            Ok(()) => true,
            Err(_) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queue a text message (cut at [`super::LOG_TEXT_MAX`] bytes); `false` when dropped.
    pub fn log(&self, level: LogLevel, timestamp_us: u64, text: &str) -> bool {
        self.push(Record::Log(LogRec::new(timestamp_us, level, text)))
    }

    /// Records dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether the logger thread stopped on a write error (disk full, device gone): set the
    /// moment it happens, so the flight loop can show it in `status` while the vehicle flies.
    /// From then on records are dropped and counted.
    pub fn write_failed(&self) -> bool {
        self.write_failed.load(Ordering::Acquire)
    }

    /// Records waiting.
    pub fn queued(&self) -> usize {
        self.q.len()
    }

    /// Take one waiting record (what the logger thread does; also for tests of a detached sink).
    pub fn pop(&self) -> Option<Record> {
        self.q.pop()
    }
}

/// What the logger did, returned by [`FlightLogger::finish`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoggerReport {
    /// What was written.
    pub counts: WriterCounts,
    /// Records dropped because the queue was full.
    pub dropped: u64,
    /// Number of flush + fdatasync calls.
    pub flushes: u64,
    /// Longest flush + fdatasync, ns.
    pub max_flush_ns: u64,
}

struct ThreadOut {
    writer: UlogWriter<BufWriter<File>>,
    flushes: u64,
    max_flush_ns: u64,
}

/// The running logger thread.
pub struct FlightLogger {
    path: PathBuf,
    sink: LogSink,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<ThreadOut, LogError>>>,
}

fn flush_sync(w: &mut UlogWriter<BufWriter<File>>) -> io::Result<()> {
    w.flush()?;
    w.get_mut().get_ref().sync_data()
}

impl FlightLogger {
    /// Create the file, write the definitions, and start the logger thread (named `logger`).
    ///
    /// # Errors
    /// [`LogError::Create`] / [`LogError::Write`] naming the file; [`LogError::Thread`].
    pub fn start(cfg: LoggerConfig) -> Result<(FlightLogger, LogSink), LogError> {
        let path = cfg.path.clone();
        let file = File::create(&path).map_err(|source| LogError::Create {
            path: path.clone(),
            source,
        })?;
        let werr = |p: &Path| {
            let p = p.to_path_buf();
            move |source| LogError::Write { path: p, source }
        };
        let mut writer = UlogWriter::new(BufWriter::with_capacity(256 * 1024, file), &cfg.header)
            .map_err(werr(&path))?;
        flush_sync(&mut writer).map_err(werr(&path))?;
        let sink = LogSink::detached(cfg.queue_capacity);
        let stop = Arc::new(AtomicBool::new(false));
        let (tsink, tstop, tpath) = (sink.clone(), stop.clone(), path.clone());
        let interval = cfg.flush_interval_ns.max(1_000_000);
        let thread = std::thread::Builder::new()
            .name("logger".into())
            .spawn(move || {
                let flag = tsink.write_failed.clone();
                let r = run(writer, tsink, tstop, interval);
                if let Err(e) = &r {
                    // Reported now, not after landing: the flight goes on without a log.
                    flag.store(true, Ordering::Release);
                    tracing::warn!(
                        "flight log {}: write failed: {e}; the flight goes on, the records from \
                         now on are dropped (status: log_write_failed)",
                        tpath.display()
                    );
                }
                r.map_err(werr(&tpath))
            })
            .map_err(|e| LogError::Thread {
                path: path.clone(),
                what: e.to_string(),
            })?;
        Ok((
            FlightLogger {
                path,
                sink: sink.clone(),
                stop,
                thread: Some(thread),
            },
            sink,
        ))
    }

    /// Another producer handle.
    pub fn sink(&self) -> LogSink {
        self.sink.clone()
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Stop the thread after it drained the queue, then write `closing` as logging messages
    /// (e.g. [`crate::stats::LatencyStats::log_lines`]) at `timestamp_us`, flush and sync.
    ///
    /// # Errors
    /// [`LogError::Write`] naming the file; [`LogError::Thread`] if the thread panicked.
    pub fn finish(
        mut self,
        timestamp_us: u64,
        closing: &[String],
    ) -> Result<LoggerReport, LogError> {
        self.stop.store(true, Ordering::Release);
        let handle = self.thread.take().ok_or_else(|| LogError::Thread {
            path: self.path.clone(),
            what: "already finished".into(),
        })?;
        let mut out = handle.join().map_err(|_| LogError::Thread {
            path: self.path.clone(),
            what: "panicked".into(),
        })??;
        let werr = |source| LogError::Write {
            path: self.path.clone(),
            source,
        };
        for line in closing {
            out.writer
                .write_logging(LogLevel::Info, timestamp_us, line)
                .map_err(werr)?;
        }
        flush_sync(&mut out.writer).map_err(werr)?;
        Ok(LoggerReport {
            counts: out.writer.counts(),
            dropped: self.sink.dropped(),
            flushes: out.flushes + 1,
            max_flush_ns: out.max_flush_ns,
        })
    }
}

impl Drop for FlightLogger {
    fn drop(&mut self) {
        // Not finished explicitly: still stop the thread and let it flush what it has.
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.thread.take() {
            let _ = h.join();
        }
    }
}

fn run(
    mut w: UlogWriter<BufWriter<File>>,
    sink: LogSink,
    stop: Arc<AtomicBool>,
    flush_interval_ns: u64,
) -> io::Result<ThreadOut> {
    let mut last_flush = monotonic_now_ns();
    let mut flushes = 0u64;
    let mut max_flush_ns = 0u64;
    let mut reported_dropped = 0u64;
    let mut last_ts_us = 0u64;
    let mut dirty = false;
    loop {
        let stopping = stop.load(Ordering::Acquire);
        let mut n = 0usize;
        // Bound one batch so that a flood cannot postpone the flush deadline.
        while n < 4096 {
            let Some(r) = sink.q.pop() else { break };
            last_ts_us = r.timestamp_us();
            w.write_record(&r)?;
            n += 1;
        }
        dirty |= n > 0;
        let dropped = sink.dropped();
        if dropped > reported_dropped {
            // Duration unknown: the time covered by the lost records is at most one flush
            // interval per report, which is what we declare.
            let ms = (flush_interval_ns / 1_000_000).clamp(1, u16::MAX as u64) as u16;
            w.write_dropout(ms)?;
            let text = format!(
                "flight log queue full: {} records dropped",
                dropped - reported_dropped
            );
            w.write_logging(LogLevel::Warning, last_ts_us, &text)?;
            reported_dropped = dropped;
            dirty = true;
        }
        let now = monotonic_now_ns();
        if dirty && now.saturating_sub(last_flush) >= flush_interval_ns {
            flush_sync(&mut w)?;
            let done = monotonic_now_ns();
            max_flush_ns = max_flush_ns.max(done - now);
            flushes += 1;
            last_flush = done;
            dirty = false;
        }
        if stopping && sink.q.is_empty() {
            return Ok(ThreadOut {
                writer: w,
                flushes,
                max_flush_ns,
            });
        }
        if n == 0 {
            std::thread::sleep(POLL_INTERVAL);
        }
    }
}

/// Write a whole log at once (tests, tools): header, `records`, flush.
///
/// # Errors
/// [`LogError::Create`] / [`LogError::Write`] naming the file.
pub fn write_log_file(
    path: &Path,
    header: &UlogHeader,
    records: &[Record],
) -> Result<WriterCounts, LogError> {
    let file = File::create(path).map_err(|source| LogError::Create {
        path: path.to_path_buf(),
        source,
    })?;
    let werr = |source| LogError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut w = UlogWriter::new(BufWriter::new(file), header).map_err(werr)?;
    for r in records {
        w.write_record(r).map_err(werr)?;
    }
    w.flush().map_err(werr)?;
    let counts = w.counts();
    let mut f = w.into_inner();
    f.flush().map_err(werr)?;
    Ok(counts)
}
