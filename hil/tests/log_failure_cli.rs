//! A flight log that cannot be written (disk full, file too large) is reported when it happens,
//! not after landing: the real `imagineuav sim` as a process, with its file size limited to
//! 128 KiB (`ulimit -f`, SIGXFSZ ignored so writes fail with EFBIG as on a full disk).

use std::process::Command;

#[test]
fn a_log_write_failure_is_a_warning_at_once_and_an_error_at_the_end() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = tempfile::tempdir().unwrap();
    let script = format!(
        "trap '' XFSZ; ulimit -f 128; exec '{}' sim --scenario '{}' --config '{}' --out '{}'",
        env!("CARGO_BIN_EXE_imagineuav"),
        root.join("scenarios/pass_unseen_sign.toml").display(),
        root.join("configs/sim.toml").display(),
        out.path().display()
    );
    let o = Command::new("bash")
        .arg("-c")
        .arg(&script)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    // The warning names the file and the cause, and comes from the logger thread while the
    // flight goes on; the run then fails naming the log.
    let warn = err
        .lines()
        .position(|l| l.contains("WARN") && l.contains("flight.ulg") && l.contains("write failed"))
        .unwrap_or_else(|| panic!("no warning when the write failed: {err}"));
    assert!(err.contains("File too large"), "{err}");
    let fail = err
        .lines()
        .position(|l| l.starts_with("imagineuav: error:"))
        .unwrap_or_else(|| panic!("no error line: {err}"));
    assert!(warn < fail, "{err}");
    assert_ne!(o.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
