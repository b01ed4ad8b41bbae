//! Shared helpers for the cross-crate integration tests in `tests/tests/`.

use std::path::PathBuf;

/// The workspace root (the folder holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `../shared/data` next to the workspace, if present (the shared data are not in the repository).
pub fn shared_data() -> Option<PathBuf> {
    let p = workspace_root().join("..").join("shared").join("data");
    p.is_dir().then_some(p)
}
