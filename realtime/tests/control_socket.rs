//! The control socket: round trips of every request, 0600 permissions, malformed input, refusal
//! of a non-socket path, stale-socket cleanup, a live server not replaced; and the defences of
//! `docs/security.md` ("Control socket"): the 0700 folder and the refusal of a bad one, the
//! server's uid checked by the client (a squatter of another uid gets nothing), the total
//! connection deadline, and `land`/`hold`/`status` served while slow clients hold every slot.

use realtime::control::*;
use realtime::failsafe::{FailsafeMode, OffboardState};
use realtime::slot::LatestSlot;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A temporary folder with mode 0700 (`tempfile::tempdir` gives 0777 less the umask, which the
/// server refuses).
fn private_tempdir() -> tempfile::TempDir {
    tempfile::Builder::new()
        .permissions(std::fs::Permissions::from_mode(0o700))
        .tempdir()
        .unwrap()
}

/// A server whose `hold`/`land` replies come once queued (`confirm_within: None`): these tests
/// look at the queue itself, with no loop to act on it. The confirmed replies `fly` serves are
/// tested below with a stand-in loop.
fn start_queue_only(
    sock: &Path,
    status: Arc<LatestSlot<StatusSnapshot>>,
    cap: usize,
) -> Result<(ControlServer, ControlInbox), ControlError> {
    let limits = ServerLimits {
        confirm_within: None,
        ..ServerLimits::default()
    };
    ControlServer::start_with_limits(sock, status, cap, limits)
}

fn status_slot() -> Arc<LatestSlot<StatusSnapshot>> {
    Arc::new(LatestSlot::new(StatusSnapshot::default()))
}

#[test]
fn round_trip_of_every_request() {
    let dir = private_tempdir();
    let sock = dir.path().join("ctl.sock");
    let status = status_slot();
    let (server, inbox) = start_queue_only(&sock, status.clone(), 8).unwrap();

    // Status before the executive published anything: an error, not a panic.
    let r = client_request(&sock, &Request::Status).unwrap();
    assert!(!r.ok);
    assert!(r.error.unwrap().contains("no status"));

    status.publish(StatusSnapshot {
        time_ns: 42,
        mode: FailsafeMode::KeepLastReference,
        offboard: OffboardState::Active,
        armed: true,
        p_enu_m: [1.0, 2.0, 3.0],
        ticks: 1000,
        ..StatusSnapshot::default()
    });
    let r = client_request(&sock, &Request::Status).unwrap();
    assert!(r.ok, "{r:?}");
    let s = r.status.unwrap();
    assert_eq!(s["mode"], "keep_last_reference");
    assert_eq!(s["offboard"], "active");
    assert_eq!(s["armed"], true);
    assert_eq!(s["p_enu_m"], serde_json::json!([1.0, 2.0, 3.0]));
    assert_eq!(s["ticks"], 1000);

    let text = "fly through the corridor and rise above the shelf";
    let r = client_request(&sock, &Request::Instruct { text: text.into() }).unwrap();
    assert!(r.ok);
    assert_eq!(r.instruction_id, Some(1));
    let r = client_request(&sock, &Request::Hold).unwrap();
    assert!(r.ok && r.instruction_id.is_none());
    let r = client_request(&sock, &Request::Land).unwrap();
    assert!(r.ok);
    assert_eq!(
        inbox.try_recv(),
        Some(ControlCommand::Instruct {
            id: 1,
            text: text.into()
        })
    );
    assert_eq!(inbox.try_recv(), Some(ControlCommand::Hold));
    assert_eq!(inbox.try_recv(), Some(ControlCommand::Land));
    assert_eq!(inbox.try_recv(), None);
    server.shutdown();
    assert!(!sock.exists(), "socket removed at shutdown");
}

#[test]
fn socket_is_mode_0600() {
    let dir = private_tempdir();
    let sock = dir.path().join("perm.sock");
    let (server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let meta = std::fs::symlink_metadata(&sock).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    // No temporary name left behind.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    drop(server);
}

fn raw_exchange(sock: &std::path::Path, payload: &[u8]) -> Vec<serde_json::Value> {
    let mut s = UnixStream::connect(sock).unwrap();
    s.write_all(payload).unwrap();
    s.shutdown(std::net::Shutdown::Write).unwrap();
    BufReader::new(s)
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect()
}

#[test]
fn malformed_input_gets_error_responses_and_the_server_survives() {
    let dir = private_tempdir();
    let sock = dir.path().join("bad.sock");
    let (_server, inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let payload: &[u8] = b"not json\n{\"cmd\":\"fly\"}\n{\"cmd\":\"instruct\"}\n{\"cmd\":\"instruct\",\"text\":\"   \"}\n\
        {\"cmd\":\"hold\",\"extra\":1}\n[1,2]\n\xff\xfe\n\n{\"cmd\":\"hold\"}\n";
    let rs = raw_exchange(&sock, payload);
    assert_eq!(rs.len(), 8, "{rs:?}");
    for r in &rs[..7] {
        assert_eq!(r["ok"], false, "{r}");
        assert!(r["error"].as_str().unwrap().len() > 3);
    }
    assert!(rs[3]["error"].as_str().unwrap().contains("empty"));
    assert!(rs[6]["error"].as_str().unwrap().contains("UTF-8"));
    assert_eq!(rs[7]["ok"], true);
    assert_eq!(inbox.try_recv(), Some(ControlCommand::Hold));
    assert_eq!(inbox.try_recv(), None);

    // Too long a line: error, connection closed; the server still answers afterwards.
    let mut long = vec![b'a'; MAX_LINE_BYTES + 100];
    long.push(b'\n');
    let rs = raw_exchange(&sock, &long);
    assert_eq!(rs.len(), 1);
    assert!(rs[0]["error"].as_str().unwrap().contains("longer"));
    let big = "x".repeat(MAX_INSTRUCTION_BYTES + 1);
    let r = client_request(&sock, &Request::Instruct { text: big }).unwrap();
    assert!(!r.ok && r.error.unwrap().contains("at most"));
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn full_queue_answers_busy_and_never_blocks() {
    let dir = private_tempdir();
    let sock = dir.path().join("busy.sock");
    let (_server, inbox) = start_queue_only(&sock, status_slot(), 2).unwrap();
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    let r = client_request(&sock, &Request::Land).unwrap();
    assert!(!r.ok && r.error.unwrap().starts_with("busy"));
    assert!(inbox.try_recv().is_some());
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn refuses_a_path_that_is_not_a_socket_and_a_live_server() {
    let dir = private_tempdir();
    let file = dir.path().join("plain");
    std::fs::write(&file, b"keep me").unwrap();
    let e = start_queue_only(&file, status_slot(), 4).err().unwrap();
    assert!(matches!(e, ControlError::NotASocket { .. }), "{e}");
    assert!(e.to_string().contains("plain"));
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");

    let sock = dir.path().join("live.sock");
    let (_server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let e = start_queue_only(&sock, status_slot(), 4).err().unwrap();
    assert!(matches!(e, ControlError::InUse { .. }), "{e}");
    assert!(
        client_request(&sock, &Request::Hold).unwrap().ok,
        "first server untouched"
    );
}

#[test]
fn removes_a_stale_socket() {
    let dir = private_tempdir();
    let sock = dir.path().join("stale.sock");
    drop(UnixListener::bind(&sock).unwrap()); // leaves the file, nobody listening
    assert!(sock.exists());
    let (_server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn client_reports_a_missing_server_as_an_error() {
    let dir = private_tempdir();
    let e = client_request(&dir.path().join("none.sock"), &Request::Status)
        .err()
        .unwrap();
    assert!(e.to_string().contains("none.sock"), "{e}");
}

#[test]
fn request_json_shape() {
    let j = serde_json::to_string(&Request::Instruct { text: "go".into() }).unwrap();
    assert_eq!(j, r#"{"cmd":"instruct","text":"go"}"#);
    assert_eq!(
        serde_json::to_string(&Request::Status).unwrap(),
        r#"{"cmd":"status"}"#
    );
}

#[test]
fn an_idle_client_does_not_delay_another_clients_hold() {
    let dir = private_tempdir();
    let sock = dir.path().join("idle.sock");
    let (_server, inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let _idle = UnixStream::connect(&sock).unwrap(); // connects, sends nothing
    let mut partial = UnixStream::connect(&sock).unwrap();
    partial.write_all(b"{\"cmd\":").unwrap(); // half a line
    let t0 = std::time::Instant::now();
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    // Not a timing assertion on the hot path: only that it did not wait for the 5 s idle timeout.
    assert!(t0.elapsed() < IO_TIMEOUT, "hold waited for an idle client");
    assert_eq!(inbox.try_recv(), Some(ControlCommand::Hold));
}

// ---- the private folder ----

fn mode_of(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).unwrap().permissions().mode() & 0o7777
}

#[test]
fn start_creates_the_socket_folder_with_mode_0700() {
    let dir = private_tempdir();
    let folder = dir.path().join("imagineuav");
    let sock = folder.join("control.sock");
    let (server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let meta = std::fs::symlink_metadata(&folder).unwrap();
    assert!(meta.is_dir());
    assert_eq!(mode_of(&folder), 0o700);
    assert_eq!(meta.uid(), our_uid());
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
    server.shutdown();
    // a second start reuses the (good) folder
    let (_server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
}

#[test]
fn a_folder_open_to_group_or_others_is_refused() {
    let dir = private_tempdir();
    for mode in [0o755, 0o770, 0o1777, 0o701] {
        let folder = dir.path().join(format!("open{mode:o}"));
        std::fs::create_dir(&folder).unwrap();
        std::fs::set_permissions(&folder, std::fs::Permissions::from_mode(mode)).unwrap();
        let e = start_queue_only(&folder.join("c.sock"), status_slot(), 4)
            .err()
            .unwrap();
        assert!(matches!(e, ControlError::UnsafeFolder { .. }), "{e}");
        let s = e.to_string();
        assert!(
            s.contains(&folder.display().to_string()) && s.contains(&format!("{mode:04o}")),
            "{s}"
        );
        assert!(!folder.join("c.sock").exists(), "nothing bound there");
        assert_eq!(mode_of(&folder), mode, "the folder is not changed");
    }
    // a link to a good folder is not a folder of ours
    let good = dir.path().join("good");
    std::fs::create_dir(&good).unwrap();
    std::fs::set_permissions(&good, std::fs::Permissions::from_mode(0o700)).unwrap();
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&good, &link).unwrap();
    let e = start_queue_only(&link.join("c.sock"), status_slot(), 4)
        .err()
        .unwrap();
    assert!(e.to_string().contains("symbolic link"), "{e}");
    // a missing parent is an error naming the folder, not a silent mkdir -p
    let deep = dir.path().join("no/such/folder/c.sock");
    let e = start_queue_only(&deep, status_slot(), 4).err().unwrap();
    assert!(e.to_string().contains("no/such/folder"), "{e}");
}

#[test]
fn a_folder_of_another_user_is_refused() {
    // The rule itself (any uid) is unit-tested in control::access; here a real folder, which
    // needs root to give it away.
    if our_uid() != 0 {
        eprintln!(
            "a_folder_of_another_user_is_refused: not root, only the 0700 own-folder case ran"
        );
    }
    let dir = private_tempdir();
    let folder = dir.path().join("theirs");
    std::fs::create_dir(&folder).unwrap();
    std::fs::set_permissions(&folder, std::fs::Permissions::from_mode(0o700)).unwrap();
    if our_uid() == 0 {
        std::os::unix::fs::chown(&folder, Some(NOBODY), Some(NOBODY)).unwrap();
        let e = start_queue_only(&folder.join("c.sock"), status_slot(), 4)
            .err()
            .unwrap();
        let s = e.to_string();
        assert!(
            s.contains("theirs") && s.contains(&format!("uid {NOBODY}")) && s.contains("0700"),
            "{s}"
        );
    } else {
        assert!(start_queue_only(&folder.join("c.sock"), status_slot(), 4).is_ok());
    }
}

#[test]
fn shipped_configs_keep_the_socket_out_of_shared_folders() {
    for name in ["sim", "px4_sitl", "orin_nx"] {
        let file = realtime::config::configs_dir().join(format!("{name}.toml"));
        let cfg = realtime::config::Config::load(&file).unwrap();
        let p = &cfg.control.socket_path;
        let folder = p.parent().unwrap();
        assert!(
            folder != Path::new("/tmp") && folder != Path::new("/var/tmp"),
            "{name}: {}",
            p.display()
        );
        let text = std::fs::read_to_string(&file).unwrap();
        if !text
            .lines()
            .any(|l| l.trim_start().starts_with("socket_path"))
        {
            assert_eq!(p, &default_socket_path(), "{name}: the key's default");
        }
    }
    // and the default is a private folder
    let d = default_socket_path();
    assert!(d.parent().unwrap().to_string_lossy().contains("imagineuav"));
}

// ---- whom the client believes ----

const NOBODY: u32 = 65534;

/// Run `f` on a thread whose *effective* uid is `uid` (raw `setresuid` changes only the calling
/// thread's credentials; glibc's wrapper would change every thread). `None` without CAP_SETUID.
fn on_a_thread_as<T: Send + 'static>(
    uid: u32,
    f: impl FnOnce() -> T + Send + 'static,
) -> Option<T> {
    std::thread::spawn(move || {
        // SAFETY: setresuid takes three integers and touches no memory of ours; -1 keeps the real
        // and saved uids. Issued as a raw syscall it changes only this thread, which ends with `f`.
        let rc = unsafe { libc::syscall(libc::SYS_setresuid, -1i64, i64::from(uid), -1i64) };
        (rc == 0).then(f)
    })
    .join()
    .unwrap()
}

#[test]
fn the_client_reads_the_servers_uid_from_a_real_socket() {
    let dir = private_tempdir();
    let sock = dir.path().join("cred.sock");
    let (_server, _inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    let s = UnixStream::connect(&sock).unwrap();
    assert_eq!(
        peer_uid(&s).unwrap(),
        our_uid(),
        "SO_PEERCRED is our own uid"
    );
    assert!(check_server_uid(&sock, peer_uid(&s).unwrap(), our_uid()).is_ok());
    drop(s);
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn a_squatting_server_of_another_uid_gets_nothing_from_the_client() {
    // A squatter: a server of uid 65534 listening at the path in a shared folder (the old
    // /tmp/imagineuav-sitl.sock), answering `{"ok":true}` to whatever it is sent. (The outer
    // folder is 0755, so the other uid can reach the shared one.)
    let dir = tempfile::tempdir().unwrap();
    let shared = dir.path().join("shared");
    std::fs::create_dir(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let sock = shared.join("imagineuav-sitl.sock");
    let bind_at = sock.clone();
    let Some(listener) = on_a_thread_as(NOBODY, move || UnixListener::bind(&bind_at).unwrap())
    else {
        // Without CAP_SETUID the same check runs on a simulated uid in control::access's tests.
        eprintln!("a_squatting_server_...: no CAP_SETUID, the real foreign server was not run");
        return;
    };
    std::fs::set_permissions(&sock, std::fs::Permissions::from_mode(0o777)).unwrap();
    let squatter = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.write_all(b"{\"ok\":true}\n");
        let mut got = Vec::new();
        let _ = s.read_to_end(&mut got);
        got
    });
    let e = client_request(&sock, &Request::Land).err().unwrap();
    assert!(
        matches!(
            e,
            ControlError::ForeignServer {
                server_uid: NOBODY,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("uid 65534"), "{e}");
    assert!(
        squatter.join().unwrap().is_empty(),
        "the squatter read nothing"
    );
}

#[test]
fn the_server_refuses_a_client_of_another_uid() {
    // The folder (0700) already keeps other users out; loosen it after start to reach the
    // server's own check, as a misconfigured folder would.
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("ours");
    let sock = folder.join("c.sock");
    let (_server, inbox) = start_queue_only(&sock, status_slot(), 4).unwrap();
    std::fs::set_permissions(&folder, std::fs::Permissions::from_mode(0o711)).unwrap();
    std::fs::set_permissions(&sock, std::fs::Permissions::from_mode(0o666)).unwrap();
    let at = sock.clone();
    let Some(answer) = on_a_thread_as(NOBODY, move || {
        let mut s = UnixStream::connect(&at).unwrap();
        let _ = s.write_all(b"{\"cmd\":\"land\"}\n");
        let mut got = String::new();
        let _ = BufReader::new(s).read_line(&mut got);
        got
    }) else {
        eprintln!("the_server_refuses_...: no CAP_SETUID, only the rule's unit test ran");
        return;
    };
    assert!(
        answer.contains("refused") && answer.contains("uid 65534"),
        "{answer:?}"
    );
    assert_eq!(inbox.try_recv(), None, "the land was not queued");
}

// ---- nobody holds a slot for long, and land always gets through ----

/// Clients that each send half a request line and then one byte every `period`, never a newline.
struct SlowClients {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Vec<UnixStream>>>,
}

impl SlowClients {
    /// Open `n` slow clients and return once the server has accepted them all: the listen queue
    /// is first in, first out, so the clients beyond [`MAX_CONNECTIONS`] (which find every slot
    /// taken by clients inside their grace period) have been answered `busy`.
    fn open(sock: &Path, n: usize, period: Duration) -> SlowClients {
        let mut streams: Vec<UnixStream> = (0..n)
            .map(|_| {
                let mut s = UnixStream::connect(sock).unwrap();
                let _ = s.write_all(b"{\"cmd\":");
                s
            })
            .collect();
        for s in &streams[MAX_CONNECTIONS..] {
            s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
            let mut line = String::new();
            let _ = BufReader::new(s).read_line(&mut line);
            assert!(line.contains("busy"), "{line:?}");
        }
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let thread = std::thread::spawn(move || {
            while !st.load(Ordering::Acquire) {
                for s in &mut streams {
                    let _ = s.write_all(b" "); // a closed one fails: fine
                }
                std::thread::sleep(period);
            }
            streams
        });
        SlowClients {
            stop,
            thread: Some(thread),
        }
    }

    /// Stop trickling and end each request line; what each client received (a client still
    /// served gets the error for its malformed line, then EOF).
    fn finish(mut self) -> Vec<String> {
        self.stop.store(true, Ordering::Release);
        let streams = self.thread.take().unwrap().join().unwrap();
        streams
            .into_iter()
            .map(|mut s| {
                let _ = s.shutdown(std::net::Shutdown::Write);
                s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
                let mut got = Vec::new();
                let _ = s.read_to_end(&mut got);
                String::from_utf8_lossy(&got).into_owned()
            })
            .collect()
    }
}

impl Drop for SlowClients {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[test]
fn slow_clients_in_every_slot_cannot_lock_out_land_hold_or_status() {
    let dir = private_tempdir();
    let sock = dir.path().join("slow.sock");
    let status = status_slot();
    status.publish(StatusSnapshot::default());
    let limits = ServerLimits {
        eviction_grace: Duration::from_millis(50),
        confirm_within: None,      // no loop here: the reply once queued
        ..ServerLimits::default()  // the real 5 s total deadline: it must not be what saves us
    };
    let (_server, inbox) = ControlServer::start_with_limits(&sock, status, 8, limits).unwrap();
    let slow = SlowClients::open(&sock, MAX_CONNECTIONS + 2, Duration::from_millis(200));
    std::thread::sleep(Duration::from_millis(150)); // every slot taken, each past its grace
    for (req, cmd) in [
        (Request::Land, Some(ControlCommand::Land)),
        (Request::Hold, Some(ControlCommand::Hold)),
        (Request::Status, None),
    ] {
        let t0 = Instant::now();
        let r = client_request(&sock, &req).unwrap();
        let took = t0.elapsed();
        eprintln!("{req:?} answered in {:.1} ms", took.as_secs_f64() * 1e3);
        assert!(r.ok, "{req:?}: {r:?}");
        assert!(
            took < Duration::from_millis(2500),
            "{req:?} took {took:?}: not served before the slow clients' 5 s deadline"
        );
        if cmd.is_some() {
            assert_eq!(inbox.try_recv(), cmd);
        } else {
            assert!(r.status.is_some());
        }
    }
    let got = slow.finish();
    let evicted = got.iter().filter(|g| g.contains("evicted")).count();
    assert!(evicted >= 1, "{got:?}");
    // the others were still served: their half line gets its error at EOF
    assert!(got[..MAX_CONNECTIONS]
        .iter()
        .all(|g| g.contains("evicted") || g.contains("malformed")));
}

#[test]
fn a_trickling_or_silent_client_is_cut_at_the_total_deadline() {
    let dir = private_tempdir();
    let sock = dir.path().join("deadline.sock");
    let deadline = Duration::from_millis(600);
    let limits = ServerLimits {
        connection_deadline: deadline,
        confirm_within: None,
        ..ServerLimits::default()
    };
    let (_server, _inbox) =
        ControlServer::start_with_limits(&sock, status_slot(), 4, limits).unwrap();
    let t0 = Instant::now();
    // a byte every 100 ms: a per-read timeout (the old 5 s) would never fire
    let trickle = UnixStream::connect(&sock).unwrap();
    let silent = UnixStream::connect(&sock).unwrap();
    let mut w = trickle.try_clone().unwrap();
    let writer = std::thread::spawn(move || {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(4) && w.write_all(b" ").is_ok() {
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    for (name, mut s) in [("trickling", trickle), ("silent", silent)] {
        let mut got = String::new();
        let _ = s.read_to_string(&mut got); // the server's error line, then EOF
        let took = t0.elapsed();
        eprintln!("{name} client cut after {:.0} ms", took.as_secs_f64() * 1e3);
        assert!(got.contains("deadline"), "{name}: {got:?}");
        assert!(
            took >= deadline - Duration::from_millis(20),
            "{name}: {took:?}"
        );
        assert!(took < Duration::from_secs(3), "{name}: {took:?}");
    }
    writer.join().unwrap();
}

// ---- honest replies: hold/land answered once acted on (what fly serves) ----

/// A stand-in for the loop: takes commands from the inbox and publishes what the real loop
/// publishes after acting on them (hold: `hold_seq`; land: `land_seq`, and `land_acked_seq`
/// when `autopilot_acks`, after `ack_delay`).
fn stand_in_loop(
    inbox: ControlInbox,
    status: Arc<LatestSlot<StatusSnapshot>>,
    autopilot_acks: bool,
    ack_delay: Duration,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut s = StatusSnapshot::default();
        status.publish(s);
        while !stop.load(Ordering::Relaxed) {
            match inbox.try_recv() {
                Some(ControlCommand::Hold) => {
                    s.hold_seq += 1;
                    status.publish(s);
                }
                Some(ControlCommand::Land) => {
                    s.land_seq += 1;
                    status.publish(s);
                    if autopilot_acks {
                        std::thread::sleep(ack_delay);
                        s.land_acked_seq = s.land_seq;
                        status.publish(s);
                    }
                }
                _ => std::thread::sleep(Duration::from_millis(2)),
            }
        }
    })
}

fn confirming_server(
    sock: &Path,
    status: Arc<LatestSlot<StatusSnapshot>>,
    within: Duration,
) -> (ControlServer, ControlInbox) {
    let limits = ServerLimits {
        confirm_within: Some(within),
        ..ServerLimits::default()
    };
    ControlServer::start_with_limits(sock, status, 8, limits).unwrap()
}

#[test]
fn land_replies_ok_only_after_the_autopilot_acknowledged_it() {
    let dir = private_tempdir();
    let sock = dir.path().join("honest.sock");
    let status = status_slot();
    let (_server, inbox) = confirming_server(&sock, status.clone(), Duration::from_secs(3));
    let stop = Arc::new(AtomicBool::new(false));
    let lp = stand_in_loop(
        inbox,
        status.clone(),
        true,
        Duration::from_millis(300),
        stop.clone(),
    );
    std::thread::sleep(Duration::from_millis(50));
    let t0 = Instant::now();
    let r = client_request(&sock, &Request::Land).unwrap();
    let took = t0.elapsed();
    assert!(r.ok, "{r:?}");
    assert!(
        took >= Duration::from_millis(300),
        "ok came before the acknowledgement ({took:?})"
    );
    let s = status.read().unwrap().value;
    assert_eq!((s.land_seq, s.land_acked_seq), (1, 1));
    let r = client_request(&sock, &Request::Hold).unwrap();
    assert!(r.ok, "{r:?}");
    assert_eq!(
        status.read().unwrap().value.hold_seq,
        1,
        "ok once the loop holds"
    );
    stop.store(true, Ordering::Relaxed);
    lp.join().unwrap();
}

#[test]
fn land_unacknowledged_by_the_autopilot_is_an_error_saying_so() {
    let dir = private_tempdir();
    let sock = dir.path().join("noack.sock");
    let status = status_slot();
    let (_server, inbox) = confirming_server(&sock, status.clone(), Duration::from_millis(400));
    let stop = Arc::new(AtomicBool::new(false));
    let lp = stand_in_loop(inbox, status, false, Duration::ZERO, stop.clone());
    std::thread::sleep(Duration::from_millis(50));
    let r = client_request(&sock, &Request::Land).unwrap();
    assert!(!r.ok, "{r:?}");
    let e = r.error.unwrap();
    assert!(e.contains("not acknowledged"), "{e}");
    stop.store(true, Ordering::Relaxed);
    lp.join().unwrap();
}

#[test]
fn hold_and_land_without_a_running_loop_are_errors_not_ok() {
    let dir = private_tempdir();
    let sock = dir.path().join("noloop.sock");
    let status = status_slot();
    let (_server, _inbox) = confirming_server(&sock, status.clone(), Duration::from_millis(300));
    // no status at all: the executive has not started
    let r = client_request(&sock, &Request::Land).unwrap();
    assert!(
        !r.ok && r.error.as_deref().unwrap().contains("not started"),
        "{r:?}"
    );
    // a status, but nobody acting on the queue (a hung loop)
    status.publish(StatusSnapshot::default());
    let r = client_request(&sock, &Request::Hold).unwrap();
    assert!(!r.ok, "{r:?}");
    assert!(
        r.error.as_deref().unwrap().contains("has not acted"),
        "{r:?}"
    );
}
