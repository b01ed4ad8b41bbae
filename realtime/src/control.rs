//! The local control interface: JSON lines on a Unix socket (mode 0600) in a private folder
//! (mode 0700).
//!
//! ## Protocol
//! One JSON object per line each way. Requests:
//! `{"cmd":"instruct","text":"..."}`, `{"cmd":"status"}`, `{"cmd":"hold"}`, `{"cmd":"land"}`.
//! Responses: `{"ok":true, ...}` (`instruction_id` for `instruct`, `status` for `status`) or
//! `{"ok":false,"error":"..."}`. Several requests may share a connection, within its
//! [`CONNECTION_DEADLINE`]. A malformed line gets an error response, never a panic; a line over
//! [`MAX_LINE_BYTES`] closes the connection after the error response.
//!
//! ## Threads
//! [`ControlServer`] runs its own (normal-priority) accept thread and one short-lived thread per
//! connection (at most [`MAX_CONNECTIONS`]). It hands `instruct`/`hold`/`land` to
//! the executive as [`ControlCommand`]s through a bounded lock-free queue ([`ControlInbox`]; full ->
//! `{"ok":false,"error":"busy ..."}`) that the executive polls with `try_recv` and never blocks
//! on, and answers `status` from a [`LatestSlot<StatusSnapshot>`] the executive publishes.
//!
//! ## Who may connect, and whom the client believes
//! See [`access`] and `docs/security.md` (section "Control socket"). The socket's folder is
//! created with mode 0700 by [`ControlServer::start`] and an existing folder that is not ours or
//! is open to group/others is refused; the server serves only clients of our uid or root, and
//! [`client_request`] checks the server's uid (`SO_PEERCRED`) before it sends anything.
//!
//! ## `hold`, `land` and `status` are always served
//! - Every connection has a **total** deadline ([`CONNECTION_DEADLINE`]), not a per-read timeout:
//!   a client trickling a byte at a time is cut when its time is up.
//! - When all [`MAX_CONNECTIONS`] slots are taken, a new connection **evicts** the open one that
//!   has gone longest without a complete request line ([`admit`]); only connections younger than
//!   [`EVICTION_GRACE`] are safe from it. A real client writes its whole request at once, so slow
//!   or stuck clients lose their slots first and a `land` gets a slot at once.
//! - `instruct` may fill the command queue only up to [`COMMAND_RESERVE`] places short of full, so
//!   an instruction flood never leaves `hold`/`land` answered `busy`.
//!
//! ## Socket safety
//! The socket is bound under a temporary name in the same folder, `chmod 0600`, then renamed into
//! place, so the final path never exists with looser permissions. An existing path that is not a
//! socket is refused; an existing socket with a live server behind it is refused; a stale socket
//! (connection refused) is removed.

pub mod access;

pub use access::{
    check_server_uid, default_socket_path, our_uid, peer_uid, peer_uid_allowed,
    prepare_socket_folder,
};

use crate::failsafe::{FailsafeMode, OffboardState};
use crate::slot::LatestSlot;
use crossbeam::queue::ArrayQueue;
use serde::{Deserialize, Serialize};
use std::io::{self, BufRead, BufReader, Read, Write};
use std::net::Shutdown;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest request line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 8192;
/// Longest instruction accepted, bytes.
pub const MAX_INSTRUCTION_BYTES: usize = 2000;
/// Connections served at once (each on its own short-lived thread, so an idle client cannot
/// delay another client's `hold`); a new one beyond them evicts the stalest (see [`admit`]).
pub const MAX_CONNECTIONS: usize = 4;
/// The client's wait for each send and for the response.
pub const IO_TIMEOUT: Duration = Duration::from_secs(5);
/// Total time a server connection may stay open, whatever it sends (reads, writes and idling all
/// count). A real client needs milliseconds.
pub const CONNECTION_DEADLINE: Duration = Duration::from_secs(5);
/// A connection younger than this is never evicted (its time to send its first request line).
pub const EVICTION_GRACE: Duration = Duration::from_millis(250);
/// Places of the command queue that `instruct` may not take, kept for `hold` and `land` (when the
/// queue has more places than this).
pub const COMMAND_RESERVE: usize = 2;
/// Longest wait to write a refusal (`busy`, deadline, eviction) to a client that does not read.
const REFUSAL_WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// A request line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "lowercase", deny_unknown_fields)]
pub enum Request {
    /// Submit a language instruction.
    Instruct {
        /// The instruction.
        text: String,
    },
    /// Query the status.
    Status,
    /// Hold position.
    Hold,
    /// Land.
    Land,
}

