//! The simulated PX4 on real wires, against an independent MAVLink implementation (pymavlink)
//! acting as the offboard computer: UDP (PX4 SITL convention, ephemeral ports) and a pty pair
//! (the serial path). Also: malformed bytes on the wire are counted and dropped, and a full
//! serial device never gets part of a frame.

#[path = "../../tests/src/oracle.rs"]
mod oracle;

use hil::px4sim::mavlink_peer::encode_frame;
use hil::px4sim::{
    spawn_realtime, RealtimeConfig, SimPx4Config, SimPx4Core, SimPx4Link, Transport,
};
use mavlink::dialects::common::*;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// COM_OF_LOSS_T of the simulated PX4: setpoint silence after which it leaves OFFBOARD [s]. PX4's
/// default (and `CommanderParams::default()`), set explicitly in [`realtime_config`].
const OF_LOSS_T_S: f64 = 1.0;

/// The offboard computer: a too-early OFFBOARD request, prestream, set mode, arm, take-off, stop
/// the stream, watch the failsafe in the heartbeat. Prints one JSON line.
///
/// The setpoint stream (50 Hz) and the 1 Hz heartbeat come from their own thread on a deadline
/// schedule (the next send is due one period after the previous due time, not after a sleep
/// that follows the work), as MAVSDK and MAVROS stream: parsing the ~130 messages/s PX4 sends
/// never delays a setpoint. Once it was the same loop (send, parse everything queued, sleep
/// 20 ms), and on a loaded 2-core machine its stream had a gap longer than COM_OF_LOSS_T, so the
/// vehicle left OFFBOARD before the stream was stopped. The largest interval between two
/// setpoints while streaming is reported (`max_sp_gap_s`) and checked against COM_OF_LOSS_T, so
/// a starved client is told apart from a simulator that leaves OFFBOARD too early.
const CLIENT: &str = r#"
import json, os, sys, threading, time, tty
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

class PtyLink(mavutil.mavfile):
    """The master side of a pty pair whose slave the simulated PX4 opens as its serial device."""
    def __init__(self):
        fd, self.slave_fd = os.openpty()
        tty.setraw(self.slave_fd)  # the line discipline the simulated PX4 reads through: raw
        os.set_blocking(fd, False)
        path = os.ttyname(self.slave_fd)
        mavutil.mavfile.__init__(self, fd, path, source_system=255, source_component=190)
        print("PTY " + path, flush=True)
    def recv(self, n=None):
        try:
            return os.read(self.fd, n or 4096)
        except (BlockingIOError, OSError):
            return b""
    def write(self, buf):
        buf = memoryview(bytes(buf))
        while buf:
            try:
                buf = buf[os.write(self.fd, buf):]
            except BlockingIOError:
                time.sleep(0.001)

kind, addr = sys.argv[1], sys.argv[2]
if kind == "udp":
    m = mavutil.mavlink_connection("udpin:" + addr, source_system=255, source_component=190)
else:
    m = PtyLink()
clock = time.monotonic
send_lock = threading.Lock()  # pymavlink's encoder (sequence number, signing) is not thread-safe
res = {}
hb = m.wait_heartbeat(timeout=10)
res["hb"] = [hb.type, hb.autopilot, hb.custom_mode, hb.get_srcSystem(), hb.get_srcComponent()]

class Stream(threading.Thread):
    """Setpoints at 50 Hz and a heartbeat at 1 Hz, each on its own deadline schedule."""
    PERIOD_S = 0.02
    def __init__(self):
        super().__init__(daemon=True)
        self.stop_ev = threading.Event()
        self.last_sp = None
        self.max_gap_s = 0.0
        self.sent = 0
    def run(self):
        due = clock()
        due_hb = due
        while not self.stop_ev.is_set():
            now = clock()
            with send_lock:
                m.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2552, 0, 0, -3, 0, 0, 0, 0, 0, 0, 0, 0)
                if now >= due_hb:
                    m.mav.heartbeat_send(18, 8, 0, 0, 0)
                    due_hb += 1.0
            if self.last_sp is not None:
                self.max_gap_s = max(self.max_gap_s, now - self.last_sp)
            self.last_sp = now
            self.sent += 1
            due += self.PERIOD_S
            if due < now:
                due = now + self.PERIOD_S  # late: resume the schedule, no burst to catch up
            self.stop_ev.wait(max(0.0, due - clock()))
    def stop(self):
        self.stop_ev.set()
        self.join()

