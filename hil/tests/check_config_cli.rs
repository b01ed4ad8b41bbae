//! `imagineuav check-config` as a user runs it: the real binary as a process, on the shipped
//! `configs/sim.toml` and on copies of it with one thing wrong each (issue 12, item 5).

use std::io::Read;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn shipped() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sim.toml"))
        .unwrap()
}

/// Writes `text` as a config in `dir`, with the log and socket folders inside `dir`.
fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let logs = dir.join("logs");
    let sock = dir.join("run").join("control.sock");
    let mut out = String::new();
    let mut section = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            section = t.to_string();
        }
        if section == "[log]" && t.starts_with("dir") {
            out.push_str(&format!("dir = \"{}\"\n", logs.display()));
        } else if section == "[control]" && t.starts_with("socket_path") {
            out.push_str(&format!("socket_path = \"{}\"\n", sock.display()));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    let p = dir.join(name);
    std::fs::write(&p, out).unwrap();
    p
}

fn check(path: &Path) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .arg("check-config")
        .arg(path)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn replace(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "configs/sim.toml has no `{from}`");
    text.replacen(from, to, 1)
}

#[test]
fn the_shipped_file_is_valid_and_every_value_has_its_unit() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_config(dir.path(), "sim.toml", &shipped());
    let (rc, out, err) = check(&p);
    assert_eq!(rc, 0, "{out}{err}");
    assert!(out.contains("loop.rate_hz") && out.contains(" Hz"), "{out}");
    assert!(out.contains("ok    map:") && out.contains("MiB"), "{out}");
    assert!(out.trim_end().ends_with("valid"), "{out}");
}

#[test]
fn what_fly_would_refuse_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = shipped();
    let url_line = base
        .lines()
        .find(|l| l.trim_start().starts_with("url"))
        .unwrap()
        .to_string();
    let key = d.join("link.key");
    std::fs::write(&key, "0a".repeat(32)).unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let short_key = d.join("short.key");
    std::fs::write(&short_key, "0a0a").unwrap();
    std::fs::set_permissions(&short_key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let a_file = d.join("a-file");
    std::fs::write(&a_file, "x").unwrap();
    let with_key = |k: &Path| {
        replace(
            &base,
            &url_line,
            &format!("{url_line}\nsigning_key_file = \"{}\"", k.display()),
        )
    };
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "tcp",
            replace(&base, &url_line, "url = \"tcp:127.0.0.1:5760\""),
            "scheme must be udpin, udpout or serial",
        ),
        (
            "port",
            replace(&base, &url_line, "url = \"udpin:127.0.0.1:99999\""),
            "udpin:127.0.0.1:99999",
        ),
        (
            "noport",
            replace(&base, &url_line, "url = \"udpin:127.0.0.1\""),
            "expected HOST:PORT",
        ),
        ("keymode", with_key(&key), "chmod 600"),
        ("shortkey", with_key(&short_key), "short.key"),
        (
            "bigmap",
            replace(
                &replace(
                    &base,
                    "size_m = [10.0, 10.0, 5.0]",
                    "size_m = [100.0, 100.0, 100.0]",
                ),
                "resolution_m = 0.1",
                "resolution_m = 0.2",
            ),
            "more than the limit of 1024 MiB",
        ),
    ];
    for (name, text, want) in cases {
        let p = write_config(d, &format!("{name}.toml"), &text);
        let (rc, out, err) = check(&p);
        assert_eq!(rc, 1, "{name}: {out}{err}");
        assert!(err.contains(want), "{name}: stderr lacks `{want}`: {err}");
        assert!(out.contains("ERROR"), "{name}: {out}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
    // A log folder that is a file (write_config puts logs under the temp dir: point it at a file).
    let p = write_config(d, "logfile.toml", &base);
    let t = std::fs::read_to_string(&p).unwrap().replace(
        &format!("dir = \"{}\"", d.join("logs").display()),
        &format!("dir = \"{}\"", a_file.display()),
    );
    std::fs::write(&p, t).unwrap();
    let (rc, _, err) = check(&p);
    assert_eq!(rc, 1, "{err}");
    assert!(
        err.contains("log.dir") && err.contains("not a folder"),
        "{err}"
    );
}

#[test]
fn a_toml_error_has_its_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.toml");
    std::fs::write(&p, "[deployment]\nname = \"x\"\n[link\nurl = 3\n").unwrap();
    let (rc, _, err) = check(&p);
    assert_eq!(rc, 1);
    assert!(err.contains("at line 3, column"), "{err}");
}

#[test]
fn a_closed_pipe_is_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_config(dir.path(), "sim.toml", &shipped());
    let mut child = Command::new(env!("CARGO_BIN_EXE_imagineuav"))
        .arg("check-config")
        .arg(&p)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // `| head -c 0`: the reader is gone before the first line is written, so the write fails
    // with EPIPE (Rust ignores SIGPIPE; an unhandled EPIPE in println! panics with rc 101).
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