/// A response line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Response {
    /// Whether the request was accepted.
    pub ok: bool,
    /// Why not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Id given to an accepted instruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_id: Option<u64>,
    /// Status (for `status`), see [`StatusSnapshot::to_json`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<serde_json::Value>,
}

impl Response {
    fn err(e: impl Into<String>) -> Self {
        Response {
            ok: false,
            error: Some(e.into()),
            ..Response::default()
        }
    }
    fn ok() -> Self {
        Response {
            ok: true,
            ..Response::default()
        }
    }
}

/// What the executive receives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControlCommand {
    /// A new instruction for the inference thread.
    Instruct {
        /// Id returned to the client (1, 2, ...).
        id: u64,
        /// The text (non-empty, at most [`MAX_INSTRUCTION_BYTES`]).
        text: String,
    },
    /// Hold position.
    Hold,
    /// Land.
    Land,
}

/// What the executive publishes for `status` (`Copy`, for a [`LatestSlot`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusSnapshot {
    /// Executive clock, ns.
    pub time_ns: u64,
    /// Failsafe mode.
    pub mode: FailsafeMode,
    /// OFFBOARD state.
    pub offboard: OffboardState,
    /// Vehicle armed.
    pub armed: bool,
    /// Position ENU, m.
    pub p_enu_m: [f64; 3],
    /// Velocity ENU, m/s.
    pub v_enu_mps: [f64; 3],
    /// Loop ticks so far.
    pub ticks: u64,
    /// Ticks that woke after their deadline's budget.
    pub deadline_misses: u64,
    /// Replans so far.
    pub replans: u64,
    /// Replans that ran out of budget.
    pub budget_misses: u64,
    /// Polylines received.
    pub polylines_received: u64,
    /// Id of the instruction being flown (0: none).
    pub instruction_id: u64,
    /// The flight log stopped on a write error (disk full, device gone); set when it happens.
    pub log_write_failed: bool,
    /// No inference worker takes instructions (`[inference] enabled = false`, or references from
    /// a scenario): `instruct` is refused with an error instead of answering ok and dropping
    /// the text.
    pub imagination_off: bool,
    /// The MAVLink link's counters (received, dropped by reason, refused senders, sent).
    pub link: firmware_io::LinkStats,
}

impl StatusSnapshot {
    /// The JSON object of a `status` response.
    pub fn to_json(&self) -> serde_json::Value {
        let offboard = match self.offboard {
            OffboardState::Engaging => "engaging",
            OffboardState::Active => "active",
            OffboardState::Lost => "lost",
        };
        serde_json::json!({
            "time_ns": self.time_ns,
            "mode": self.mode.name(),
            "offboard": offboard,
            "armed": self.armed,
            "p_enu_m": self.p_enu_m,
            "v_enu_mps": self.v_enu_mps,
            "ticks": self.ticks,
            "deadline_misses": self.deadline_misses,
            "replans": self.replans,
            "budget_misses": self.budget_misses,
            "polylines_received": self.polylines_received,
            "instruction_id": self.instruction_id,
            "log_write_failed": self.log_write_failed,
            "imagination": !self.imagination_off,
            "link": link_json(&self.link),
        })
    }
}

/// The link counters of `status` and of the flight summary, by name.
pub fn link_json(l: &firmware_io::LinkStats) -> serde_json::Value {
    serde_json::json!({
        "rx_bytes": l.rx_bytes,
        "rx_frames": l.rx_frames,
        "decoded": l.decoded,
        "garbage_bytes": l.garbage_bytes,
        "bad_crc": l.bad_crc,
        "unknown_id": l.unknown_id,
        "truncated_bytes": l.truncated_bytes,
        "ignored_foreign": l.ignored_foreign,
        "unsigned_rejected": l.unsigned_rejected,
        "bad_signature": l.bad_signature,
        "replayed": l.replayed,
        "peer_refused": l.peer_refused,
        "peer_moves": l.peer_moves,
        "seq_lost": l.seq_lost,
        "tx_frames": l.tx_frames,
        "tx_dropped": l.tx_dropped,
    })
}

