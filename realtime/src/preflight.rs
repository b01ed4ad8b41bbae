//! Pre-flight checks of a deployment: everything start-up would refuse, found before start-up.
//!
//! ## Why
//! [`Config::load`] checks the file against the schema (types, ranges, cross-key rules), but a
//! file can be valid TOML with every value in range and still not fly: a `tcp:` URL, port 99999,
//! a signing key others can read, a log folder that is a file, a socket folder that cannot be
//! made, a map of 7 GiB, models or frames that are not there. `imagineuav check-config` runs
//! [`checks`] and prints every value with its unit ([`values`]); `imagineuav fly` runs the same
//! [`checks`] before it opens anything, so the two cannot disagree.
//!
//! Nothing here opens a socket, loads a model or allocates a map: the checks are read-only looks
//! at the file system and arithmetic on the configuration.

use std::path::{Path, PathBuf};

use firmware_io::LinkUrl;

use crate::config::{range_text, Config, Kind, SCHEMA};
use crate::{mapping, params};

/// One check's result.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finding {
    /// What was checked: a config key (`link.url`) or a component (`map`).
    pub subject: String,
    /// Whether start-up would accept it.
    pub ok: bool,
    /// What was found, with units.
    pub text: String,
}

impl Finding {
    fn ok(subject: &str, text: impl Into<String>) -> Self {
        Self {
            subject: subject.to_string(),
            ok: true,
            text: text.into(),
        }
    }
    fn bad(subject: &str, text: impl Into<String>) -> Self {
        Self {
            subject: subject.to_string(),
            ok: false,
            text: text.into(),
        }
    }
}

/// Every start-up check on `cfg` (see the module docs), in a fixed order.
pub fn checks(cfg: &Config) -> Vec<Finding> {
    let mut out = Vec::new();
    check_link(cfg, &mut out);
    check_map(cfg, &mut out);
    check_log_dir(&cfg.log.dir, &mut out);
    check_socket(&cfg.control.socket_path, &mut out);
    check_inference(cfg, &mut out);
    out
}

/// The first failed check, as one error line naming the subject.
pub fn first_error(findings: &[Finding]) -> Option<String> {
    findings
        .iter()
        .find(|f| !f.ok)
        .map(|f| format!("{}: {}", f.subject, f.text))
}

fn check_link(cfg: &Config, out: &mut Vec<Finding>) {
    let url = &cfg.link.url;
    match LinkUrl::parse(url) {
        Ok(LinkUrl::UdpIn(a)) if a.port() == 0 => out.push(Finding::bad(
            "link.url",
            format!("{url}: port 0 listens on a random port the autopilot cannot know"),
        )),
        Ok(LinkUrl::UdpIn(a)) => out.push(Finding::ok(
            "link.url",
            format!(
                "{url}: listen on UDP {a}; the autopilot is whoever sends its frames there \
                 (PX4 SITL's offboard link sends to 14540)"
            ),
        )),
        Ok(LinkUrl::UdpOut(a)) if a.port() == 0 => out.push(Finding::bad(
            "link.url",
            format!("{url}: cannot send to port 0"),
        )),
        Ok(LinkUrl::UdpOut(a)) => out.push(Finding::ok(
            "link.url",
            format!("{url}: send to UDP {a} (PX4 SITL listens on 14580)"),
        )),
        Ok(LinkUrl::Serial { device, baud }) => {
            if Path::new(&device).exists() {
                out.push(Finding::ok(
                    "link.url",
                    format!("{url}: serial {device} at {baud} baud"),
                ));
            } else {
                out.push(Finding::bad(
                    "link.url",
                    format!("{url}: serial device {device} does not exist"),
                ));
            }
        }
        Err(e) => out.push(Finding::bad("link.url", e.to_string())),
    }
    match &cfg.link.signing_key_file {
        Some(path) => match firmware_io::load_signing_key(path) {
            Ok(_) => out.push(Finding::ok(
                "link.signing_key_file",
                format!(
                    "{}: a private 32-byte key; {}",
                    path.display(),
                    if cfg.link.require_signed {
                        "unsigned frames are refused"
                    } else {
                        "unsigned frames are accepted until the first signed one (link.require_signed = false)"
                    }
                ),
            )),
            Err(e) => out.push(Finding::bad("link.signing_key_file", e.to_string())),
        },
        None => out.push(Finding::ok(
            "link.signing_key_file",
            "not set: the link is unsigned (any local process can send frames with the autopilot's ids; see docs/security.md)",
        )),
    }
    match params::link_config(cfg).and_then(|l| l.validate().map(|()| l)) {
        Ok(l) => out.push(Finding::ok(
            "link",
            format!(
                "system {}/{} -> autopilot {}/{}, heartbeat {} Hz, link loss after {} s",
                l.system_id,
                l.component_id,
                l.autopilot_system_id,
                l.autopilot_component_id,
                l.heartbeat_rate_hz,
                l.link_loss_timeout_s
            ),
        )),
        // A bad key was reported above already.
        Err(firmware_io::LinkError::BadKey { .. }) => {}
        Err(e) => out.push(Finding::bad("link", e.to_string())),
    }
}