counts = {}
state = {"z": 0.0, "mode": None, "armed": False, "acks": []}
def pump():
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            return
        t = msg.get_type()
        counts[t] = counts.get(t, 0) + 1
        if t == "LOCAL_POSITION_NED":
            state["z"] = msg.z
        elif t == "HEARTBEAT":
            state["mode"] = msg.custom_mode
            state["armed"] = bool(msg.base_mode & 128)
        elif t == "COMMAND_ACK":
            state["acks"].append([msg.command, msg.result])
def wait(secs, until=None):
    t_end = clock() + secs
    while clock() < t_end:
        pump()
        if until and until():
            return True
        time.sleep(0.005)
    return False
def command(cmd, p1, p2):
    state["acks"] = []
    with send_lock:
        m.mav.command_long_send(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0)
    wait(1.0, lambda: len(state["acks"]) > 0)
    return state["acks"][0][1] if state["acks"] else None
res["early_set_mode"] = command(176, 1, 6)
stream = Stream()
stream.start()
wait(1.5)
res["set_mode"] = command(176, 1, 6)
res["arm"] = command(400, 1, 0)
t0 = clock()
counts.clear()
ok = wait(12.0, lambda: state["z"] < -2.85)
res["takeoff_s"] = clock() - t0 if ok else None
res["rates"] = {k: v / (clock() - t0) for k, v in counts.items()}
wait(1.5)
res["mode_before_stop"] = state["mode"]
stream.stop()
res["max_sp_gap_s"] = stream.max_gap_s
res["setpoints_sent"] = stream.sent
t_stop = clock()
while clock() - t_stop < 4.0:
    pump()
    if state["mode"] == 0x03040000:
        break
    time.sleep(0.005)
res["failsafe_seen_s"] = clock() - t_stop
res["mode_after_stop"] = state["mode"]
res["armed_after_stop"] = state["armed"]
print(json.dumps(res), flush=True)
sys.stdin.read()  # keep the link (the pty's master) open until the test has stopped the simulator
"#;

/// The simulated PX4 in real time on `transport`, with COM_OF_LOSS_T = [`OF_LOSS_T_S`].
fn realtime_config(transport: Transport) -> RealtimeConfig {
    let mut cfg = RealtimeConfig {
        transport,
        ..RealtimeConfig::default()
    };
    cfg.sim.vehicle.commander.of_loss_t_s = OF_LOSS_T_S;
    cfg
}

/// The client, started; its stdout piped (the pty's path, then the JSON line). It keeps its
/// end of the link open until its stdin is closed ([`end_client`]).
struct Client {
    child: std::process::Child,
    stdin: Option<std::process::ChildStdin>,
    stdout: std::io::BufReader<std::process::ChildStdout>,
    _dir: tempfile::TempDir,
}

