//! Shared helpers of the integration tests: paths, the oracles (python, socat) and shared data
//! (`tests/src/oracle.rs`), a monotonic clock.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Instant;

#[path = "../../../tests/src/oracle.rs"]
mod oracle;
/// `../shared/data/REL` and the venv python, or `None` after a `SKIP:` line (with `CI=true`: a
/// failure naming what is missing); see `tests/src/oracle.rs`.
#[allow(unused_imports)]
pub use oracle::{python, shared_data};

/// Workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Peer script path.
pub fn peer_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("peer")
        .join(name)
}

/// A monotonic clock for tests, in ns since creation.
pub struct Clock(Instant);

impl Clock {
    pub fn new() -> Self {
        Self(Instant::now())
    }
    pub fn now_ns(&self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

/// Whether `socat` runs (a `SKIP:` line without it; with `CI=true` a failure naming it).
pub fn have_socat() -> bool {
    oracle::socat()
}

/// A socat pty pair `DIR/a` <-> `DIR/b`; killed on drop.
pub struct PtyPair {
    pub child: std::process::Child,
    pub a: PathBuf,
    pub b: PathBuf,
}

impl PtyPair {
    pub fn start(dir: &Path) -> PtyPair {
        let a = dir.join("a");
        let b = dir.join("b");
        let child = std::process::Command::new("socat")
            .arg("-d")
            .arg("-d")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("spawn socat");
        let t = Instant::now();
        while !(a.exists() && b.exists()) {
            assert!(t.elapsed().as_secs() < 10, "socat did not create the ptys");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        PtyPair { child, a, b }
    }

    /// Stops socat (SIGTERM, so it removes its links) and waits for it.
    pub fn stop(&mut self) {
        // SAFETY: kill(2) on the pid of a child we spawned and have not reaped yet.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.a);
        let _ = std::fs::remove_file(&self.b);
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
