//! Where the stack's files are at run time: the home (configs, scenarios, fixtures, models), the
//! shared data folder and the Python interpreter.
//!
//! ## Why this module
//! A binary installed on a vehicle computer cannot use the paths of the machine that built it
//! (`CARGO_MANIFEST_DIR`): they name a source tree that is not there. Product code asks this
//! module instead; tests and benches may keep `CARGO_MANIFEST_DIR`.
//!
//! ## Resolution order
//! An explicit command-line flag or config key, where one exists, comes first: the caller checks
//! it. Then:
//!
//! - **home** ([`home`]): [`HOME_VAR`] (`IMAGINEUAV_HOME`), a folder holding `configs/`; the current
//!   folder and its parents, for a checkout (a folder holding `configs/` and a `Cargo.toml` with
//!   `[workspace]`); the executable's ancestors, for a checkout (`target/release/imagineuav`) or an
//!   install (`<prefix>/bin/imagineuav` with `<prefix>/share/imagineuav/configs/`); last
//!   `/usr/local/share/imagineuav` and `/usr/share/imagineuav`.
//! - **data** ([`data_dir`]): [`DATA_VAR`] (`IMAGINEUAV_DATA`); `<home>/data`; `<home>/../shared/data`
//!   (the team's layout, the checkout beside `shared/`).
//! - **python** ([`python`]): [`PYTHON_VAR`] (`IMAGINEUAV_PYTHON`); `<home>/.venv/bin/python`.
//!
//! A variable that is set but names nothing usable is an error, not skipped. When nothing is
//! found the error ([`NotFound`]) names what was looked for, every place tried, in order, and the
//! variable that sets it.

use std::ffi::OsString;
use std::fmt;
use std::path::{Path, PathBuf};

/// The install or data root: the folder holding `configs/`, `scenarios/`, `fixtures/`, `models/`.
pub const HOME_VAR: &str = "IMAGINEUAV_HOME";
/// The shared data folder (UAV-Flow reference paths, captures, PX4 logs).
pub const DATA_VAR: &str = "IMAGINEUAV_DATA";
/// The Python interpreter (with pyulog) that checks flight logs.
pub const PYTHON_VAR: &str = "IMAGINEUAV_PYTHON";

/// A path could not be resolved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NotFound {
    /// What was looked for, e.g. "the ImagineUAV home (a folder holding configs/)".
    pub what: String,
    /// Every place tried, in order, each with why it did not do.
    pub tried: Vec<String>,
    /// The environment variable that sets it.
    pub env_var: &'static str,
}

impl fmt::Display for NotFound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} not found; tried: {}",
            self.what,
            self.tried.join("; ")
        )?;
        write!(f, "; set {} to choose it", self.env_var)
    }
}

impl std::error::Error for NotFound {}

/// The inputs of resolution: the environment variables, the current folder, the executable and
/// the system folders. [`Places::of_process`] reads them from this process; tests build their own.
#[derive(Debug, Clone, Default)]
pub struct Places {
    /// The value of [`HOME_VAR`] (`None`: unset or empty).
    pub home_var: Option<PathBuf>,
    /// The value of [`DATA_VAR`].
    pub data_var: Option<PathBuf>,
    /// The value of [`PYTHON_VAR`].
    pub python_var: Option<PathBuf>,
    /// The current folder.
    pub cwd: Option<PathBuf>,
    /// The running executable.
    pub exe: Option<PathBuf>,
    /// Install folders tried last (`/usr/local/share/imagineuav`, `/usr/share/imagineuav`).
    pub system: Vec<PathBuf>,
}

fn var(name: &str) -> Option<PathBuf> {
    std::env::var_os(name)
        .filter(|v: &OsString| !v.is_empty())
        .map(PathBuf::from)
}

/// A checkout of the workspace: `configs/` beside a `Cargo.toml` that declares `[workspace]`.
fn is_checkout(dir: &Path) -> bool {
    dir.join("configs").is_dir()
        && std::fs::read_to_string(dir.join("Cargo.toml"))
            .is_ok_and(|t| t.lines().any(|l| l.trim() == "[workspace]"))
}

fn is_install(dir: &Path) -> bool {
    dir.join("configs").is_dir()
}

