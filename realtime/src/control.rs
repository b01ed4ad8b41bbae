//! The local control interface: JSON lines on a Unix socket (mode 0600) in a private folder
//! (mode 0700).
//!
//! ## Protocol
//! One JSON object per line each way. Requests:
//! `{"cmd":"instruct","text":"..."}`, `{"cmd":"status"}`, `{"cmd":"hold"}`, `{"cmd":"land"}`.
//! Responses: `{"ok":true, ...}` (`instruction_id` for `instruct`, `status` for `status`) or
//! `{"ok":false,"error":"..."}`. `hold` and `land` are answered ok only once done, within
//! [`CONFIRM_WITHIN`]: `hold` once the loop holds, `land` once NAV_LAND was sent and the autopilot
//! acknowledged it (or the vehicle was already landing); otherwise the error says how far it got
//! (not started, not acted on by the loop, sent but not acknowledged). `instruct` without an
//! inference worker is an error. Several requests may share a connection, within its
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
mod server;

pub use access::{
    check_server_uid, default_socket_path, our_uid, peer_uid, peer_uid_allowed,
    prepare_socket_folder,
};
pub use server::{admit, Admission, ConnAge, ControlServer, ServerLimits};

use crate::slot::LatestSlot;
pub use crate::status::{link_json, StatusSnapshot};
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
/// How long `hold` and `land` wait for the loop to act on them (and, for `land`, for the
/// autopilot's acknowledgement of NAV_LAND) before the reply says they were not: within the
/// [`CONNECTION_DEADLINE`].
pub const CONFIRM_WITHIN: Duration = Duration::from_secs(3);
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
    confirm_within: Option<Duration>,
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
                confirm_within: None,
            },
            ControlInbox { q },
        )
    }

    /// `hold` and `land` reply only once the loop has acted on them (`hold`: the loop holds;
    /// `land`: NAV_LAND sent and acknowledged by the autopilot, or the vehicle already landing),
    /// waiting at most `within`; after that the reply is an error saying how far it got.
    /// `None` (the default of [`Handler::new`]): reply once queued, for tests of the queue.
    pub fn with_confirmation(mut self, within: Option<Duration>) -> Handler {
        self.confirm_within = within;
        self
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
        match self.confirm_within {
            Some(within) => self.push_confirmed(cmd, within),
            None => self.push(cmd, None),
        }
    }

    /// `hold` / `land`, replied to once the loop (and the autopilot) acted on it.
    fn push_confirmed(&self, cmd: ControlCommand, within: Duration) -> Response {
        use crate::mission::Phase;
        let name = if cmd == ControlCommand::Land {
            "land"
        } else {
            "hold"
        };
        let Some(before) = self.status.read().map(|s| s.value) else {
            return Response::err(format!(
                "{name}: the executive has not started (no status yet); nothing was sent"
            ));
        };
        if cmd == ControlCommand::Land && matches!(before.phase, Phase::Landing | Phase::Landed) {
            return Response::ok();
        }
        let queued = self.push(cmd.clone(), None);
        if !queued.ok {
            return queued;
        }
        let end = Instant::now() + within;
        loop {
            let now = self.status.read().map(|s| s.value).unwrap_or(before);
            let done = match cmd {
                ControlCommand::Land => {
                    now.land_acked_seq > before.land_acked_seq || matches!(now.phase, Phase::Landed)
                }
                _ => now.hold_seq > before.hold_seq,
            };
            if done {
                return Response::ok();
            }
            if Instant::now() >= end {
                let how_far = match cmd {
                    ControlCommand::Land if now.land_seq > before.land_seq => format!(
                        "NAV_LAND was sent but the autopilot has not acknowledged it within \
                         {:.1} s",
                        within.as_secs_f64()
                    ),
                    _ => format!(
                        "the loop has not acted on it within {:.1} s (mission phase {})",
                        within.as_secs_f64(),
                        now.phase.name()
                    ),
                };
                return Response::err(format!("{name}: {how_far}"));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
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
