//! Finding and starting ONNX Runtime.
//!
//! ## Why this module
//! `ort` is built with `load-dynamic`: nothing is downloaded at build time, and the shared library
//! comes from the PyPI wheel `onnxruntime==1.31.1` that `scripts/setup` installs into the project's
//! `.venv`. The wheel ships `libonnxruntime.so.1.31.1` and no plain `libonnxruntime.so`, so the full
//! path is handed to `ort`. The user sets nothing: the search order is
//!
//! 1. the config key `inference.ort_dylib_path`,
//! 2. the environment variable `ORT_DYLIB_PATH`,
//! 3. the project venv: `.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*`,
//!    searched in `IMAGINEUAV_HOME`, then from the current folder and from the executable's folder,
//!    each and their parents (the executable's also as install prefixes:
//!    `<prefix>/share/imagineuav/.venv`). Never the source tree it was built in: an installed
//!    binary has none.
//!
//! When none is found, the error lists every place looked at.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The ONNX Runtime library could not be found or started.
#[derive(Debug, Clone)]
pub enum RuntimeError {
    /// No candidate exists; `looked_in` lists every place searched, in order.
    NotFound {
        /// Places searched.
        looked_in: Vec<String>,
    },
    /// The named path was given explicitly (config or environment) but does not exist.
    Missing {
        /// Where the path came from.
        from: &'static str,
        /// The path.
        path: PathBuf,
    },
    /// The library was found but ONNX Runtime failed to start.
    Init {
        /// The library.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
}

impl fmt::Display for RuntimeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RuntimeError::NotFound { looked_in } => write!(
                f,
                "ONNX Runtime library not found; looked in: {}. Run scripts/setup (installs onnxruntime==1.31.1 into .venv), or set inference.ort_dylib_path, ORT_DYLIB_PATH or IMAGINEUAV_HOME (a home holding .venv)",
                looked_in.join("; ")
            ),
            RuntimeError::Missing { from, path } => {
                write!(f, "ONNX Runtime library {} (from {from}) does not exist", path.display())
            }
            RuntimeError::Init { path, message } => {
                write!(f, "ONNX Runtime library {} failed to start: {message}", path.display())
            }
        }
    }
}

impl std::error::Error for RuntimeError {}

fn venv_candidates(root: &Path) -> Vec<PathBuf> {
    let lib = root.join(".venv").join("lib");
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(&lib) else {
        return found;
    };
    let mut pys: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("python3"))
        })
        .collect();
    pys.sort();
    for py in pys {
        let capi = py.join("site-packages").join("onnxruntime").join("capi");
        let Ok(files) = std::fs::read_dir(&capi) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = files
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("libonnxruntime.so"))
            })
            .collect();
        // prefer the longest (fully versioned) name
        libs.sort_by_key(|p| std::cmp::Reverse(p.as_os_str().len()));
        found.extend(libs);
    }
    found
}

/// `IMAGINEUAV_HOME`, then the current folder and its parents, then the executable's folder and
/// its parents, each parent also as an install prefix (`<prefix>/share/imagineuav`).
fn search_roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Some(home) = std::env::var_os("IMAGINEUAV_HOME").filter(|v| !v.is_empty()) {
        roots.push(PathBuf::from(home));
    }
    let cwd = std::env::current_dir().ok();
    let exe_dir = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf));
    for (start, prefixes) in [(cwd, false), (exe_dir, true)] {
        for a in start.iter().flat_map(|s| s.ancestors()) {
            let share = a.join("share").join("imagineuav");
            for r in [Some(a.to_path_buf()), prefixes.then_some(share)]
                .into_iter()
                .flatten()
            {
                if !roots.contains(&r) {
                    roots.push(r);
                }
            }
        }
    }
    roots
}

/// Finds the ONNX Runtime shared library (see the module doc for the order).
///
/// # Errors
/// [`RuntimeError::Missing`] when an explicit path does not exist; [`RuntimeError::NotFound`] with
/// every place searched when nothing is found.
pub fn locate_onnxruntime(config_path: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = config_path {
        return if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(RuntimeError::Missing {
                from: "config key inference.ort_dylib_path",
                path: p.to_path_buf(),
            })
        };
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(RuntimeError::Missing {
                from: "environment variable ORT_DYLIB_PATH",
                path: p,
            })
        };
    }
    let mut looked_in = vec![
        "config key inference.ort_dylib_path (unset)".to_string(),
        "environment variable ORT_DYLIB_PATH (unset)".to_string(),
    ];
    for root in search_roots() {
        if let Some(first) = venv_candidates(&root).into_iter().next() {
            return Ok(first);
        }
        looked_in.push(format!(
            "{}/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*",
            root.display()
        ));
    }
    Err(RuntimeError::NotFound { looked_in })
}

/// A started ONNX Runtime: the process-wide environment sessions are built from.
#[derive(Clone)]
pub struct Runtime {
    /// The ONNX Runtime environment (one per process).
    pub env: ort::environment::Environment,
    /// The shared library it was loaded from.
    pub library: PathBuf,
}

impl fmt::Debug for Runtime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Runtime")
            .field("library", &self.library)
            .finish()
    }
}

static INIT: OnceLock<Result<Runtime, RuntimeError>> = OnceLock::new();

/// Loads ONNX Runtime once per process and builds its environment.
/// Later calls return the first call's outcome (the library cannot be swapped in a running process).
///
/// # Errors
/// Whatever [`locate_onnxruntime`] returns, or [`RuntimeError::Init`].
pub fn init_runtime(config_path: Option<&Path>) -> Result<Runtime, RuntimeError> {
    INIT.get_or_init(|| {
        let library = locate_onnxruntime(config_path)?;
        let init_err = |message: String| RuntimeError::Init {
            path: library.clone(),
            message,
        };
        let env = ort::init_from(&library)
            .map_err(|e| init_err(e.to_string()))?
            .with_name("imagineuav")
            .build()
            .map_err(|e| init_err(e.to_string()))?;
        Ok(Runtime { env, library })
    })
    .clone()
}