/// Why the control interface failed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The path exists and is not a socket.
    #[error("control socket {path}: exists and is not a socket; refusing to replace it")]
    NotASocket {
        /// The path.
        path: PathBuf,
    },
    /// Another server answers on the socket.
    #[error("control socket {path}: another server is listening there")]
    InUse {
        /// The path.
        path: PathBuf,
    },
    /// An I/O error (bind, chmod, rename, connect, read, write); the cause is its `source()`.
    #[error("control socket {path}: {what}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The cause.
        source: io::Error,
    },
    /// The socket's folder is not a private folder of ours.
    #[error("control socket folder {path}: {why}")]
    UnsafeFolder {
        /// The folder.
        path: PathBuf,
        /// What is wrong with it (owner, mode, type) and what to do.
        why: String,
    },
    /// The server at the path runs as another user (neither us nor root).
    #[error(
        "control socket {path}: the server there runs as uid {server_uid}, which is neither ours (uid {our_uid}) \
         nor root's; refusing to talk to it (another user may have taken the socket path)"
    )]
    ForeignServer {
        /// The socket path.
        path: PathBuf,
        /// The server's effective uid (`SO_PEERCRED`).
        server_uid: u32,
        /// Our effective uid.
        our_uid: u32,
    },
    /// The server's answer was not a response line.
    #[error("control socket {path}: bad response: {what}")]
    Protocol {
        /// The path.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },
}

fn io_err<'a>(path: &'a Path, what: &'static str) -> impl FnOnce(io::Error) -> ControlError + 'a {
    move |source| ControlError::Io {
        path: path.to_path_buf(),
        what,
        source,
    }
}

/// The executive's end of the command queue.
pub struct ControlInbox {
    q: Arc<ArrayQueue<ControlCommand>>,
}

impl ControlInbox {
    /// Take a waiting command. Lock-free, never blocks.
    pub fn try_recv(&self) -> Option<ControlCommand> {
        self.q.pop()
    }
}

/// Request handling shared by the server thread and tests: parse one line, queue or answer.
pub struct Handler {
    q: Arc<ArrayQueue<ControlCommand>>,
    status: Arc<LatestSlot<StatusSnapshot>>,
    next_id: AtomicU64,
    instruct_lock: Mutex<()>,
}

impl Handler {
    /// A handler queueing into a new queue of `capacity`, answering status from `status`.
    /// Instructions may fill it only up to [`COMMAND_RESERVE`] places short of full (when
    /// `capacity` exceeds that), so that `hold` and `land` always find a place.
    pub fn new(
        status: Arc<LatestSlot<StatusSnapshot>>,
        capacity: usize,
    ) -> (Handler, ControlInbox) {
        let q = Arc::new(ArrayQueue::new(capacity.max(1)));
        (
            Handler {
                q: q.clone(),
                status,
                next_id: AtomicU64::new(1),
                instruct_lock: Mutex::new(()),
            },
            ControlInbox { q },
        )
    }