fn check_map(cfg: &Config, out: &mut Vec<Finding>) {
    let mcfg = params::map_config(cfg);
    match mapping::map_memory(&mcfg) {
        Ok(([nx, ny, nz], bytes)) => out.push(Finding::ok(
            "map",
            format!(
                "{nx} x {ny} x {nz} cells of {} m: {:.1} MiB in {} copies (limit {:.0} MiB)",
                mcfg.resolution_m,
                bytes as f64 / (1 << 20) as f64,
                mapping::MAP_COPIES,
                mapping::MAX_MAP_MEMORY_BYTES as f64 / (1 << 20) as f64
            ),
        )),
        Err(e) => out.push(Finding::bad("map", e.to_string())),
    }
}

/// The nearest ancestor of `p` that exists (`p` itself when it does).
fn existing_ancestor(p: &Path) -> Option<PathBuf> {
    let mut cur = if p.as_os_str().is_empty() {
        Path::new(".")
    } else {
        p
    };
    loop {
        if cur.exists() {
            return Some(cur.to_path_buf());
        }
        cur = match cur.parent() {
            Some(q) if !q.as_os_str().is_empty() => q,
            _ => Path::new("."),
        };
        if cur == Path::new(".") && !cur.exists() {
            return None;
        }
    }
}

fn writable(dir: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    let mut c = dir.as_os_str().as_bytes().to_vec();
    c.push(0);
    // SAFETY: `c` is a NUL-terminated byte string that lives across the call; access() only
    // reads it.
    unsafe { libc::access(c.as_ptr().cast(), libc::W_OK | libc::X_OK) == 0 }
}

/// A folder start-up creates if needed: it must be a folder (or not exist yet under a folder we
/// may write).
fn check_folder(subject: &str, dir: &Path, what: &str, out: &mut Vec<Finding>) {
    if dir.exists() {
        if !dir.is_dir() {
            out.push(Finding::bad(
                subject,
                format!("{} exists and is not a folder", dir.display()),
            ));
        } else if !writable(dir) {
            out.push(Finding::bad(
                subject,
                format!("{}: this user may not write there", dir.display()),
            ));
        } else {
            out.push(Finding::ok(subject, format!("{}: {what}", dir.display())));
        }
        return;
    }
    match existing_ancestor(dir) {
        Some(a) if a.is_dir() && writable(&a) => out.push(Finding::ok(
            subject,
            format!("{}: will be created ({what})", dir.display()),
        )),
        Some(a) if a.is_dir() => out.push(Finding::bad(
            subject,
            format!(
                "{} cannot be created: this user may not write to {}",
                dir.display(),
                a.display()
            ),
        )),
        Some(a) => out.push(Finding::bad(
            subject,
            format!(
                "{} cannot be created: {} is not a folder",
                dir.display(),
                a.display()
            ),
        )),
        None => out.push(Finding::bad(
            subject,
            format!("{} cannot be created", dir.display()),
        )),
    }
}

fn check_log_dir(dir: &Path, out: &mut Vec<Finding>) {
    check_folder("log.dir", dir, "flight logs (ULog)", out);
}

fn check_socket(socket: &Path, out: &mut Vec<Finding>) {
    let Some(dir) = socket.parent().filter(|d| !d.as_os_str().is_empty()) else {
        out.push(Finding::bad(
            "control.socket_path",
            format!("{}: needs a folder", socket.display()),
        ));
        return;
    };
    let mut found = Vec::new();
    check_folder(
        "control.socket_path",
        dir,
        "the control socket's private folder (mode 0700)",
        &mut found,
    );
    if found.iter().all(|f| f.ok) && dir.is_dir() {
        if let Err(e) = crate::control::access::check_socket_folder(dir) {
            found = vec![Finding::bad("control.socket_path", e.to_string())];
        }
    }
    out.extend(found);
}

fn check_inference(cfg: &Config, out: &mut Vec<Finding>) {
    let inf = &cfg.inference;
    if !inf.enabled {
        out.push(Finding::ok(
            "inference",
            "disabled (inference.enabled = false): references come from --scenario or a file",
        ));
        return;
    }
    match &inf.model_dir {
        None => out.push(Finding::bad(
            "inference.model_dir",
            "not set (inference.enabled = true)",
        )),
        Some(dir) => {
            let p = inference::pipeline::ModelPaths::in_dir(dir);
            let missing: Vec<String> = [
                &p.text_encoder,
                &p.vae_encoder,
                &p.dit,
                &p.vae_decoder,
                &p.action_extractor,
            ]
            .iter()
            .filter(|f| !f.is_file())
            .map(|f| f.display().to_string())
            .collect();
            if missing.is_empty() {
                out.push(Finding::ok(
                    "inference.model_dir",
                    format!(
                        "{}: all five models present (not loaded here)",
                        dir.display()
                    ),
                ));
            } else {
                out.push(Finding::bad(
                    "inference.model_dir",
                    format!("missing: {}", missing.join(", ")),
                ));
            }
        }
    }
    match &inf.frame_dir {
        None => out.push(Finding::bad(
            "inference.frame_dir",
            "not set: the imagination needs camera frames (PPM/PGM files)",
        )),
        Some(d) if !d.is_dir() => out.push(Finding::bad(
            "inference.frame_dir",
            format!("{} is not a folder", d.display()),
        )),
        Some(d) => out.push(Finding::ok("inference.frame_dir", d.display().to_string())),
    }
    match inference::runtime::locate_onnxruntime(inf.ort_dylib_path.as_deref()) {
        Ok(p) => out.push(Finding::ok(
            "inference.ort_dylib_path",
            format!("ONNX Runtime at {}", p.display()),
        )),
        Err(e) => out.push(Finding::bad("inference.ort_dylib_path", e.to_string())),
    }
    if let Err(e) = crate::fly::imagine::contract_params(inf.contract.as_deref()) {
        out.push(Finding::bad("inference.contract", e.to_string()));
    }
}

