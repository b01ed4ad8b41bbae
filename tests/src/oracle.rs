//! The oracles and data files the tests depend on: found, or reported missing.
//!
//! One file for every crate's tests: a module of `imagineuav_tests`, and included with
//! `#[path = ".../tests/src/oracle.rs"] mod oracle;` by the integration tests of `firmware_io`
//! (through `tests/common`), `realtime`, `hil` and `planner`. Every workspace member sits one
//! folder below the root, so `CARGO_MANIFEST_DIR/..` is the workspace root wherever it is built.
//!
//! # Why
//! A test whose oracle (the venv python with pymavlink and pyulog, socat) or data file
//! (`../shared/data`) is absent cannot check anything. Locally it prints `SKIP: ...` and returns;
//! with `CI=true` (as CI sets it) it fails, naming what is missing, so that CI never passes a
//! test that did not run. `scripts/setup` installs every oracle.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Whether this run is CI's: `CI=true` in the environment.
pub fn in_ci() -> bool {
    std::env::var("CI").as_deref() == Ok("true")
}

/// Reports `what` missing: `None` after a `SKIP:` line, so the caller returns.
///
/// # Panics
/// With `CI=true`, naming `what`: a missing oracle or data file fails the test there.
pub fn missing<T>(what: &str) -> Option<T> {
    assert!(
        !in_ci(),
        "{what} not found (CI=true: a missing oracle or data file fails the test; run scripts/setup)"
    );
    println!("SKIP: {what} not found (run scripts/setup)");
    None
}

/// `path` if it exists, else [`missing`] with `path` and what it is.
pub fn require(path: PathBuf, what: &str) -> Option<PathBuf> {
    if path.exists() {
        Some(path)
    } else {
        missing(&format!("{} ({what})", path.display()))
    }
}

/// The venv python that runs the oracles (pymavlink, pyulog; ONNX Runtime's wheel lives there too).
pub fn python() -> Option<PathBuf> {
    require(
        root().join(".venv").join("bin").join("python"),
        "the venv python with pymavlink and pyulog",
    )
}

/// `../shared/data/REL` next to the workspace (the shared data set, not in the repository).
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    require(
        root().join("..").join("shared").join("data").join(rel),
        "the shared data set",
    )
}

/// Whether `socat` (the pty pairs of the serial-path tests) runs; [`missing`] when it does not.
pub fn socat() -> bool {
    let ok = std::process::Command::new("socat")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    ok || missing::<()>("socat (Debian package socat)").is_some()
}
