//! The installed binary finds its files through run-time paths, not the build machine's
//! (`realtime::paths`, issue 13): a copy of `imagineuav` outside the checkout, run from a folder
//! outside it, resolves `configs/sim.toml` through `IMAGINEUAV_HOME` or an install prefix's
//! `share/imagineuav`, and without either fails naming every place it tried and the variable.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn checkout() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap()
}

/// `<dir>/bin/imagineuav`: a hard link to the built binary, or a copy across file systems.
fn install_binary(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let exe = bin.join("imagineuav");
    let built = env!("CARGO_BIN_EXE_imagineuav");
    if std::fs::hard_link(built, &exe).is_err() {
        std::fs::copy(built, &exe).unwrap();
    }
    exe
}

/// `exe check-config configs/sim.toml` from `cwd`, with none of the variables but `home`.
fn check_config(exe: &Path, cwd: &Path, home: Option<&Path>) -> Output {
    let mut c = Command::new(exe);
    c.arg("check-config")
        .arg("configs/sim.toml")
        .current_dir(cwd)
        .env_remove("IMAGINEUAV_HOME")
        .env_remove("IMAGINEUAV_DATA")
        .env_remove("IMAGINEUAV_PYTHON");
    if let Some(h) = home {
        c.env("IMAGINEUAV_HOME", h);
    }
    c.output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A folder outside the checkout (the system temporary folder, not `target/`).
fn outside() -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    assert!(
        !t.path().starts_with(checkout()),
        "the temporary folder {} is inside the checkout",
        t.path().display()
    );
    t
}

#[test]
fn a_copy_outside_the_checkout_resolves_through_imagineuav_home() {
    let t = outside();
    let exe = install_binary(t.path());
    let home = checkout();
    let o = check_config(&exe, t.path(), Some(&home));
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    let want = format!("{}: deployment", home.join("configs/sim.toml").display());
    assert!(out.starts_with(&want), "stdout: {out}\nstderr: {err}");
    assert!(!err.contains("not found"), "stderr: {err}");
}

#[test]
fn a_copy_in_an_install_prefix_finds_share_imagineuav() {
    let t = outside();
    let exe = install_binary(t.path());
    let share = t.path().join("share").join("imagineuav");
    std::fs::create_dir_all(share.join("configs")).unwrap();
    std::fs::copy(
        checkout().join("configs/sim.toml"),
        share.join("configs/sim.toml"),
    )
    .unwrap();
    let elsewhere = outside();
    let o = check_config(&exe, elsewhere.path(), None);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    let want = format!("{}: deployment", share.join("configs/sim.toml").display());
    assert!(out.starts_with(&want), "stdout: {out}\nstderr: {err}");
}

#[test]
fn a_copy_outside_the_checkout_without_imagineuav_home_fails_naming_the_places() {
    let t = outside();
    let exe = install_binary(t.path());
    let o = check_config(&exe, t.path(), None);
    let err = text(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "stderr: {err}");
    for part in [
        "configs/sim.toml not found",
        "from the current folder",
        "IMAGINEUAV_HOME (unset)",
        &format!("{} and its parents", t.path().display()),
        &format!("the executable's folder {}", t.path().join("bin").display()),
        "/usr/share/imagineuav (holds no configs/)",
        "set IMAGINEUAV_HOME",
    ] {
        assert!(err.contains(part), "`{part}` missing from stderr: {err}");
    }
}

#[test]
fn a_wrong_imagineuav_home_is_an_error_not_skipped() {
    let t = outside();
    let exe = install_binary(t.path());
    let o = check_config(&exe, &checkout(), Some(&t.path().join("nowhere")));
    // from inside the checkout the relative path exists as given: the variable is not consulted
    assert!(text(&o.stdout).starts_with("configs/sim.toml: deployment"));
    let o = check_config(&exe, t.path(), Some(&t.path().join("nowhere")));
    let err = text(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "stderr: {err}");
    assert!(
        err.contains("IMAGINEUAV_HOME=") && err.contains("nowhere (holds no configs/)"),
        "stderr: {err}"
    );
}