    /// The response to one request line (without its newline).
    pub fn handle_line(&self, line: &str) -> Response {
        let req = match parse_request(line) {
            Ok(r) => r,
            Err(e) => return Response::err(e),
        };
        let cmd = match req {
            Request::Status => {
                return match self.status.read() {
                    Some(s) => Response {
                        status: Some(s.value.to_json()),
                        ..Response::ok()
                    },
                    None => Response::err("no status yet: the executive has not started"),
                }
            }
            Request::Instruct { text } => {
                let text = text.trim().to_string();
                if text.is_empty() {
                    return Response::err("instruct: text is empty");
                }
                if self
                    .status
                    .read()
                    .is_some_and(|st| st.value.imagination_off)
                {
                    return Response::err(
                        "instruct: this fly has no inference worker ([inference] enabled = false, \
                         or the reference comes from --scenario); the instruction was not taken",
                    );
                }
                if text.len() > MAX_INSTRUCTION_BYTES {
                    return Response::err(format!(
                        "instruct: text is {} bytes, at most {MAX_INSTRUCTION_BYTES}",
                        text.len()
                    ));
                }
                // Check and push under one lock, so that concurrent instructions cannot take the
                // reserve between them; `hold` and `land` never take this lock.
                let _one_at_a_time = self
                    .instruct_lock
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner);
                let cap = self.q.capacity();
                if cap > COMMAND_RESERVE && self.q.len() + COMMAND_RESERVE >= cap {
                    return Response::err(format!(
                        "busy: the executive has not taken the previous instructions yet (the \
                         last {COMMAND_RESERVE} of {cap} queue places are kept for hold and land)"
                    ));
                }
                let id = self.next_id.fetch_add(1, Ordering::Relaxed);
                return self.push(ControlCommand::Instruct { id, text }, Some(id));
            }
            Request::Hold => ControlCommand::Hold,
            Request::Land => ControlCommand::Land,
        };
        self.push(cmd, None)
    }

    fn push(&self, cmd: ControlCommand, id: Option<u64>) -> Response {
        match self.q.push(cmd) {
            Ok(()) => Response {
                instruction_id: id,
                ..Response::ok()
            },
            Err(_) => Response::err("busy: the executive has not taken the previous commands yet"),
        }
    }
}

/// Parse one request line strictly: a JSON object with `cmd`, plus `text` for `instruct` only.
///
/// # Errors
/// A one-line description of what is wrong (for the error response).
pub fn parse_request(line: &str) -> Result<Request, String> {
    let v: serde_json::Value =
        serde_json::from_str(line.trim()).map_err(|e| format!("malformed request: {e}"))?;
    let obj = v
        .as_object()
        .ok_or_else(|| "malformed request: not a JSON object".to_string())?;
    let is_instruct = obj.get("cmd").and_then(|c| c.as_str()) == Some("instruct");
    if let Some(k) = obj
        .keys()
        .find(|k| !(k.as_str() == "cmd" || (is_instruct && k.as_str() == "text")))
    {
        return Err(format!("malformed request: unknown field `{k}`"));
    }
    serde_json::from_value(v).map_err(|e| format!("malformed request: {e}"))
}

/// Limits of a [`ControlServer`]; the default is what `fly` uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerLimits {
    /// Total time a connection may stay open ([`CONNECTION_DEADLINE`]).
    pub connection_deadline: Duration,
    /// A connection younger than this is never evicted ([`EVICTION_GRACE`]).
    pub eviction_grace: Duration,
}

impl Default for ServerLimits {
    fn default() -> Self {
        ServerLimits {
            connection_deadline: CONNECTION_DEADLINE,
            eviction_grace: EVICTION_GRACE,
        }
    }
}

/// One open connection as the admission rule sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnAge {
    /// Since it was accepted.
    pub open: Duration,
    /// Since its last complete request line (or since it was accepted, if none yet).
    pub since_last_line: Duration,
}

/// Where a new connection goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Into this free slot.
    Free(usize),
    /// Into this slot, whose connection is closed first.
    Evict(usize),
    /// Nowhere: every open connection is younger than the grace period (a connection flood).
    Busy,
}

/// The admission rule (pure): a free slot if there is one; else evict, among the connections open
/// at least `grace`, the one that has gone longest without a complete request line (the older
/// one on a tie); else `Busy`.
pub fn admit(slots: &[Option<ConnAge>], grace: Duration) -> Admission {
    if let Some(i) = slots.iter().position(Option::is_none) {
        return Admission::Free(i);
    }
    slots
        .iter()
        .enumerate()
        .filter_map(|(i, s)| s.map(|s| (i, s)))
        .filter(|(_, s)| s.open >= grace)
        .max_by_key(|(_, s)| (s.since_last_line, s.open))
        .map_or(Admission::Busy, |(i, _)| Admission::Evict(i))
}

/// The running server.
pub struct ControlServer {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Make `path` free for a new socket: refuse a non-socket or a live server, remove a stale socket.
fn clear_path(path: &Path) -> Result<(), ControlError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(path, "stat")(e)),
    };
    if !meta.file_type().is_socket() {
        return Err(ControlError::NotASocket {
            path: path.to_path_buf(),
        });
    }
    match UnixStream::connect(path) {
        Ok(_) => Err(ControlError::InUse {
            path: path.to_path_buf(),
        }),
        Err(_) => std::fs::remove_file(path).map_err(io_err(path, "remove stale socket")),
    }
}

