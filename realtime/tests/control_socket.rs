//! The control socket: round trips of every request, 0600 permissions, malformed input, refusal
//! of a non-socket path, stale-socket cleanup, a live server not replaced.

use realtime::control::*;
use realtime::failsafe::{FailsafeMode, OffboardState};
use realtime::slot::LatestSlot;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::sync::Arc;

fn status_slot() -> Arc<LatestSlot<StatusSnapshot>> {
    Arc::new(LatestSlot::new(StatusSnapshot::default()))
}

#[test]
fn round_trip_of_every_request() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("ctl.sock");
    let status = status_slot();
    let (server, inbox) = ControlServer::start(&sock, status.clone(), 8).unwrap();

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
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("perm.sock");
    let (server, _inbox) = ControlServer::start(&sock, status_slot(), 4).unwrap();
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
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("bad.sock");
    let (_server, inbox) = ControlServer::start(&sock, status_slot(), 4).unwrap();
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
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("busy.sock");
    let (_server, inbox) = ControlServer::start(&sock, status_slot(), 2).unwrap();
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    let r = client_request(&sock, &Request::Land).unwrap();
    assert!(!r.ok && r.error.unwrap().starts_with("busy"));
    assert!(inbox.try_recv().is_some());
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn refuses_a_path_that_is_not_a_socket_and_a_live_server() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain");
    std::fs::write(&file, b"keep me").unwrap();
    let e = ControlServer::start(&file, status_slot(), 4).err().unwrap();
    assert!(matches!(e, ControlError::NotASocket { .. }), "{e}");
    assert!(e.to_string().contains("plain"));
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");

    let sock = dir.path().join("live.sock");
    let (_server, _inbox) = ControlServer::start(&sock, status_slot(), 4).unwrap();
    let e = ControlServer::start(&sock, status_slot(), 4).err().unwrap();
    assert!(matches!(e, ControlError::InUse { .. }), "{e}");
    assert!(
        client_request(&sock, &Request::Hold).unwrap().ok,
        "first server untouched"
    );
}

#[test]
fn removes_a_stale_socket() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("stale.sock");
    drop(UnixListener::bind(&sock).unwrap()); // leaves the file, nobody listening
    assert!(sock.exists());
    let (_server, _inbox) = ControlServer::start(&sock, status_slot(), 4).unwrap();
    assert!(client_request(&sock, &Request::Land).unwrap().ok);
}

#[test]
fn client_reports_a_missing_server_as_an_error() {
    let dir = tempfile::tempdir().unwrap();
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
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("idle.sock");
    let (_server, inbox) = ControlServer::start(&sock, status_slot(), 4).unwrap();
    let _idle = UnixStream::connect(&sock).unwrap(); // connects, sends nothing
    let mut partial = UnixStream::connect(&sock).unwrap();
    partial.write_all(b"{\"cmd\":").unwrap(); // half a line
    let t0 = std::time::Instant::now();
    assert!(client_request(&sock, &Request::Hold).unwrap().ok);
    // Not a timing assertion on the hot path: only that it did not wait for the 5 s idle timeout.
    assert!(t0.elapsed() < IO_TIMEOUT, "hold waited for an idle client");
    assert_eq!(inbox.try_recv(), Some(ControlCommand::Hold));
}
