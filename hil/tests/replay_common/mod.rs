//! Where the tests find the real PX4 logs: the copies in `fixtures/` (BSD/MIT files), else the
//! originals in `../shared/data/ulog` (read in place), skipping with a message when absent (a
//! failure with `CI=true`: `oracle`, the shared `tests/src/oracle.rs`).

#![allow(dead_code)]

use std::path::{Path, PathBuf};

#[path = "../../../tests/src/oracle.rs"]
pub mod oracle;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every real log: fixture copies first, then the shared files that have no copy, sorted by name.
pub fn all_logs() -> Vec<PathBuf> {
    let mut by_name = std::collections::BTreeMap::new();
    for dir in [root().join("../shared/data/ulog"), root().join("fixtures")] {
        match std::fs::read_dir(&dir) {
            Ok(rd) => {
                for p in rd.filter_map(|e| e.ok().map(|e| e.path())) {
                    if p.extension().is_some_and(|e| e == "ulg") {
                        if let Some(n) = p.file_name() {
                            by_name.insert(n.to_os_string(), p);
                        }
                    }
                }
            }
            Err(_) => {
                oracle::missing::<()>(&format!("{} (its logs)", dir.display()));
            }
        }
    }
    by_name.into_values().collect()
}

/// The fixture copies only (always in the repository).
pub fn fixture_logs() -> Vec<PathBuf> {
    all_logs()
        .into_iter()
        .filter(|p| p.starts_with(root().join("fixtures")))
        .collect()
}

/// One named log, wherever it is; `None` (with a message) when absent.
pub fn log(name: &str) -> Option<PathBuf> {
    let found = all_logs()
        .into_iter()
        .find(|p| p.file_name().is_some_and(|n| n == name));
    found.or_else(|| {
        oracle::missing(&format!(
            "{name} (neither fixtures/ nor ../shared/data/ulog)"
        ))
    })
}