/// One entry of `tried` for "below the home" when the home itself was not found: its places, and
/// no second "set ..." (the outer error names [`HOME_VAR`] or its own variable).
fn home_not_found(e: &NotFound) -> String {
    format!(
        "below the home, itself not found in: {}",
        e.tried.join(", ")
    )
}

impl Places {
    /// The places of this process: its environment, current folder and executable.
    pub fn of_process() -> Places {
        Places {
            home_var: var(HOME_VAR),
            data_var: var(DATA_VAR),
            python_var: var(PYTHON_VAR),
            cwd: std::env::current_dir().ok(),
            exe: std::env::current_exe().ok(),
            system: vec![
                PathBuf::from("/usr/local/share/imagineuav"),
                PathBuf::from("/usr/share/imagineuav"),
            ],
        }
    }

    /// The home folder (see the module doc for the order).
    ///
    /// # Errors
    /// [`NotFound`] naming every place tried and [`HOME_VAR`].
    pub fn home(&self) -> Result<PathBuf, NotFound> {
        let what = "the ImagineUAV home (a folder holding configs/)";
        let not_found = |tried| NotFound {
            what: what.to_string(),
            tried,
            env_var: HOME_VAR,
        };
        if let Some(h) = &self.home_var {
            return if is_install(h) {
                Ok(h.clone())
            } else {
                Err(not_found(vec![format!(
                    "{HOME_VAR}={} (holds no configs/)",
                    h.display()
                )]))
            };
        }
        let mut tried = vec![format!("{HOME_VAR} (unset)")];
        match &self.cwd {
            Some(cwd) => {
                if let Some(a) = cwd.ancestors().find(|a| is_checkout(a)) {
                    return Ok(a.to_path_buf());
                }
                tried.push(format!(
                    "{} and its parents (no configs/ beside a [workspace] Cargo.toml)",
                    cwd.display()
                ));
            }
            None => tried.push("the current folder (unreadable)".to_string()),
        }
        match self.exe.as_deref().and_then(Path::parent) {
            Some(dir) => {
                for a in dir.ancestors() {
                    if is_checkout(a) {
                        return Ok(a.to_path_buf());
                    }
                    let share = a.join("share").join("imagineuav");
                    if is_install(&share) {
                        return Ok(share);
                    }
                }
                tried.push(format!(
                    "the executable's folder {} and its parents (a checkout, or \
                     share/imagineuav/configs/ below one)",
                    dir.display()
                ));
            }
            None => tried.push("the executable's folder (unknown)".to_string()),
        }
        for s in &self.system {
            if is_install(s) {
                return Ok(s.clone());
            }
            tried.push(format!("{} (holds no configs/)", s.display()));
        }
        Err(not_found(tried))
    }

    /// The shared data folder (see the module doc for the order).
    ///
    /// # Errors
    /// [`NotFound`] naming every place tried and [`DATA_VAR`].
    pub fn data_dir(&self) -> Result<PathBuf, NotFound> {
        self.var_or_below_home(
            "the ImagineUAV data folder",
            (DATA_VAR, self.data_var.as_ref()),
            (Path::is_dir, "not a folder"),
            &["data", "../shared/data"],
        )
    }

    /// The Python interpreter (see the module doc for the order).
    ///
    /// # Errors
    /// [`NotFound`] naming every place tried and [`PYTHON_VAR`].
    pub fn python(&self) -> Result<PathBuf, NotFound> {
        self.var_or_below_home(
            "a Python interpreter",
            (PYTHON_VAR, self.python_var.as_ref()),
            (Path::is_file, "not a file"),
            &[".venv/bin/python"],
        )
    }