impl ControlServer {
    /// Create the socket's folder (mode 0700) if missing, bind `path` (mode 0600) and start the
    /// server thread (named `control`) with the default [`ServerLimits`].
    ///
    /// # Errors
    /// [`ControlError::UnsafeFolder`] (the folder is not ours, or is open to group/others),
    /// [`ControlError::NotASocket`], [`ControlError::InUse`], [`ControlError::Io`] naming the path.
    pub fn start(
        path: &Path,
        status: Arc<LatestSlot<StatusSnapshot>>,
        queue_capacity: usize,
    ) -> Result<(ControlServer, ControlInbox), ControlError> {
        Self::start_with_limits(path, status, queue_capacity, ServerLimits::default())
    }

    /// [`ControlServer::start`] with other limits (tests use short deadlines).
    ///
    /// # Errors
    /// See [`ControlServer::start`].
    pub fn start_with_limits(
        path: &Path,
        status: Arc<LatestSlot<StatusSnapshot>>,
        queue_capacity: usize,
        limits: ServerLimits,
    ) -> Result<(ControlServer, ControlInbox), ControlError> {
        prepare_socket_folder(path)?;
        clear_path(path)?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".tmp{}", std::process::id()));
        let tmp = PathBuf::from(tmp);
        let _ = std::fs::remove_file(&tmp);
        let listener = UnixListener::bind(&tmp).map_err(io_err(path, "bind"))?;
        let setup = || -> Result<(), ControlError> {
            std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o600))
                .map_err(io_err(path, "chmod 0600"))?;
            std::fs::rename(&tmp, path).map_err(io_err(path, "rename into place"))?;
            listener
                .set_nonblocking(true)
                .map_err(io_err(path, "set non-blocking"))
        };
        if let Err(e) = setup() {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        let (handler, inbox) = Handler::new(status, queue_capacity);
        let stop = Arc::new(AtomicBool::new(false));
        let tstop = stop.clone();
        let thread = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || serve(listener, handler, tstop, limits))
            .map_err(io_err(path, "spawn server thread"))?;
        Ok((
            ControlServer {
                path: path.to_path_buf(),
                stop,
                thread: Some(thread),
            },
            inbox,
        ))
    }

    /// The socket path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Stop the thread and remove the socket.
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.thread.take() {
            let _ = h.join();
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl Drop for ControlServer {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// What a connection thread and the accept thread share.
#[derive(Default)]
struct ConnShared {
    /// ns after the accept of the last complete request line (0: none yet).
    last_line_ns: AtomicU64,
    /// Set by the accept thread before it shuts the reading side down.
    evicted: AtomicBool,
}

/// An occupied slot.
struct Conn {
    id: u64,
    /// A clone of the connection, to shut its reading side down (eviction, stop).
    stream: UnixStream,
    accepted: Instant,
    shared: Arc<ConnShared>,
}

impl Conn {
    fn age(&self, now: Instant) -> ConnAge {
        let open = now.saturating_duration_since(self.accepted);
        let last = Duration::from_nanos(self.shared.last_line_ns.load(Ordering::Acquire));
        ConnAge {
            open,
            since_last_line: open.saturating_sub(last),
        }
    }
}

type Table = Mutex<[Option<Conn>; MAX_CONNECTIONS]>;

fn lock(t: &Table) -> std::sync::MutexGuard<'_, [Option<Conn>; MAX_CONNECTIONS]> {
    t.lock().unwrap_or_else(PoisonError::into_inner)
}

fn serve(listener: UnixListener, handler: Handler, stop: Arc<AtomicBool>, limits: ServerLimits) {
    let handler = Arc::new(handler);
    let table: Arc<Table> = Arc::new(Mutex::new(std::array::from_fn(|_| None)));
    let ours = our_uid();
    let mut next_id = 0u64;
    while !stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                next_id += 1;
                let ctx = (&handler, &stop, &table);
                admit_connection(stream, next_id, ours, limits, ctx);
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    // Wake every connection thread blocked in a read.
    for c in lock(&table).iter().flatten() {
        let _ = c.stream.shutdown(Shutdown::Read);
    }
}

/// Write one refusal line without waiting on a client that does not read, then drop the stream.
fn refuse(mut stream: UnixStream, why: String) {
    let _ = stream.set_write_timeout(Some(REFUSAL_WRITE_TIMEOUT));
    let _ = write_response(&mut stream, &Response::err(why));
}

fn admit_connection(
    stream: UnixStream,
    id: u64,
    ours: u32,
    limits: ServerLimits,
    (handler, stop, table): (&Arc<Handler>, &Arc<AtomicBool>, &Arc<Table>),
) {
    // The folder's mode keeps other users out; this is the second lock on the door.
    match peer_uid(&stream) {
        Ok(uid) if peer_uid_allowed(uid, ours) => {}
        Ok(uid) => {
            return refuse(
                stream,
                format!("refused: client uid {uid} is neither the server's (uid {ours}) nor root"),
            )
        }
        Err(e) => {
            return refuse(
                stream,
                format!("refused: cannot read client credentials: {e}"),
            )
        }
    }
    let Ok(handle) = stream.try_clone() else {
        return refuse(stream, "busy: cannot serve this connection".into());
    };
    let now = Instant::now();
    let shared = Arc::new(ConnShared::default());
    let idx = {
        let mut t = lock(table);
        let ages: [Option<ConnAge>; MAX_CONNECTIONS] =
            std::array::from_fn(|i| t[i].as_ref().map(|c| c.age(now)));
        let idx = match admit(&ages, limits.eviction_grace) {
            Admission::Free(i) => i,
            Admission::Evict(i) => {
                if let Some(old) = t[i].take() {
                    old.shared.evicted.store(true, Ordering::Release);
                    let _ = old.stream.shutdown(Shutdown::Read);
                }
                i
            }
            Admission::Busy => {
                drop(t);
                return refuse(
                    stream,
                    format!(
                        "busy: {MAX_CONNECTIONS} connections opened within the last {} ms",
                        limits.eviction_grace.as_millis()
                    ),
                );
            }
        };
        t[idx] = Some(Conn {
            id,
            stream: handle,
            accepted: now,
            shared: shared.clone(),
        });
        idx
    };
    let (h, st, tb) = (handler.clone(), stop.clone(), table.clone());
    let deadline = now + limits.connection_deadline;
    let spawned = std::thread::Builder::new()
        .name("control-conn".into())
        .spawn(move || {
            // A failing connection only ends that connection.
            let _ = serve_connection(&stream, &h, &st, deadline, &shared, now);
            let mut t = lock(&tb);
            if t[idx].as_ref().is_some_and(|c| c.id == id) {
                t[idx] = None;
            }
        });
    if spawned.is_err() {
        let mut t = lock(table);
        if t[idx].as_ref().is_some_and(|c| c.id == id) {
            t[idx] = None;
        }
    }
}

fn write_response(w: &mut impl Write, r: &Response) -> io::Result<()> {
    let mut s =
        serde_json::to_string(r).unwrap_or_else(|_| r#"{"ok":false,"error":"internal"}"#.into());
    s.push('\n');
    w.write_all(s.as_bytes())?;
    w.flush()
}

/// What is left of `deadline` (`None`: it has passed).
fn remaining(deadline: Instant) -> Option<Duration> {
    let left = deadline.saturating_duration_since(Instant::now());
    (!left.is_zero()).then_some(left)
}

/// Serve one connection until EOF, a too-long line, eviction, stop, or its total `deadline`.
/// Every read and write is given only what is left of the deadline, so no pattern of sending
/// (a byte every few seconds, half a line, nothing) keeps the connection beyond it.
fn serve_connection(
    stream: &UnixStream,
    handler: &Handler,
    stop: &AtomicBool,
    deadline: Instant,
    shared: &ConnShared,
    accepted: Instant,
) -> io::Result<()> {
    stream.set_nonblocking(false)?;
    let mut w = stream;
    let mut buf = [0u8; MAX_LINE_BYTES + 1];
    let mut len = 0usize;
    let deadline_error = || {
        let _ = stream.set_write_timeout(Some(REFUSAL_WRITE_TIMEOUT));
        let _ = write_response(
            &mut &*stream,
            &Response::err(format!(
                "deadline: a connection may stay open at most {} ms; closed",
                deadline.saturating_duration_since(accepted).as_millis()
            )),
        );
    };
    let answer = |line: &[u8], w: &mut &UnixStream| -> io::Result<()> {
        shared.last_line_ns.store(
            u64::try_from(accepted.elapsed().as_nanos()).unwrap_or(u64::MAX),
            Ordering::Release,
        );
        let resp = match std::str::from_utf8(line) {
            Ok(l) if l.trim().is_empty() => return Ok(()),
            Ok(l) => handler.handle_line(l),
            Err(e) => Response::err(format!("request is not UTF-8 (byte {})", e.valid_up_to())),
        };
        let Some(left) = remaining(deadline) else {
            deadline_error();
            return Err(io::ErrorKind::TimedOut.into());
        };
        stream.set_write_timeout(Some(left))?;
        write_response(w, &resp)
    };
    loop {
        // Answer every complete line in the buffer.
        while let Some(nl) = buf[..len].iter().position(|&b| b == b'\n') {
            answer(&buf[..nl], &mut w)?;
            buf.copy_within(nl + 1..len, 0);
            len -= nl + 1;
        }
        if len > MAX_LINE_BYTES {
            let _ = stream.set_write_timeout(Some(REFUSAL_WRITE_TIMEOUT));
            write_response(
                &mut w,
                &Response::err(format!("request line longer than {MAX_LINE_BYTES} bytes")),
            )?;
            drain(stream, &mut buf, deadline);
            return Ok(());
        }
        if stop.load(Ordering::Acquire) {
            return Ok(());
        }
        let Some(left) = remaining(deadline) else {
            deadline_error();
            return Ok(());
        };
        stream.set_read_timeout(Some(left))?;
        match (&mut w).read(&mut buf[len..]) {
            Ok(0) => {
                if shared.evicted.load(Ordering::Acquire) {
                    let _ = stream.set_write_timeout(Some(REFUSAL_WRITE_TIMEOUT));
                    return write_response(
                        &mut w,
                        &Response::err(format!(
                            "evicted: all {MAX_CONNECTIONS} connections were taken and this one \
                             had gone longest without a complete request"
                        )),
                    );
                }
                // EOF: a last line without its newline is still a request.
                if len > 0 && !stop.load(Ordering::Acquire) {
                    answer(&buf[..len], &mut w)?;
                }
                return Ok(());
            }
            Ok(n) => len += n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {} // the loop checks the deadline
            Err(e) => return Err(e),
        }
    }
}

/// After a refusal: stop sending, then read and discard what the client still sends, for at most
/// [`REFUSAL_WRITE_TIMEOUT`] (and never past `deadline`), so that closing with unread input does
/// not turn into a reset that could hide the refusal line from the client.
fn drain(stream: &UnixStream, buf: &mut [u8], deadline: Instant) {
    let _ = stream.shutdown(Shutdown::Write);
    let until = deadline.min(Instant::now() + REFUSAL_WRITE_TIMEOUT);
    let mut r = stream;
    while let Some(left) = remaining(until) {
        if stream.set_read_timeout(Some(left)).is_err() {
            return;
        }
        match r.read(buf) {
            Ok(0) | Err(_) => return,
            Ok(_) => {}
        }
    }
}

/// Send one request to the server at `socket_path` and return its response (the
/// `imagineuav instruct "..."` client). The server's uid is checked (`SO_PEERCRED`: ours or
/// root) before anything is sent.
///
/// # Errors
/// [`ControlError::ForeignServer`] (another user's server), [`ControlError::Io`] (no server,
/// timeout), [`ControlError::Protocol`] (bad response line).
pub fn client_request(socket_path: &Path, request: &Request) -> Result<Response, ControlError> {
    let p = socket_path;
    let stream = UnixStream::connect(p).map_err(io_err(p, "connect"))?;
    let server_uid = peer_uid(&stream).map_err(io_err(p, "read the server's uid (SO_PEERCRED)"))?;
    check_server_uid(p, server_uid, our_uid())?;
    stream
        .set_read_timeout(Some(IO_TIMEOUT))
        .map_err(io_err(p, "set timeout"))?;
    stream
        .set_write_timeout(Some(IO_TIMEOUT))
        .map_err(io_err(p, "set timeout"))?;
    let mut w = stream.try_clone().map_err(io_err(p, "clone stream"))?;
    let mut line = serde_json::to_string(request).map_err(|e| ControlError::Protocol {
        path: p.to_path_buf(),
        what: e.to_string(),
    })?;
    line.push('\n');
    w.write_all(line.as_bytes()).map_err(io_err(p, "send"))?;
    let mut resp = String::new();
    BufReader::new(stream)
        .take(1 << 20)
        .read_line(&mut resp)
        .map_err(io_err(p, "receive"))?;
    serde_json::from_str(resp.trim()).map_err(|e| ControlError::Protocol {
        path: p.to_path_buf(),
        what: format!("{e} in {:?}", resp.trim()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: Duration = Duration::from_millis(250);

    fn age(open_ms: u64, since_line_ms: u64) -> Option<ConnAge> {
        Some(ConnAge {
            open: Duration::from_millis(open_ms),
            since_last_line: Duration::from_millis(since_line_ms),
        })
    }

    #[test]
    fn admission_takes_a_free_slot_first() {
        assert_eq!(admit(&[None, None], G), Admission::Free(0));
        assert_eq!(admit(&[age(9000, 9000), None], G), Admission::Free(1));
    }

    #[test]
    fn admission_evicts_the_connection_longest_without_a_line() {
        // a status poller (lines every 100 ms) and three trickling clients
        let slots = [
            age(4000, 80),
            age(3000, 3000),
            age(4500, 4500),
            age(600, 600),
        ];
        assert_eq!(admit(&slots, G), Admission::Evict(2));
        // ties go to the older connection
        let slots = [age(700, 500), age(900, 500)];
        assert_eq!(admit(&slots, G), Admission::Evict(1));
        // every connection is a poller: the stalest poller still goes
        let slots = [age(2000, 50), age(2000, 90), age(2000, 10)];
        assert_eq!(admit(&slots, G), Admission::Evict(1));
    }

    #[test]
    fn admission_spares_connections_within_the_grace_period() {
        let slots = [age(100, 100), age(249, 249), age(10, 10), age(300, 0)];
        assert_eq!(admit(&slots, G), Admission::Evict(3));
        let flood = [age(100, 100), age(249, 249), age(10, 10), age(0, 0)];
        assert_eq!(admit(&flood, G), Admission::Busy);
        assert_eq!(admit(&[], G), Admission::Busy);
    }

    #[test]
    fn instruct_without_an_inference_worker_is_an_error() {
        let status = Arc::new(LatestSlot::new(StatusSnapshot::default()));
        status.publish(StatusSnapshot {
            imagination_off: true,
            ..StatusSnapshot::default()
        });
        let (h, inbox) = Handler::new(status, 4);
        let r = h.handle_line(r#"{"cmd":"instruct","text":"go"}"#);
        assert!(!r.ok, "{r:?}");
        assert!(r.error.unwrap().contains("no inference worker"));
        assert_eq!(inbox.try_recv(), None, "nothing queued");
        assert!(
            h.handle_line(r#"{"cmd":"land"}"#).ok,
            "land is still served"
        );
    }

    #[test]
    fn instructions_leave_room_for_hold_and_land() {
        let status = Arc::new(LatestSlot::new(StatusSnapshot::default()));
        let (h, inbox) = Handler::new(status, 4);
        let instruct = r#"{"cmd":"instruct","text":"go"}"#;
        assert!(h.handle_line(instruct).ok);
        assert!(h.handle_line(instruct).ok);
        let r = h.handle_line(instruct);
        assert!(
            !r.ok
                && r.error
                    .as_deref()
                    .is_some_and(|e| e.contains("kept for hold"))
        );
        assert!(h.handle_line(r#"{"cmd":"hold"}"#).ok);
        assert!(h.handle_line(r#"{"cmd":"land"}"#).ok);
        assert!(!h.handle_line(r#"{"cmd":"land"}"#).ok, "the queue is full");
        assert!(inbox.try_recv().is_some());
        assert!(h.handle_line(r#"{"cmd":"land"}"#).ok);
    }
}
