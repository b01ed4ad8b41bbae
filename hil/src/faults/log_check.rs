//! The flight-log check of a fault case, with pyulog as the independent reader.
//!
//! ## Overview
//! [`read_with_pyulog`] runs a short Python script (pyulog) over a case's ULog and returns its
//! `failsafe_event` records and the newest timestamp of any record; [`check_into`] compares them
//! with the failsafe transitions the suite saw in the stack's status: every transition must be in
//! the log (same target mode, within one tick), and the log must reach the end of the flight.

use super::{Change, FaultResult};
use std::path::Path;
use std::process::Command;

/// The newest record may end this much before the last step of the flight, s.
pub const LOG_END_SLACK_S: f64 = 0.5;

/// A `failsafe_event` record as pyulog read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoggedEvent {
    /// Timestamp, µs (the stack's clock).
    pub timestamp_us: u64,
    /// Previous mode (`FailsafeMode as u8`).
    pub from: u8,
    /// New mode.
    pub to: u8,
}

/// What pyulog found in a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSummary {
    /// Every `failsafe_event` record.
    pub events: Vec<LoggedEvent>,
    /// The newest timestamp of any data record, µs.
    pub last_timestamp_us: u64,
    /// The topics present.
    pub topics: Vec<String>,
}

const SCRIPT: &str = r#"
import sys
from pyulog import ULog
u = ULog(sys.argv[1])
last = 0
topics = []
for d in u.data_list:
    topics.append(d.name)
    ts = d.data['timestamp']
    if len(ts):
        last = max(last, int(ts[-1]))
    if d.name == 'failsafe_event':
        for i in range(len(ts)):
            print('E', int(ts[i]), int(d.data['from'][i]), int(d.data['to'][i]))
print('L', last)
print('T', ' '.join(sorted(set(topics))))
"#;

/// Reads `log` with pyulog through `python`.
///
/// # Errors
/// The interpreter could not run, pyulog failed to parse the file, or its output was not
/// understood (the message names which).
pub fn read_with_pyulog(python: &Path, log: &Path) -> Result<LogSummary, String> {
    let out = Command::new(python)
        .arg("-c")
        .arg(SCRIPT)
        .arg(log)
        .output()
        .map_err(|e| format!("{}: {e}", python.display()))?;
    if !out.status.success() {
        return Err(format!(
            "pyulog could not read {}: {}",
            log.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut s = LogSummary {
        events: Vec::new(),
        last_timestamp_us: 0,
        topics: Vec::new(),
    };
    let bad = |line: &str| format!("unexpected pyulog output line {line:?}");
    for line in text.lines() {
        let mut w = line.split_whitespace();
        match w.next() {
            Some("E") => {
                let v: Vec<u64> = w.filter_map(|x| x.parse().ok()).collect();
                if v.len() != 3 {
                    return Err(bad(line));
                }
                s.events.push(LoggedEvent {
                    timestamp_us: v[0],
                    from: u8::try_from(v[1]).map_err(|_| bad(line))?,
                    to: u8::try_from(v[2]).map_err(|_| bad(line))?,
                });
            }
            Some("L") => {
                s.last_timestamp_us = w
                    .next()
                    .and_then(|x| x.parse().ok())
                    .ok_or_else(|| bad(line))?;
            }
            Some("T") => s.topics = w.map(str::to_string).collect(),
            _ => return Err(bad(line)),
        }
    }
    Ok(s)
}

/// Checks `r.flight_log` with pyulog and appends any failure to `r.failures` (a note with the
/// counts otherwise).
pub fn check_into(python: &Path, r: &mut FaultResult) {
    let Some(log) = r.flight_log.clone() else {
        return;
    };
    let summary = match read_with_pyulog(python, &log) {
        Ok(s) => s,
        Err(e) => {
            r.failures.push(format!("flight log: {e}"));
            return;
        }
    };
    let mut missing = Vec::new();
    let mut want = 0;
    for tr in &r.transitions {
        if let Change::Failsafe(_, to) = tr.change {
            want += 1;
            let at_us = tr.at_ns / 1000;
            let found = summary
                .events
                .iter()
                .any(|e| e.to == to as u8 && e.timestamp_us.abs_diff(at_us) <= 10_000);
            if !found {
                missing.push(format!("{} at {:.2} s", to.name(), tr.t_s));
            }
        }
    }
    if !missing.is_empty() {
        r.failures.push(format!(
            "flight log lacks failsafe_event for {}",
            missing.join(", ")
        ));
    }
    let end_us = r.end_ns / 1000;
    let gap_s = end_us.saturating_sub(summary.last_timestamp_us) as f64 * 1e-6;
    if gap_s > LOG_END_SLACK_S {
        r.failures.push(format!(
            "flight log ends {gap_s:.2} s before the flight (limit {LOG_END_SLACK_S} s)"
        ));
    }
    r.notes.push(format!(
        "log: {} failsafe_event record(s) for {} transition(s), last record {:.2} s before the end",
        summary.events.len(),
        want,
        gap_s
    ));
}
