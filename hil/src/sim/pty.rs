//! The pty transport of the simulated flight: a `socat` pseudo-terminal pair.

use super::SimError;
use std::path::PathBuf;

/// The wire between the stack and the simulated PX4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimTransport {
    /// Loopback UDP, PX4 SITL style (default).
    #[default]
    Udp,
    /// A pseudo-terminal pair made by `socat` (the serial path of the vehicle).
    Pty,
}

/// A `socat` pty pair, killed when dropped.
pub(super) struct PtyPair {
    pub(super) child: std::process::Child,
    pub(super) dir: PathBuf,
}

impl PtyPair {
    pub(super) fn open() -> Result<PtyPair, SimError> {
        let dir = std::env::temp_dir().join(format!(
            "imagineuav-pty-{}-{}",
            std::process::id(),
            PTY_COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir)
            .map_err(|e| SimError::Px4(format!("{}: {e}", dir.display())))?;
        let child = std::process::Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", dir.join("px4").display()))
            .arg(format!(
                "pty,raw,echo=0,link={}",
                dir.join("stack").display()
            ))
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .map_err(|e| {
                SimError::Px4(format!(
                    "cannot start socat for the pty pair (scripts/setup installs it): {e}"
                ))
            })?;
        let pair = PtyPair { child, dir };
        for _ in 0..500 {
            if pair.dir.join("px4").exists() && pair.dir.join("stack").exists() {
                return Ok(pair);
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        Err(SimError::Px4(
            "socat did not create the pty pair within 5 s".into(),
        ))
    }
}

impl PtyPair {
    /// Kills socat: both ends of the pair vanish (fault injection: a pulled cable).
    pub(super) fn close(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// A fresh socat pair at the same two paths (the cable plugged back in).
    pub(super) fn reopen(&mut self) -> Result<(), SimError> {
        self.close();
        for end in ["px4", "stack"] {
            let _ = std::fs::remove_file(self.dir.join(end));
        }
        self.child = std::process::Command::new("socat")
            .arg(format!(
                "pty,raw,echo=0,link={}",
                self.dir.join("px4").display()
            ))
            .arg(format!(
                "pty,raw,echo=0,link={}",
                self.dir.join("stack").display()
            ))
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .map_err(|e| SimError::Px4(format!("cannot restart socat for the pty pair: {e}")))?;
        for _ in 0..500 {
            if self.dir.join("px4").exists() && self.dir.join("stack").exists() {
                return Ok(());
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        Err(SimError::Px4(
            "socat did not recreate the pty pair within 5 s".into(),
        ))
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

static PTY_COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