impl Drop for Client {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_client(py: &Path, kind: &str, addr: &str) -> Client {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("client.py");
    std::fs::write(&script, CLIENT).unwrap();
    let mut child = Command::new(py)
        .arg(&script)
        .arg(kind)
        .arg(addr)
        .env("MAVLINK20", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    Client {
        stdin: child.stdin.take(),
        child,
        stdout,
        _dir: dir,
    }
}

/// The slave path of the pty pair the client made (its first line, `PTY <path>`).
fn client_pty_path(client: &mut Client) -> PathBuf {
    use std::io::BufRead;
    let mut line = String::new();
    client.stdout.read_line(&mut line).unwrap();
    let path = line.trim_end().strip_prefix("PTY ");
    PathBuf::from(path.unwrap_or_else(|| panic!("client's first line {line:?}, want PTY <path>")))
}

/// The client's result (its JSON line); the client still holds its end of the link.
fn client_result(client: &mut Client) -> serde_json::Value {
    use std::io::BufRead;
    let mut text = String::new();
    loop {
        let mut line = String::new();
        if client.stdout.read_line(&mut line).unwrap() == 0 {
            let status = client.child.wait().unwrap();
            panic!("client ended ({status}) without a result: {text:?}");
        }
        if line.starts_with('{') {
            return serde_json::from_str(line.trim_end())
                .unwrap_or_else(|e| panic!("client output {line:?}: {e}"));
        }
        text.push_str(&line);
    }
}

/// Lets the client close its end of the link and exit (call after the simulator has stopped).
fn end_client(mut client: Client) {
    drop(client.stdin.take());
    let status = client.child.wait().unwrap();
    assert!(status.success(), "client exited with {status}");
}

fn check_flight(res: &serde_json::Value, status: &hil::px4sim::mavlink_peer::RealtimeStatus) {
    println!("{res}");
    assert_eq!(
        res["hb"],
        serde_json::json!([2, 12, 0x0304_0000, 1, 1]),
        "heartbeat as PX4"
    );
    assert_eq!(
        res["early_set_mode"], 1,
        "OFFBOARD before a stream: TEMPORARILY_REJECTED"
    );
    assert_eq!(res["set_mode"], 0);
    assert_eq!(res["arm"], 0);
    let tko = res["takeoff_s"].as_f64().expect("reached 2.85 m");
    assert!(tko < 10.0, "take-off {tko} s");
    let gap = res["max_sp_gap_s"].as_f64().expect("max_sp_gap_s");
    assert!(
        gap < OF_LOSS_T_S,
        "the client's setpoint stream had a {gap:.3} s gap, over COM_OF_LOSS_T ({OF_LOSS_T_S} s): \
         the client was starved, so OFFBOARD may rightly have been left"
    );
    assert_eq!(
        res["mode_before_stop"], 0x0006_0000,
        "still OFFBOARD while streaming (largest setpoint gap {gap:.3} s)"
    );
    let rates = &res["rates"];
    for (name, hz) in [
        ("LOCAL_POSITION_NED", 30.0),
        ("ATTITUDE_QUATERNION", 50.0),
        ("ODOMETRY", 30.0),
        ("HEARTBEAT", 1.0),
    ] {
        let got = rates[name].as_f64().unwrap_or(0.0);
        assert!(
            (got - hz).abs() < 0.25 * hz + 0.3,
            "{name}: {got:.1} Hz, want {hz}"
        );
    }
    assert_eq!(
        res["mode_after_stop"], 0x0304_0000,
        "left OFFBOARD into AUTO_LOITER"
    );
    assert_eq!(res["armed_after_stop"], true);
    // The heartbeat is 1 Hz, so the client sees the change up to 1 s late; the exact time is on
    // the simulated clock: the failsafe fires COM_OF_LOSS_T after the last setpoint, +0.1 s.
    assert!(res["failsafe_seen_s"].as_f64().unwrap() < OF_LOSS_T_S + 1.0 + 0.3);
    let dt = status.last_failsafe_s.unwrap() - status.last_setpoint_s.unwrap();
    assert!(
        dt > OF_LOSS_T_S && dt <= OF_LOSS_T_S + 0.1,
        "failsafe {dt:.3} s after the last setpoint"
    );
}

/// Robust to a loaded machine: 20 runs in a row of this binary as CI runs it
/// (`--test-threads=2`, next to the pty test), with two busy loops on both cores
/// (`for i in 1 2; do (while :; do :; done) & done`) and other builds running (load average
/// 3.6 to 11.9), 2-core Intel Xeon KVM VM, 2026-12-18: 20 of 20 passed, the client's largest
/// setpoint gap 0.105 s over all 40 flights of both tests (COM_OF_LOSS_T is 1 s). The client
/// of before (send, parse, sleep in one loop) passed 10 of 10 here too but failed once in CI.
/// Again in the 20 whole-binary runs recorded at the pty test (same machine and load, same
/// day): 20 of 20, largest setpoint gap 0.050 s.
#[test]
fn udp_handshake_takeoff_and_failsafe_with_pymavlink() {
    let Some(py) = oracle::python() else { return };
    // The client's port: take a free one, release it, hand it to both sides.
    let client_port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let remote: SocketAddr = format!("127.0.0.1:{client_port}").parse().unwrap();
    let handle = spawn_realtime(realtime_config(Transport::Udp {
        local: "127.0.0.1:0".parse().unwrap(),
        remote,
    }))
    .unwrap();
    let mut client = start_client(&py, "udp", &format!("127.0.0.1:{client_port}"));
    let res = client_result(&mut client);
    let status = handle.status();
    let stats = handle.stop().unwrap();
    end_client(client);
    assert!(stats.rx_setpoints > 100);
    check_flight(&res, &status);
}

/// The serial path: the client makes a pty pair (`os.openpty`, raw), keeps the master and names
/// the slave, which the simulated PX4 opens as its serial device, read/write, non-blocking.
///
/// Robust to a loaded machine, 2-core Intel Xeon KVM VM, 2026-12-18, two busy loops on both
/// cores (`for i in 1 2; do (while :; do :; done) & done`, load average 3.8 to 7.0): this test
/// alone (`-- pty_handshake`) 20 of 20 passed, then the whole binary as CI runs it
/// (`--test-threads=2`) 20 of 20; the client's largest setpoint gap 0.040 s alone, 0.050 s
/// over the 40 flights of the whole-binary runs (COM_OF_LOSS_T is 1 s). An earlier round of
/// the same: 20 of 20 and 10 of 10.
///
/// Before, the pair was socat's (`pty,raw,echo=0` on both ends, the client on the second
/// slave), and under the same load the test failed 10 of 20 (reproduced here: 7 of 16 runs
/// of the whole binary; alone it passed 10 of 10): OFFBOARD rejected after the prestream,
/// OFFBOARD left while streaming, no take-off, the failsafe seen late, with the client's own
/// setpoint gap under 0.13 s. Timing the simulator's loop showed why. It never paused between
/// ticks (no gap over 50 ms; a non-blocking read of the pty took up to 0.54 s), but the
/// setpoints reached it in bursts, up to 5.2 s (225 setpoints) apart, and for those same seconds every write of the simulator to its pty
/// failed with "would block" (746 in a row): socat, one process that relays both directions
/// with blocking writes, passed nothing either way, so a full or slow direction stalled the
/// other, which a serial line never does. A real PX4 fed the bytes that late would leave
/// OFFBOARD too; the fault was the relay, not the failsafe. So the client now holds the
/// master of a pty pair itself: one tty between the two ends, no relay. (A try at this before,
/// with the simulator of before, failed its one loaded run with no take-off; not seen here.)
///
/// Two defects of the simulator turned up on the way, both fixed in `mavlink_peer`: a frame
/// the full pty took only in part was cut (`write_all` gave up on "would block"; the client
/// counted BAD_DATA), and received bytes were stamped with the simulated time of the tick
/// before the read, older by however long the read took (one took 0.54 s), so a setpoint gap
/// could look longer than it was. Now frames go out whole or not at all, and the simulated
/// clock is brought up to the wall clock right after the read, before the bytes are handled
/// (as PX4 stamps reception on its own clock). These two alone did not make the socat version
/// pass (1 of 6 loaded whole-binary runs failed, OFFBOARD rejected).
#[test]
fn pty_handshake_takeoff_and_failsafe_with_pymavlink() {
    let Some(py) = oracle::python() else { return };
    let mut client = start_client(&py, "pty", "-");
    let path = client_pty_path(&mut client);
    let handle = spawn_realtime(realtime_config(Transport::Serial { path })).unwrap();
    let res = client_result(&mut client);
    let status = handle.status();
    let stats = handle.stop().unwrap();
    end_client(client);
    assert!(stats.rx_setpoints > 100);
    check_flight(&res, &status);
}

struct Socat(std::process::Child);
impl Drop for Socat {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A full serial device (nobody reads the other end of the pty pair): the messages that do not
/// fit are dropped whole and counted, and once the peer reads, everything that was sent arrives
/// and decodes without one error. (A frame the device takes only in part, which a real pty does
/// now and then, is covered by the unit test of `mavlink_peer`'s `StreamTx`.)
#[test]
fn a_full_serial_device_gets_whole_frames_only() {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    if !oracle::socat() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("px4"), dir.path().join("stack"));
    let _socat = Socat(
        Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let t0 = Instant::now();
    while !(a.exists() && b.exists()) {
        assert!(t0.elapsed() < Duration::from_secs(5), "no ptys from socat");
        std::thread::sleep(Duration::from_millis(20));
    }
    // The reading end is open, but read only once the simulated PX4's device is full.
    let mut peer = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(0o4000 | 0o400) // O_NONBLOCK | O_NOCTTY
        .open(&b)
        .unwrap();
    let mut link = SimPx4Link::serial(SimPx4Core::new(SimPx4Config::default()), &a).unwrap();
    let mut sent = 0;
    for _ in 0..2000 {
        link.step(0.1);
        sent += link.flush_outgoing().unwrap();
        if link.tx_wire_dropped() > 200 {
            break;
        }
    }
    assert!(link.tx_wire_dropped() > 200, "the device never filled up");
    // Drain: read everything, letting the link finish a frame it had started.
    let mut bytes = Vec::new();
    let mut buf = [0u8; 4096];
    let mut quiet_since = Instant::now();
    while quiet_since.elapsed() < Duration::from_millis(500) {
        sent += link.flush_outgoing().unwrap();
        match peer.read(&mut buf) {
            Ok(n) if n > 0 => {
                bytes.extend_from_slice(&buf[..n]);
                quiet_since = Instant::now();
            }
            _ => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let mut r = mavlink::MavlinkReader::new(&bytes[..]);
    let mut frames = 0;
    loop {
        match r.read_any_message::<MavMessage>() {
            Ok(_) => frames += 1,
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(e) => panic!("frame {frames} of {sent}: {e} (a cut frame)"),
        }
    }
    assert_eq!(frames, sent, "every frame sent arrived whole");
}

#[test]
fn malformed_bytes_are_counted_and_dropped() {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let core = SimPx4Core::new(SimPx4Config::default());
    let mut link = SimPx4Link::udp(
        core,
        "127.0.0.1:0".parse().unwrap(),
        peer.local_addr().unwrap(),
    )
    .unwrap();
    let sim_addr = link.local_addr().unwrap();
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 6.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    });
    let mut good = Vec::new();
    encode_frame(&mut good, 255, 190, 0, &cmd);
    // Garbage, a frame with a broken CRC, a truncated frame, random bytes with STX markers,
    // an unknown message id with a plausible header, and an empty datagram.
    let mut bad_crc = good.clone();
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xFF;
    let mut noise = vec![0u8; 4096];
    let mut x: u32 = 12345;
    for b in noise.iter_mut() {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        *b = if x.is_multiple_of(17) {
            0xFD
        } else {
            (x >> 16) as u8
        };
    }
    let unknown = [
        0xFDu8, 9, 0, 0, 7, 255, 190, 0xEE, 0xEE, 0xEE, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0, 0,
    ];
    for d in [
        &b"\x00\x01garbage"[..],
        &bad_crc,
        &good[..good.len() / 2],
        &noise,
        &unknown,
        &[],
    ] {
        peer.send_to(d, sim_addr).unwrap();
    }
    // Then a valid command must still be answered.
    peer.send_to(&good, sim_addr).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let mut handled = 0;
    for _ in 0..20 {
        handled += link.poll_incoming().unwrap();
        link.step(0.01);
        link.flush_outgoing().unwrap();
    }
    assert!(handled >= 1, "the valid command got through");
    let mut buf = [0u8; 2048];
    let mut got_ack = false;
    let t0 = Instant::now();
    while !got_ack && t0.elapsed() < Duration::from_secs(2) {
        let Ok(n) = peer.recv(&mut buf) else { break };
        let mut r = mavlink::MavlinkReader::new(&buf[..n]);
        while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
            if let MavMessage::COMMAND_ACK(a) = m {
                got_ack = a.command == MavCmd::MAV_CMD_DO_SET_MODE;
            }
        }
    }
    assert!(got_ack, "COMMAND_ACK after the garbage");
    assert_eq!(
        link.core().stats().rx_commands,
        1,
        "only the valid command was taken"
    );
}