/// One line per schema key: `key = value unit` (or `(absent)`), with the allowed range.
///
/// `text` is the deployment file as read; values are shown as written.
pub fn values(text: &str) -> Vec<String> {
    let table: toml::Table = text.parse().unwrap_or_default();
    SCHEMA
        .iter()
        .map(|p| {
            let (section, name) = p.key.split_once('.').unwrap_or(("", p.key));
            let v = table
                .get(section)
                .and_then(|s| s.as_table())
                .and_then(|s| s.get(name));
            let shown = match v {
                Some(toml::Value::String(s)) => format!("\"{s}\""),
                Some(v) => {
                    let mut s = v.to_string();
                    if !p.unit.is_empty() {
                        s.push(' ');
                        s.push_str(p.unit);
                    }
                    s
                }
                None => "(absent: default)".to_string(),
            };
            let range = match p.kind {
                Kind::Float | Kind::Int | Kind::Vec3 => format!("  [{}]", range_text(p)),
                _ => String::new(),
            };
            format!("  {:<36} = {shown}{range}", p.key)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(edit: impl FnOnce(&mut Config)) -> Config {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/px4_sitl.toml"),
        )
        .unwrap();
        let mut c = Config::from_toml_str(&text, "px4_sitl.toml").unwrap();
        edit(&mut c);
        c
    }

    fn failed(c: &Config, subject: &str) -> String {
        let f = checks(c);
        f.iter()
            .find(|f| !f.ok && f.subject == subject)
            .map(|f| f.text.clone())
            .unwrap_or_else(|| panic!("{subject} passed: {f:?}"))
    }

    #[test]
    fn urls_start_up_would_refuse_are_errors() {
        for url in [
            "tcp:127.0.0.1:5760",
            "udpin:127.0.0.1:99999",
            "udpin:127.0.0.1",
            "udpin:127.0.0.1:0",
        ] {
            let c = cfg(|c| c.link.url = url.to_string());
            let t = failed(&c, "link.url");
            assert!(t.contains(url) || t.contains("port 0"), "{url}: {t}");
        }
    }

    #[test]
    fn the_map_memory_is_checked_against_the_limit() {
        let c = cfg(|c| {
            c.map.size_m = [100.0, 100.0, 100.0];
            c.map.resolution_m = 0.2;
        });
        let t = failed(&c, "map");
        assert!(t.contains("MiB") && t.contains("limit"), "{t}");
        let ok = checks(&cfg(|_| {}));
        let m = ok.iter().find(|f| f.subject == "map").unwrap();
        assert!(m.ok && m.text.contains("MiB"), "{m:?}");
    }

    #[test]
    fn a_log_dir_that_is_a_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("not-a-folder");
        std::fs::write(&file, "x").unwrap();
        let c = cfg(|c| c.log.dir = file.clone());
        assert!(failed(&c, "log.dir").contains("not a folder"));
        let c = cfg(|c| c.log.dir = file.join("below"));
        assert!(failed(&c, "log.dir").contains("not a folder"));
        let c = cfg(|c| c.log.dir = dir.path().join("new/logs"));
        assert!(checks(&c).iter().any(|f| f.subject == "log.dir" && f.ok));
    }

    #[test]
    fn inference_without_models_or_frames_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let c = cfg(|c| {
            c.inference.enabled = true;
            c.inference.model_dir = Some(dir.path().to_path_buf());
            c.inference.frame_dir = None;
        });
        assert!(failed(&c, "inference.model_dir").contains("dit.onnx"));
        assert!(failed(&c, "inference.frame_dir").contains("not set"));
    }

    #[test]
    fn values_carry_units_and_ranges() {
        let text = "[loop]\nrate_hz = 100\n";
        let v = values(text);
        let l = v.iter().find(|l| l.contains("loop.rate_hz")).unwrap();
        assert!(l.contains("= 100 Hz") && l.contains("allowed range"), "{l}");
        assert!(v.iter().any(|l| l.contains("(absent: default)")));
    }
}
