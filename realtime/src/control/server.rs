//! The control socket's server: the accept thread, the connection table with its admission
//! rule (eviction of the slowest open connection), the per-connection total deadline, and the
//! socket's safe creation. The protocol, the request handler and the client are in the parent
//! module ([`crate::control`]).

use super::*;

/// Limits of a [`ControlServer`]; the default is what `fly` uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerLimits {
    /// Total time a connection may stay open ([`CONNECTION_DEADLINE`]).
    pub connection_deadline: Duration,
    /// A connection younger than this is never evicted ([`EVICTION_GRACE`]).
    pub eviction_grace: Duration,
    /// `hold`/`land` reply once acted on, waiting this long at most ([`CONFIRM_WITHIN`]);
    /// `None`: once queued (tests of the queue alone, without a loop).
    pub confirm_within: Option<Duration>,
}

impl Default for ServerLimits {
    fn default() -> Self {
        ServerLimits {
            connection_deadline: CONNECTION_DEADLINE,
            eviction_grace: EVICTION_GRACE,
            confirm_within: Some(CONFIRM_WITHIN),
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
        let handler = handler.with_confirmation(limits.confirm_within);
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
