//! The local control interface: JSON lines on a Unix socket (mode 0600).
//!
//! ## Protocol
//! One JSON object per line each way. Requests:
//! `{"cmd":"instruct","text":"..."}`, `{"cmd":"status"}`, `{"cmd":"hold"}`, `{"cmd":"land"}`.
//! Responses: `{"ok":true, ...}` (`instruction_id` for `instruct`, `status` for `status`) or
//! `{"ok":false,"error":"..."}`. Several requests may share a connection. A malformed line gets an
//! error response, never a panic; a line over [`MAX_LINE_BYTES`] closes the connection after the
//! error response.
//!
//! ## Threads
//! [`ControlServer`] runs its own (normal-priority) accept thread and one short-lived thread per
//! connection (at most [`MAX_CONNECTIONS`]). It hands `instruct`/`hold`/`land` to
//! the executive as [`ControlCommand`]s through a bounded lock-free queue ([`ControlInbox`]; full ->
//! `{"ok":false,"error":"busy ..."}`) that the executive polls with `try_recv` and never blocks
//! on, and answers `status` from a [`LatestSlot<StatusSnapshot>`] the executive publishes.
//!
//! ## Socket safety
//! The socket is bound under a temporary name in the same folder, `chmod 0600`, then renamed into
//! place, so the final path never exists with looser permissions. An existing path that is not a
//! socket is refused; an existing socket with a live server behind it is refused; a stale socket
//! (connection refused) is removed.

use crate::failsafe::{FailsafeMode, OffboardState};
use crate::slot::LatestSlot;
use crossbeam::queue::ArrayQueue;
use serde::{Deserialize, Serialize};
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Longest request line accepted, bytes.
pub const MAX_LINE_BYTES: usize = 8192;
/// Longest instruction accepted, bytes.
pub const MAX_INSTRUCTION_BYTES: usize = 2000;
/// Connections served at once (each on its own short-lived thread, so an idle client cannot
/// delay another client's `hold`); more are answered `busy` and closed.
pub const MAX_CONNECTIONS: usize = 4;
/// A connection idle this long is closed.
pub const IO_TIMEOUT: Duration = Duration::from_secs(5);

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
        })
    }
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
    /// An I/O error (bind, chmod, rename, connect, read, write).
    #[error("control socket {path}: {what}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The cause.
        source: io::Error,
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
}

impl Handler {
    /// A handler queueing into a new queue of `capacity`, answering status from `status`.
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
                if text.len() > MAX_INSTRUCTION_BYTES {
                    return Response::err(format!(
                        "instruct: text is {} bytes, at most {MAX_INSTRUCTION_BYTES}",
                        text.len()
                    ));
                }
                let id = self.next_id.fetch_add(1, Ordering::Relaxed);
                ControlCommand::Instruct { id, text }
            }
            Request::Hold => ControlCommand::Hold,
            Request::Land => ControlCommand::Land,
        };
        let id = match &cmd {
            ControlCommand::Instruct { id, .. } => Some(*id),
            _ => None,
        };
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
    /// Bind `path` (mode 0600) and start the server thread (named `control`).
    ///
    /// # Errors
    /// [`ControlError::NotASocket`], [`ControlError::InUse`], [`ControlError::Io`] naming the path.
    pub fn start(
        path: &Path,
        status: Arc<LatestSlot<StatusSnapshot>>,
        queue_capacity: usize,
    ) -> Result<(ControlServer, ControlInbox), ControlError> {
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
            .spawn(move || serve(listener, handler, tstop))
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

fn serve(listener: UnixListener, handler: Handler, stop: Arc<AtomicBool>) {
    let handler = Arc::new(handler);
    let active = Arc::new(AtomicUsize::new(0));
    while !stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((mut stream, _)) => {
                if active.load(Ordering::Acquire) >= MAX_CONNECTIONS {
                    let _ = stream.set_write_timeout(Some(IO_TIMEOUT));
                    let _ = write_response(
                        &mut stream,
                        &Response::err(format!("busy: {MAX_CONNECTIONS} connections open")),
                    );
                    continue;
                }
                active.fetch_add(1, Ordering::AcqRel);
                let (h, st, act) = (handler.clone(), stop.clone(), active.clone());
                let spawned = std::thread::Builder::new()
                    .name("control-conn".into())
                    .spawn(move || {
                        // A failing connection only ends that connection.
                        let _ = serve_connection(stream, &h, &st);
                        act.fetch_sub(1, Ordering::AcqRel);
                    });
                if spawned.is_err() {
                    active.fetch_sub(1, Ordering::AcqRel);
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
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

fn serve_connection(stream: UnixStream, handler: &Handler, stop: &AtomicBool) -> io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(IO_TIMEOUT))?;
    stream.set_write_timeout(Some(IO_TIMEOUT))?;
    let mut w = stream.try_clone()?;
    let mut r = BufReader::new(stream);
    let mut buf = Vec::with_capacity(256);
    while !stop.load(Ordering::Acquire) {
        buf.clear();
        let n = (&mut r)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut buf)?;
        if n == 0 {
            return Ok(()); // EOF
        }
        if buf.last() != Some(&b'\n') && n > MAX_LINE_BYTES {
            write_response(
                &mut w,
                &Response::err(format!("request line longer than {MAX_LINE_BYTES} bytes")),
            )?;
            return Ok(());
        }
        let resp = match std::str::from_utf8(&buf) {
            Ok(line) if line.trim().is_empty() => continue,
            Ok(line) => handler.handle_line(line),
            Err(e) => Response::err(format!("request is not UTF-8 (byte {})", e.valid_up_to())),
        };
        write_response(&mut w, &resp)?;
    }
    Ok(())
}

/// Send one request to the server at `socket_path` and return its response (the
/// `imagineuav instruct "..."` client).
///
/// # Errors
/// [`ControlError::Io`] (no server, timeout), [`ControlError::Protocol`] (bad response line).
pub fn client_request(socket_path: &Path, request: &Request) -> Result<Response, ControlError> {
    let p = socket_path;
    let stream = UnixStream::connect(p).map_err(io_err(p, "connect"))?;
    stream
        .set_read_timeout(Some(IO_TIMEOUT))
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
