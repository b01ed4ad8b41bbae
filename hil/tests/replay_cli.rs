//! `imagineuav replay` run as a process on real PX4 logs made bad in a temp dir: a log missing its
//! last byte (refused with its byte offset, replayed up to it with `--allow-truncated`), a bad log
//! between two good ones (the good rows are kept, exit 1), a log without the state topic (an
//! error naming it), in table and `--json` form.
//!
//! The logs are the repository's fixture copies (`fixtures/`, always present), so these tests
//! never skip.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hil::replay::{self, ReplayError, ReplayOptions};

/// A fixture without appended-data sections (its messages follow each other to the end), 621 kB,
/// vehicle_local_position at 8 Hz while flying an AUTO mission.
const ESC: &str = "px4-ulog-rs_esc_status_log.ulg";
/// Another flying fixture (SITL take-off, loiter, RTL).
const EVENTS: &str = "pyulog_sample_px4_events.ulg";

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(name)
}

fn imagineuav(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .arg("replay")
        .args(args)
        .output()
        .expect("the imagineuav binary runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The `--json` lines of a run, one object per log.
fn json_rows(out: &Output) -> Vec<serde_json::Value> {
    text(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// The messages of a log without appended data: (offset, type, payload range), independent of
/// the reader under test. Stops at the first message that does not fit in the file.
fn messages(bytes: &[u8]) -> Vec<(usize, u8, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let mut pos = 16;
    while pos + 3 <= bytes.len() {
        let size = usize::from(u16::from_le_bytes([bytes[pos], bytes[pos + 1]]));
        let end = pos + 3 + size;
        if end > bytes.len() {
            break;
        }
        out.push((pos, bytes[pos + 2], pos + 3..end));
        pos = end;
    }
    out
}

#[test]
fn a_log_missing_its_last_byte_is_refused_with_its_offset_and_replayed_with_allow_truncated() {
    let full = std::fs::read(fixture(ESC)).unwrap();
    let msgs = messages(&full);
    let (last_off, _, last_payload) = msgs.last().cloned().unwrap();
    assert_eq!(last_payload.end, full.len(), "{ESC} ends on a message");
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.ulg");
    std::fs::write(&cut, &full[..full.len() - 1]).unwrap();
    let at = format!("byte offset {last_off}");

    // Strict (the default): one FAILED row naming the offset of the cut message, exit 1.
    let out = imagineuav(&[&cut]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stdout.contains("FAILED"), "{stdout}");
    assert!(stdout.contains(&at), "{stdout}");
    assert!(stdout.contains("--allow-truncated"), "{stdout}");
    assert!(
        stdout.contains("1 log(s): 0 ok, 0 partial, 1 failed"),
        "{stdout}"
    );
    assert!(stderr.contains("1 of 1 log(s) failed"), "{stderr}");
    let out = imagineuav(&[&cut, Path::new("--json")]);
    assert_eq!(out.status.code(), Some(1));
    let rows = json_rows(&out);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["status"], "failed");
    assert_eq!(rows[0]["error_at_byte"], last_off as u64);
    assert!(
        rows[0]["error"].as_str().unwrap().contains(&at),
        "{}",
        rows[0]
    );
    assert!(rows[0].get("digest").is_none(), "{}", rows[0]);

    // --allow-truncated: replayed up to that offset, exit 0; the same states as the whole log
    // less at most the one cut message.
    let whole = replay::run(&fixture(ESC), ReplayOptions::default()).unwrap();
    let out = imagineuav(&[&cut, Path::new("--allow-truncated"), Path::new("--json")]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let rows = json_rows(&out);
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["status"], "partial", "{r}");
    assert_eq!(r["stopped_at_byte"], last_off as u64, "{r}");
    assert!(
        r["stop_reason"].as_str().unwrap().contains("truncated"),
        "{r}"
    );
    let states = r["states"].as_u64().unwrap();
    assert!(
        states + 1 >= whole.states as u64 && states <= whole.states as u64,
        "{states} of {} states",
        whole.states
    );
    assert!(r["setpoints"].as_u64().unwrap() > 0, "{r}");
    assert!(r.get("error").is_none(), "{r}");
    let out = imagineuav(&[&cut, Path::new("--allow-truncated")]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains(" partial "), "{stdout}");
    assert!(
        stdout.contains(&format!(
            "cut.ulg: partial, replayed up to where the read stopped: ULog truncated at {at}"
        )),
        "{stdout}"
    );
    assert!(
        stdout.contains("1 log(s): 0 ok, 1 partial, 0 failed"),
        "{stdout}"
    );
}

#[test]
fn a_bad_log_between_two_good_ones_keeps_their_rows_and_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.ulg");
    let full = std::fs::read(fixture(EVENTS)).unwrap();
    std::fs::write(&bad, &full[..full.len() / 2]).unwrap();
    let (a, b) = (fixture(ESC), fixture(EVENTS));
    let digest = |p: &Path| replay::run(p, ReplayOptions::default()).unwrap().digest;

    let out = imagineuav(&[&a, &bad, &b, Path::new("--json")]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("1 of 3 log(s) failed"));
    let rows = json_rows(&out);
    let status: Vec<&str> = rows.iter().map(|r| r["status"].as_str().unwrap()).collect();
    assert_eq!(status, ["ok", "failed", "ok"]);
    assert_eq!(rows[0]["log"], ESC);
    assert_eq!(rows[0]["digest"], digest(&a).as_str());
    assert_eq!(rows[2]["log"], EVENTS);
    assert_eq!(rows[2]["digest"], digest(&b).as_str());
    assert!(rows[1]["path"].as_str().unwrap().ends_with("bad.ulg"));
    assert!(
        rows[1]["error_at_byte"].as_u64().unwrap() > 0,
        "{}",
        rows[1]
    );

    let out = imagineuav(&[&a, &bad, &b]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    let row = |name: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row for {name}: {stdout}"))
            .to_string()
    };
    assert!(row(ESC).contains(" ok "), "{stdout}");
    assert!(row(EVENTS).contains(" ok "), "{stdout}");
    assert!(row("bad.ulg").contains("FAILED"), "{stdout}");
    assert!(stdout.contains(&digest(&a)) && stdout.contains(&digest(&b)));
    assert!(
        stdout.contains("3 log(s): 2 ok, 0 partial, 1 failed"),
        "{stdout}"
    );

    // Every log good: exit 0.
    let out = imagineuav(&[&a, &b]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
}

/// `bytes` with the topic `vehicle_local_position` renamed (same length) in its format and
/// add-logged messages, so the log is valid but has no such topic.
fn without_local_position(bytes: &[u8]) -> Vec<u8> {
    let name = b"vehicle_local_position";
    let mut out = bytes.to_vec();
    let mut renamed = 0;
    for (_, ty, range) in messages(bytes) {
        let p = &bytes[range.clone()];
        let at = match ty {
            b'F' if p.starts_with(name) && p.get(name.len()) == Some(&b':') => range.start,
            b'A' if p.get(3..) == Some(&name[..]) => range.start + 3,
            _ => continue,
        };
        out[at + name.len() - 1] = b'Z';
        renamed += 1;
    }
    assert!(renamed >= 2, "format and subscription renamed");
    out
}

#[test]
fn a_log_without_the_state_topic_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let nolpos = dir.path().join("no_lpos.ulg");
    let full = std::fs::read(fixture(ESC)).unwrap();
    std::fs::write(&nolpos, without_local_position(&full)).unwrap();

    // The library: the log reads, the replay refuses it naming the topic.
    let e = replay::run(&nolpos, ReplayOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            ReplayError::NoStateStream {
                subscribed: false,
                stopped_at_byte: None,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("`vehicle_local_position`"), "{e}");

    let out = imagineuav(&[&nolpos]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("FAILED"), "{stdout}");
    assert!(
        stdout.contains("no usable state stream: the log has no `vehicle_local_position` topic"),
        "{stdout}"
    );
    let out = imagineuav(&[&nolpos, Path::new("--json")]);
    assert_eq!(out.status.code(), Some(1));
    let rows = json_rows(&out);
    assert_eq!(rows[0]["status"], "failed");
    assert!(rows[0]["error"]
        .as_str()
        .unwrap()
        .contains("vehicle_local_position"));
    assert!(
        rows[0].get("states").is_none(),
        "no zero-row report: {}",
        rows[0]
    );

    // A log cut right after it subscribes the topic, before its first sample: with
    // --allow-truncated the readable part has no state either, and the error says where it ends.
    let msgs = messages(&full);
    let sub = msgs
        .iter()
        .position(|(_, ty, r)| {
            *ty == b'A' && full.get(r.start + 3..r.end) == Some(&b"vehicle_local_position"[..])
        })
        .unwrap();
    let (next_off, _, _) = msgs[sub + 1].clone();
    let early = dir.path().join("early.ulg");
    std::fs::write(&early, &full[..next_off + 2]).unwrap();
    let out = imagineuav(&[&early, Path::new("--allow-truncated"), Path::new("--json")]);
    assert_eq!(out.status.code(), Some(1));
    let rows = json_rows(&out);
    let err = rows[0]["error"].as_str().unwrap();
    assert_eq!(rows[0]["status"], "failed");
    assert_eq!(rows[0]["error_at_byte"], next_off as u64);
    assert!(
        err.contains(
            "the log subscribes `vehicle_local_position`, which the replay's states come from, \
             but has no sample of it"
        ) && err.contains(&format!("before byte offset {next_off}")),
        "{err}"
    );
}

#[test]
fn the_help_documents_the_exit_status_and_allow_truncated() {
    let out = Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .args(["replay", "--help"])
        .output()
        .unwrap();
    let help = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0));
    assert!(help.contains("--allow-truncated"), "{help}");
    assert!(
        help.contains("Exit status: 0 when every log replayed")
            && help.contains("1 when one or more logs failed")
            && help.contains("2 for a command-line error"),
        "{help}"
    );
    // A command-line error is exit 2.
    let out = Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .args(["replay", "--no-such-flag", "x.ulg"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
