//! kill -9 test of the flight log: a child process (this test binary re-invoked with
//! `ULOG_KILLTEST_CHILD=<path>`) logs a `vehicle_state` every ~1 ms stamped with CLOCK_MONOTONIC
//! through the logger thread (flush interval 50 ms, as in `configs/px4_sitl.toml`); the parent
//! kills it with SIGKILL at a time it reads on the same clock, then pyulog reads the log. The last
//! record must be at most 100 ms older than the kill.
//!
//! On a loaded 2-core machine the child itself can be starved for longer than that (seen: 260 ms
//! without a single record produced), which says nothing about the log. So the child also prints
//! each record's timestamp on stdout just before queueing it, and the bound is checked against the
//! last record the child produced before it died: `last produced - last in log <= 100 ms`. When
//! the child was not starved that is the same as "within 100 ms of the kill".

#[path = "../../tests/src/oracle.rs"]
mod oracle;

use realtime::clock::{monotonic_now_ns, MonotonicClock};
use realtime::ulog::logger::{FlightLogger, LoggerConfig};
use realtime::ulog::writer::UlogHeader;
use realtime::ulog::{Record, VehicleStateRec};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const CHILD_ENV: &str = "ULOG_KILLTEST_CHILD";
const FLUSH_INTERVAL_NS: u64 = 50_000_000;

fn child(path: &Path) -> ! {
    let (_logger, sink) = FlightLogger::start(LoggerConfig {
        path: path.to_path_buf(),
        flush_interval_ns: FLUSH_INTERVAL_NS,
        queue_capacity: 1024,
        header: UlogHeader {
            start_timestamp_us: monotonic_now_ns() / 1000,
            ..UlogHeader::default()
        },
    })
    .expect("child: start logger");
    let clock = MonotonicClock::new();
    let mut deadline = monotonic_now_ns();
    let mut k = 0u64;
    let mut out = std::io::stdout();
    // Bounded, in case the parent dies: 30 s.
    while k < 30_000 {
        let t_us = monotonic_now_ns() / 1000;
        // Announce before queueing: a record announced but not queued only makes the test stricter.
        let _ = writeln!(out, "TS {t_us}");
        let _ = out.flush();
        sink.push(Record::VehicleState(VehicleStateRec {
            timestamp_us: t_us,
            p_enu_m: [k as f32, 0.0, 0.0],
            ..VehicleStateRec::default()
        }));
        k += 1;
        deadline += 1_000_000;
        clock.sleep_until_ns(deadline);
    }
    std::process::exit(3)
}

fn last_timestamp_us(py: &Path, log: &Path) -> (u64, u64) {
    let script = "import sys\nfrom pyulog import ULog\nu = ULog(sys.argv[1])\n\
        vs = [x for x in u.data_list if x.name == 'vehicle_state'][0]\n\
        print(int(vs.data['timestamp'][-1]), len(vs.data['timestamp']))\n";
    let out = Command::new(py)
        .arg("-c")
        .arg(script)
        .arg(log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyulog: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    let mut it = s.split_whitespace().map(|v| v.parse::<u64>().unwrap());
    (it.next().unwrap(), it.next().unwrap())
}

#[test]
fn kill9_loses_at_most_100ms_of_log() {
    if let Ok(p) = std::env::var(CHILD_ENV) {
        child(&PathBuf::from(p));
    }
    let Some(py) = oracle::python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    // Kill at three different phases relative to the flush cadence.
    for (run, wait_ms) in [(0, 400u64), (1, 437), (2, 473)].iter().copied() {
        let log = dir.path().join(format!("kill{run}.ulg"));
        let mut c = Command::new(&exe)
            .args([
                "--exact",
                "kill9_loses_at_most_100ms_of_log",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, &log)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = c.stdout.take().unwrap();
        let reader = std::thread::spawn(move || {
            BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
                .filter_map(|l| l.strip_prefix("TS ").and_then(|v| v.parse::<u64>().ok()))
                .max()
                .unwrap_or(0)
        });
        std::thread::sleep(Duration::from_millis(wait_ms));
        let t_kill_us = monotonic_now_ns() / 1000;
        // SAFETY: plain kill(2) of our own child's pid.
        let rc = unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGKILL) };
        assert_eq!(rc, 0);
        let status = c.wait().unwrap();
        assert!(!status.success(), "child must die by SIGKILL");
        let produced_us = reader.join().unwrap();
        let (last_us, n) = last_timestamp_us(&py, &log);
        let before_kill_ms = t_kill_us.saturating_sub(last_us) as f64 / 1000.0;
        let starved_ms = t_kill_us.saturating_sub(produced_us) as f64 / 1000.0;
        let lost_ms = produced_us.saturating_sub(last_us) as f64 / 1000.0;
        println!(
            "run {run}: killed after {wait_ms} ms; {n} records read; last logged {before_kill_ms:.1} ms \
             before the kill; last produced {starved_ms:.1} ms before the kill; lost {lost_ms:.1} ms"
        );
        assert!(last_us <= t_kill_us, "a record after the kill?");
        assert!(
            produced_us >= last_us,
            "logged a record the child never announced"
        );
        assert!(n >= 10, "only {n} records");
        assert!(lost_ms <= 100.0, "lost {lost_ms} ms of log (> 100 ms)");
    }
}