    /// The variable's value when set (an error when it is not `usable`), else the first of
    /// `below` (relative to the home) that is.
    fn var_or_below_home(
        &self,
        what: &str,
        (name, value): (&'static str, Option<&PathBuf>),
        (usable, why_not): (fn(&Path) -> bool, &str),
        below: &[&str],
    ) -> Result<PathBuf, NotFound> {
        let not_found = |tried| NotFound {
            what: what.to_string(),
            tried,
            env_var: name,
        };
        if let Some(v) = value {
            return if usable(v) {
                Ok(v.clone())
            } else {
                Err(not_found(vec![format!(
                    "{name}={} ({why_not})",
                    v.display()
                )]))
            };
        }
        let mut tried = vec![format!("{name} (unset)")];
        match self.home() {
            Ok(home) => {
                for b in below {
                    let p = home.join(b);
                    if usable(&p) {
                        return Ok(p);
                    }
                    tried.push(format!("{} ({why_not})", p.display()));
                }
            }
            Err(e) => tried.push(home_not_found(&e)),
        }
        Err(not_found(tried))
    }

    /// `p` itself (as given) when it is absolute or exists from [`Places::cwd`], else `<home>/p`
    /// when that exists.
    ///
    /// # Errors
    /// [`NotFound`] naming both places and [`HOME_VAR`].
    pub fn input(&self, p: &Path) -> Result<PathBuf, NotFound> {
        let here = self.cwd.as_deref().map_or(p.to_path_buf(), |c| c.join(p));
        if p.is_absolute() || here.exists() {
            return Ok(p.to_path_buf());
        }
        let mut tried = vec![format!("{} from the current folder", p.display())];
        match self.home() {
            Ok(home) => {
                let alt = home.join(p);
                if alt.exists() {
                    return Ok(alt);
                }
                tried.push(format!("{} (absent)", alt.display()));
            }
            Err(e) => tried.push(home_not_found(&e)),
        }
        Err(NotFound {
            what: p.display().to_string(),
            tried,
            env_var: HOME_VAR,
        })
    }
}

/// [`Places::home`] of this process.
///
/// # Errors
/// See [`Places::home`].
pub fn home() -> Result<PathBuf, NotFound> {
    Places::of_process().home()
}

/// `<home>/<sub>`: a folder of the home, e.g. `configs`, `scenarios`, `fixtures`.
///
/// # Errors
/// See [`Places::home`].
pub fn home_dir(sub: &str) -> Result<PathBuf, NotFound> {
    home().map(|h| h.join(sub))
}

/// [`home_dir`], or when no home is found, a warning naming every place tried and the relative
/// `sub`: for defaults that cannot fail, so that the open that follows names the file.
pub fn home_dir_or_relative(sub: &str) -> PathBuf {
    home_dir(sub).unwrap_or_else(|e| {
        tracing::warn!("{e}");
        PathBuf::from(sub)
    })
}

/// [`Places::data_dir`] of this process.
///
/// # Errors
/// See [`Places::data_dir`].
pub fn data_dir() -> Result<PathBuf, NotFound> {
    Places::of_process().data_dir()
}

/// [`Places::python`] of this process.
///
/// # Errors
/// See [`Places::python`].
pub fn python() -> Result<PathBuf, NotFound> {
    Places::of_process().python()
}

/// [`Places::input`] of this process: a relative input path from the current folder or the home.
///
/// # Errors
/// See [`Places::input`].
pub fn input(p: &Path) -> Result<PathBuf, NotFound> {
    Places::of_process().input(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checkout(root: &Path) {
        std::fs::create_dir_all(root.join("configs")).unwrap();
        std::fs::write(root.join("Cargo.toml"), "[workspace]\nmembers = []\n").unwrap();
    }

    fn bare() -> Places {
        Places::default()
    }

    #[test]
    fn the_home_variable_comes_first_and_must_hold_configs() {
        let t = tempfile::tempdir().unwrap();
        let co = t.path().join("co");
        checkout(&co);
        let inst = t.path().join("inst");
        std::fs::create_dir_all(inst.join("configs")).unwrap();
        let p = Places {
            home_var: Some(inst.clone()),
            cwd: Some(co.clone()),
            ..bare()
        };
        assert_eq!(p.home().unwrap(), inst);
        let wrong = Places {
            home_var: Some(t.path().join("nowhere")),
            cwd: Some(co),
            ..bare()
        };
        let e = wrong.home().unwrap_err();
        assert_eq!(e.env_var, HOME_VAR);
        assert!(e.to_string().contains("nowhere (holds no configs/)"), "{e}");
    }

    #[test]
    fn a_checkout_is_found_from_a_subfolder_of_the_current_folder() {
        let t = tempfile::tempdir().unwrap();
        checkout(t.path());
        let sub = t.path().join("hil").join("src");
        std::fs::create_dir_all(&sub).unwrap();
        let p = Places {
            cwd: Some(sub),
            ..bare()
        };
        assert_eq!(p.home().unwrap(), t.path());
    }

    #[test]
    fn configs_without_a_workspace_manifest_is_not_a_checkout() {
        let t = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(t.path().join("configs")).unwrap();
        std::fs::write(t.path().join("Cargo.toml"), "[package]\nname = \"x\"\n").unwrap();
        let p = Places {
            cwd: Some(t.path().to_path_buf()),
            ..bare()
        };
        assert!(p.home().is_err());
    }

    #[test]
    fn the_executable_finds_its_checkout_or_its_install_prefix() {
        let t = tempfile::tempdir().unwrap();
        checkout(t.path());
        let p = Places {
            exe: Some(t.path().join("target/release/imagineuav")),
            ..bare()
        };
        assert_eq!(p.home().unwrap(), t.path());

        let prefix = t.path().join("usr").join("local");
        let share = prefix.join("share").join("imagineuav");
        std::fs::create_dir_all(share.join("configs")).unwrap();
        let p = Places {
            exe: Some(prefix.join("bin").join("imagineuav")),
            ..bare()
        };
        assert_eq!(p.home().unwrap(), share);
    }

    #[test]
    fn nothing_found_names_every_place_and_the_variable() {
        let t = tempfile::tempdir().unwrap();
        let p = Places {
            cwd: Some(t.path().to_path_buf()),
            exe: Some(t.path().join("bin").join("imagineuav")),
            system: vec![t.path().join("share-sys")],
            ..bare()
        };
        let e = p.home().unwrap_err().to_string();
        for part in [
            "the ImagineUAV home",
            "IMAGINEUAV_HOME (unset)",
            "and its parents",
            "the executable's folder",
            "share-sys (holds no configs/)",
            "set IMAGINEUAV_HOME",
        ] {
            assert!(e.contains(part), "`{part}` missing from: {e}");
        }
    }

    #[test]
    fn data_and_python_follow_their_variables_then_the_home() {
        let t = tempfile::tempdir().unwrap();
        let co = t.path().join("main");
        checkout(&co);
        let shared = t.path().join("shared").join("data");
        std::fs::create_dir_all(&shared).unwrap();
        let venv = co.join(".venv").join("bin");
        std::fs::create_dir_all(&venv).unwrap();
        std::fs::write(venv.join("python"), "").unwrap();
        let p = Places {
            cwd: Some(co.clone()),
            ..bare()
        };
        assert_eq!(
            p.data_dir().unwrap().canonicalize().unwrap(),
            shared.canonicalize().unwrap()
        );
        assert_eq!(p.python().unwrap(), venv.join("python"));

        let p = Places {
            data_var: Some(t.path().join("no-data")),
            python_var: Some(t.path().join("no-python")),
            cwd: Some(co),
            ..bare()
        };
        assert!(p
            .data_dir()
            .unwrap_err()
            .to_string()
            .contains("IMAGINEUAV_DATA="));
        let e = p.python().unwrap_err();
        assert_eq!(e.env_var, PYTHON_VAR);
        assert!(e.to_string().contains("no-python (not a file)"), "{e}");
    }

    #[test]
    fn an_input_resolves_below_the_home_or_names_both_places() {
        let t = tempfile::tempdir().unwrap();
        checkout(t.path());
        std::fs::write(t.path().join("configs").join("sim.toml"), "").unwrap();
        let elsewhere = tempfile::tempdir().unwrap();
        let p = Places {
            home_var: Some(t.path().to_path_buf()),
            cwd: Some(elsewhere.path().to_path_buf()),
            ..bare()
        };
        assert_eq!(
            p.input(Path::new("configs/sim.toml")).unwrap(),
            t.path().join("configs/sim.toml")
        );
        let e = p.input(Path::new("configs/absent.toml")).unwrap_err();
        assert!(e.to_string().contains("absent.toml (absent)"), "{e}");
    }
}
