//! The rig of one `fly` process case: a private folder with the deployment and scenario files,
//! a free port, the simulated PX4 on a wall-clock thread, the `fly` child (its console in files),
//! samples of the simulated vehicle, signals and the control client.

use crate::px4sim::{spawn_realtime, RealtimeConfig, RealtimeHandle, RealtimeStatus, Transport};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A simulated vehicle sample (wall time since the start of `fly`).
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Wall time since `fly` started, s.
    pub t_s: f64,
    /// The simulated PX4's status.
    pub status: RealtimeStatus,
}

impl Sample {
    /// Height above the ground (NED z up), m.
    pub fn alt_m(&self) -> f64 {
        -self.status.p_ned_m[2]
    }
}

fn free_udp_port() -> std::io::Result<u16> {
    Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// A private folder for one case (removed on drop).
struct CaseDir(PathBuf);

impl CaseDir {
    fn new(name: &str) -> std::io::Result<CaseDir> {
        use std::os::unix::fs::DirBuilderExt;
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "imagineuav-{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&d)?;
        Ok(CaseDir(d))
    }
}

impl Drop for CaseDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The rig of one case: files, ports, the simulated PX4 and the running `fly`.
pub struct FlyRig {
    bin: PathBuf,
    dir: CaseDir,
    /// The deployment file.
    pub config: PathBuf,
    /// The scenario file.
    pub scenario: PathBuf,
    /// The control socket.
    pub socket: PathBuf,
    stack_port: u16,
    px4_addr: Option<SocketAddr>,
    /// The simulated PX4 (None while killed / before start).
    pub px4: Option<RealtimeHandle>,
    fly: Option<Child>,
    fly_start: Instant,
    /// Samples of the simulated vehicle.
    pub samples: Vec<Sample>,
}

/// The scenario every case flies: take off to 2 m, 4 m ahead, land.
pub const CASE_SCENARIO: &str = r#"name = "fly_case"
category = "Land"
instruction = "Fly four metres ahead and land."
description = "the process-level fly cases' mission"

[start]
p_enu_m = [0.0, 0.0, 0.0]
yaw_deg = 0.0
takeoff_alt_m = 2.0

[imagination]
source = "polyline"
points_enu_m = [[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [1.0, 0.0, 2.0], [1.5, 0.0, 2.0], [2.0, 0.0, 2.0], [2.5, 0.0, 2.0], [3.0, 0.0, 2.0], [3.5, 0.0, 2.0], [4.0, 0.0, 2.0]]

[success]
radius_m = 0.8
max_time_s = 60.0
"#;

/// The case scenario's path length, m.
pub const CASE_PATH_M: f64 = 4.0;

impl FlyRig {
    /// Files and ports for a case run by `bin` (the `imagineuav` binary).
    ///
    /// # Errors
    /// The folder, the files or a port could not be had, or `configs/sim.toml` not found.
    pub fn new(bin: &Path, name: &str) -> Result<FlyRig, String> {
        let dir = CaseDir::new(name).map_err(|e| format!("temporary folder: {e}"))?;
        let stack_port = free_udp_port().map_err(|e| format!("udp port: {e}"))?;
        let sim_toml = realtime::paths::home_dir("configs")
            .map_err(|e| e.to_string())?
            .join("sim.toml");
        let text = std::fs::read_to_string(&sim_toml)
            .map_err(|e| format!("{}: {e}", sim_toml.display()))?;
        let mut v: toml::Table = text
            .parse()
            .map_err(|e| format!("{}: {e}", sim_toml.display()))?;
        let socket = dir.0.join("ctl").join("ctl.sock");
        let set = |v: &mut toml::Table, sect: &str, key: &str, val: toml::Value| {
            if let Some(toml::Value::Table(t)) = v.get_mut(sect) {
                t.insert(key.into(), val);
            }
        };
        set(
            &mut v,
            "link",
            "url",
            toml::Value::String(format!("udpin:127.0.0.1:{stack_port}")),
        );
        set(
            &mut v,
            "log",
            "dir",
            toml::Value::String(dir.0.join("logs").display().to_string()),
        );
        let mut control = toml::Table::new();
        control.insert(
            "socket_path".into(),
            toml::Value::String(socket.display().to_string()),
        );
        v.insert("control".into(), toml::Value::Table(control));
        let config = dir.0.join("fly.toml");
        std::fs::write(&config, toml::to_string(&v).map_err(|e| e.to_string())?)
            .map_err(|e| format!("{}: {e}", config.display()))?;
        let scenario = dir.0.join("fly_case.toml");
        std::fs::write(&scenario, CASE_SCENARIO).map_err(|e| format!("{e}"))?;
        Ok(FlyRig {
            bin: bin.to_path_buf(),
            dir,
            config,
            scenario,
            socket,
            stack_port,
            px4_addr: None,
            px4: None,
            fly: None,
            fly_start: Instant::now(),
            samples: Vec::new(),
        })
    }

    /// Starts the simulated PX4 (`start_delay_s` after now), sending to the stack's port.
    ///
    /// # Errors
    /// It could not bind.
    pub fn start_px4(&mut self, start_delay_s: f64) -> Result<(), String> {
        let local = self
            .px4_addr
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 0)));
        let mut cfg = RealtimeConfig::px4_sitl(Transport::Udp {
            local,
            remote: SocketAddr::from(([127, 0, 0, 1], self.stack_port)),
        });
        cfg.start_delay_s = start_delay_s;
        let h = spawn_realtime(cfg).map_err(|e| format!("simulated PX4: {e}"))?;
        self.px4_addr = h.local_addr();
        self.px4 = Some(h);
        Ok(())
    }

    /// Kills the simulated PX4 (as SIGKILL: nothing more is sent).
    pub fn kill_px4(&mut self) {
        if let Some(h) = self.px4.take() {
            let _ = h.kill();
        }
    }

    /// Starts `imagineuav fly` with the case files and `extra` arguments.
    ///
    /// # Errors
    /// The binary could not be started.
    pub fn start_fly(&mut self, with_scenario: bool, extra: &[&str]) -> Result<(), String> {
        let mut c = Command::new(&self.bin);
        c.arg("fly").arg("--config").arg(&self.config);
        if with_scenario {
            c.arg("--scenario").arg(&self.scenario);
        }
        // Into files, not pipes: a pipe nobody reads until the exit fills (64 KiB) and blocks
        // `fly`'s console writes, which would stall the process under test.
        let out = std::fs::File::create(self.dir.0.join("stdout.txt"))
            .map_err(|e| format!("stdout file: {e}"))?;
        let err = std::fs::File::create(self.dir.0.join("stderr.txt"))
            .map_err(|e| format!("stderr file: {e}"))?;
        c.args(extra)
            .env("IMAGINEUAV_NO_COLOR", "1")
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err));
        let child = c
            .spawn()
            .map_err(|e| format!("{}: {e}", self.bin.display()))?;
        self.fly = Some(child);
        self.fly_start = Instant::now();
        Ok(())
    }

    /// Seconds since `fly` started.
    pub fn t_s(&self) -> f64 {
        self.fly_start.elapsed().as_secs_f64()
    }

    /// Samples the vehicle every 20 ms until `until` holds for the newest sample, `fly` exits,
    /// or `timeout_s` passes. Returns whether `until` held.
    pub fn watch(&mut self, timeout_s: f64, mut until: impl FnMut(&Sample) -> bool) -> bool {
        let end = Instant::now() + Duration::from_secs_f64(timeout_s);
        while Instant::now() < end {
            if let Some(h) = &self.px4 {
                let s = Sample {
                    t_s: self.t_s(),
                    status: h.status(),
                };
                self.samples.push(s);
                if until(&s) {
                    return true;
                }
            }
            if self.fly_exited() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    fn fly_exited(&mut self) -> bool {
        self.fly
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_some())
    }

    /// Sends `signal` (`INT`, `TERM`) to `fly`.
    pub fn signal(&self, signal: &str) {
        if let Some(c) = &self.fly {
            let _ = Command::new("kill")
                .arg(format!("-{signal}"))
                .arg(c.id().to_string())
                .status();
        }
    }

    /// Waits up to `timeout_s` for `fly` to exit (sampling the vehicle meanwhile); kills it
    /// after that. Returns (exit status, stdout, stderr, seconds since start at exit).
    pub fn wait_fly(&mut self, timeout_s: f64) -> (Option<i32>, String, String, f64) {
        self.watch(timeout_s, |_| false);
        let Some(mut c) = self.fly.take() else {
            return (None, String::new(), String::new(), 0.0);
        };
        let t = self.t_s();
        let status = match c.try_wait() {
            Ok(Some(s)) => s.code(),
            _ => {
                let _ = c.kill();
                let _ = c.wait();
                None
            }
        };
        let out = std::fs::read_to_string(self.dir.0.join("stdout.txt")).unwrap_or_default();
        let err = std::fs::read_to_string(self.dir.0.join("stderr.txt")).unwrap_or_default();
        (status, out, err, t)
    }

    /// Runs `imagineuav <args>` to completion (the control client).
    pub fn client(&self, args: &[&str]) -> (Option<i32>, String) {
        match Command::new(&self.bin).args(args).output() {
            Ok(o) => (
                o.status.code(),
                format!(
                    "{}{}",
                    String::from_utf8_lossy(&o.stdout),
                    String::from_utf8_lossy(&o.stderr)
                ),
            ),
            Err(e) => (None, e.to_string()),
        }
    }

    /// The folder of the case.
    pub fn dir(&self) -> &Path {
        &self.dir.0
    }
}

impl Drop for FlyRig {
    fn drop(&mut self) {
        if let Some(mut c) = self.fly.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
