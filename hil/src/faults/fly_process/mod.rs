//! Fault cases of the real `imagineuav fly` as a process: the binary started as a user starts
//! it, against the simulated PX4 ([`crate::px4sim::spawn_realtime`], the behaviours of the real
//! PX4 SITL flights in `shared/data/px4_sitl_fly`) over UDP on 127.0.0.1, with the fault done to
//! it as it happens on a real vehicle: PX4 started late, killed, restarted in the air; SIGINT
//! and SIGTERM in the air, a second signal; `instruct` to a `fly` without an inference worker.
//!
//! ## Overview
//! [`FlyRig`] writes a deployment file (`configs/sim.toml` on free loopback ports, the log and
//! the control socket in a private temporary folder) and a short scenario (take off to 2 m,
//! 4 m ahead, land), starts the simulated PX4 and the binary, samples the simulated vehicle every
//! 20 ms and collects the exit status and both output streams. Each [`FlyCase`] says what it does
//! to the flight and checks what the user would see: the exit status of the table in
//! `docs/px4.md`, the console line, and what the vehicle did (never climbed after a signal,
//! landed where it was, was never armed again after a restart, was disarmed when `fly` exited).
//!
//! Real time: each case takes 10-30 s of wall time (PX4's own timings: 1.5 s prestream, take-off,
//! ~2 s auto-disarm after touchdown). Figures are wall-clock, so the limits leave room for a
//! loaded 2-core machine (CI) and are stated with each check.

mod rig;

pub use rig::{FlyRig, Sample, CASE_PATH_M, CASE_SCENARIO};
use std::path::Path;

/// The cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlyCase {
    /// The mission as it should go: exit 0 only once PX4 has disarmed; `control status` names
    /// the mission phase and PX4's mode.
    Nominal,
    /// No autopilot at all, `--wait-autopilot-s 2`: exit 3 with one line saying so.
    NoAutopilot,
    /// PX4 starts 6 s after `fly`: the mission flies.
    LateAutopilot,
    /// PX4 killed in the air: exit 4, one line, within 1 s of the link-loss timeout.
    AutopilotKilled,
    /// PX4 restarted in the air (a fresh PX4 on the ground, disarmed, 1 s later): the mission
    /// ends (exit 4 or 5) and the stack never arms the rebooted vehicle.
    AutopilotRestart,
    /// SIGINT at 2 m: lands where it is, never climbs, exit 6 once disarmed.
    SigintInAir,
    /// SIGTERM at 2 m: the same.
    SigtermInAir,
    /// A second SIGINT during the safe stop: exit 7 at once, with a warning.
    SecondSignal,
    /// `imagineuav instruct` to a `fly` flying a scenario (no inference worker): the client exits
    /// 1 with the reason; the flight goes on.
    InstructWithoutWorker,
    /// Two flights on the same PX4: the second scenario is flown from where the vehicle stands
    /// (not in PX4's absolute frame).
    SecondFlightAnchored,
}

impl FlyCase {
    /// Every case.
    pub const ALL: [FlyCase; 10] = [
        FlyCase::Nominal,
        FlyCase::NoAutopilot,
        FlyCase::LateAutopilot,
        FlyCase::AutopilotKilled,
        FlyCase::AutopilotRestart,
        FlyCase::SigintInAir,
        FlyCase::SigtermInAir,
        FlyCase::SecondSignal,
        FlyCase::InstructWithoutWorker,
        FlyCase::SecondFlightAnchored,
    ];

    /// Short name (table, test names).
    pub fn name(self) -> &'static str {
        match self {
            FlyCase::Nominal => "fly_nominal",
            FlyCase::NoAutopilot => "fly_no_autopilot",
            FlyCase::LateAutopilot => "fly_late_autopilot",
            FlyCase::AutopilotKilled => "fly_autopilot_killed",
            FlyCase::AutopilotRestart => "fly_autopilot_restart",
            FlyCase::SigintInAir => "fly_sigint_in_air",
            FlyCase::SigtermInAir => "fly_sigterm_in_air",
            FlyCase::SecondSignal => "fly_second_signal",
            FlyCase::InstructWithoutWorker => "fly_instruct_without_worker",
            FlyCase::SecondFlightAnchored => "fly_second_flight_anchored",
        }
    }
}

/// Runs every case ([`FlyCase::ALL`]) with `bin`, `parallel` at a time (each on its own ports
/// and folder); results in the order of [`FlyCase::ALL`].
pub fn run_fly_cases(bin: &Path, parallel: usize) -> Vec<FlyCaseResult> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::with_capacity(FlyCase::ALL.len()));
    std::thread::scope(|sc| {
        for _ in 0..parallel.max(1) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&case) = FlyCase::ALL.get(i) else {
                    break;
                };
                let r = run_fly_case(bin, case);
                results
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .push((i, r));
            });
        }
    });
    let mut v = results
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    v.sort_by_key(|(i, _)| *i);
    v.into_iter().map(|(_, r)| r).collect()
}

/// What a case saw.
#[derive(Debug, Clone)]
pub struct FlyCaseResult {
    /// The case.
    pub case: FlyCase,
    /// Every check held.
    pub passed: bool,
    /// Each check: what, and whether it held.
    pub checks: Vec<(String, bool)>,
    /// The exit status of the (last) `fly`.
    pub exit_code: Option<i32>,
    /// Its standard error.
    pub stderr: String,
    /// Its standard output.
    pub stdout: String,
    /// The figure of the case (e.g. seconds from the kill to the exit), for the table.
    pub figure: String,
}

struct Checks(Vec<(String, bool)>);

impl Checks {
    fn check(&mut self, what: impl Into<String>, ok: bool) {
        self.0.push((what.into(), ok));
    }
}

/// An exit status for the table: the code, or how it did not exit.
fn code_text(code: Option<i32>) -> String {
    code.map_or_else(
        || "none (killed after the timeout)".into(),
        |c| c.to_string(),
    )
}

/// Height reached at or after `t_s`, m.
fn max_alt_after(samples: &[Sample], t_s: f64) -> f64 {
    samples
        .iter()
        .filter(|s| s.t_s >= t_s)
        .map(Sample::alt_m)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn horizontal(s: &Sample) -> [f64; 2] {
    [s.status.p_ned_m[0], s.status.p_ned_m[1]]
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Flies until the vehicle is at `alt_m` and `ahead_m` from where it took off.
fn until_airborne(rig: &mut FlyRig, timeout_s: f64, ahead_m: f64) -> Option<Sample> {
    let mut home: Option<[f64; 2]> = None;
    let ok = rig.watch(timeout_s, |s| {
        let h = *home.get_or_insert(horizontal(s));
        s.status.armed && s.alt_m() > 1.8 && dist2(horizontal(s), h) >= ahead_m
    });
    if ok {
        rig.samples.last().copied()
    } else {
        None
    }
}

/// Runs `case` with the binary `bin`.
pub fn run_fly_case(bin: &Path, case: FlyCase) -> FlyCaseResult {
    let mut c = Checks(Vec::new());
    let mut figure = String::new();
    let mut exit = None;
    let (mut out, mut err) = (String::new(), String::new());
    let mut body = || -> Result<(), String> {
        let mut rig = FlyRig::new(bin, case.name())?;
        match case {
            FlyCase::Nominal => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 1.0);
                c.check("took off and followed the path", up.is_some());
                let sock = rig.socket.display().to_string();
                let (code, text) = rig.client(&["control", "status", "--socket", &sock]);
                c.check(
                    format!("control status answers with the phase and PX4's mode: {text}"),
                    code == Some(0) && text.contains("\"phase\"") && text.contains("OFFBOARD"),
                );
                let (code, o, e, t) = rig.wait_fly(60.0);
                exit = code;
                (out, err) = (o, e);
                let last = rig.samples.last().map(|s| s.status);
                c.check("exit 0 (mission completed)", code == Some(0));
                c.check(
                    "PX4 had disarmed when fly exited",
                    last.is_some_and(|s| !s.armed),
                );
                c.check(
                    "the console said what the vehicle did",
                    err.contains("autopilot found") && err.contains("landed and disarmed"),
                );
                figure = format!("exit {} after {t:.1} s", code_text(code));
            }
            FlyCase::NoAutopilot => {
                rig.start_fly(true, &["--wait-autopilot-s", "2"])?;
                let (code, o, e, t) = rig.wait_fly(15.0);
                exit = code;
                (out, err) = (o, e);
                c.check("exit 3 (autopilot never found)", code == Some(3));
                c.check(
                    "said it was waiting, and that nothing came",
                    err.contains("waiting for the autopilot on")
                        && err.contains("no heartbeat from the autopilot"),
                );
                c.check(
                    format!("gave up after 2-6 s ({t:.1} s)"),
                    (2.0..6.0).contains(&t),
                );
                figure = format!("exit {} after {t:.1} s", code_text(code));
            }
            FlyCase::LateAutopilot => {
                rig.start_px4(6.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 50.0, 1.0);
                c.check("took off once PX4 was up", up.is_some());
                let (code, o, e, t) = rig.wait_fly(60.0);
                exit = code;
                (out, err) = (o, e);
                c.check("exit 0 (mission completed)", code == Some(0));
                figure = format!("exit {} after {t:.1} s", code_text(code));
            }
            FlyCase::AutopilotKilled => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 1.0);
                c.check("in the air before the kill", up.is_some());
                let t_kill = rig.t_s();
                rig.kill_px4();
                let (code, o, e, t) = rig.wait_fly(20.0);
                exit = code;
                (out, err) = (o, e);
                c.check("exit 4 (autopilot lost)", code == Some(4));
                c.check(
                    "one line says what was lost",
                    err.contains("autopilot lost in flight"),
                );
                // link_loss_timeout_s = 3 s in configs/sim.toml; 1 s for the exit, 1 s of
                // margin for a loaded machine
                let dt = t - t_kill;
                c.check(
                    format!("exited {dt:.1} s after the kill (link loss 3 s + 1 s, +1 s margin)"),
                    dt <= 5.0,
                );
                figure = format!("exit {}, {dt:.1} s after the kill", code_text(code));
            }
            FlyCase::AutopilotRestart => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 1.0);
                c.check("in the air before the restart", up.is_some());
                rig.kill_px4();
                let t_restart = rig.t_s();
                rig.start_px4(1.0)?;
                let (code, o, e, t) = rig.wait_fly(30.0);
                exit = code;
                (out, err) = (o, e);
                let rearmed = rig
                    .samples
                    .iter()
                    .any(|s| s.t_s > t_restart && s.status.booted && s.status.armed);
                c.check("the rebooted PX4 was never armed", !rearmed);
                c.check(
                    "exit 4 or 5 (autopilot lost / mission aborted)",
                    matches!(code, Some(4 | 5)),
                );
                figure = format!(
                    "exit {} {:.1} s after the restart",
                    code_text(code),
                    t - t_restart
                );
            }
            FlyCase::SigintInAir | FlyCase::SigtermInAir => {
                let sig = if case == FlyCase::SigintInAir {
                    "INT"
                } else {
                    "TERM"
                };
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 1.0);
                c.check("in the air at 2 m", up.is_some());
                let at = up.map_or([0.0; 2], |s| horizontal(&s));
                let alt0 = up.map_or(0.0, |s| s.alt_m());
                let t_sig = rig.t_s();
                rig.signal(sig);
                let (code, o, e, t) = rig.wait_fly(40.0);
                exit = code;
                (out, err) = (o, e);
                let climb = max_alt_after(&rig.samples, t_sig) - alt0;
                let last = rig.samples.last().copied();
                let drift = last.map_or(f64::INFINITY, |s| dist2(horizontal(&s), at));
                c.check(
                    format!("never climbed (+{climb:.2} m, at most 0.3)"),
                    climb <= 0.3,
                );
                c.check(
                    format!("landed where it was ({drift:.2} m away, at most 1.5)"),
                    drift <= 1.5,
                );
                c.check(
                    "landed and disarmed when fly exited",
                    last.is_some_and(|s| !s.status.armed && s.alt_m() < 0.3),
                );
                c.check("exit 6 (stopped by a signal, safe)", code == Some(6));
                c.check("the console said so", err.contains("signal: landing"));
                figure = format!(
                    "exit {} {:.1} s after SIG{sig}, climb {climb:+.2} m, {drift:.2} m from there",
                    code_text(code),
                    t - t_sig
                );
            }
            FlyCase::SecondSignal => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 1.0);
                c.check("in the air at 2 m", up.is_some());
                rig.signal("INT");
                rig.watch(1.0, |_| false);
                let t2 = rig.t_s();
                rig.signal("INT");
                let (code, o, e, t) = rig.wait_fly(10.0);
                exit = code;
                (out, err) = (o, e);
                c.check("exit 7 (second signal)", code == Some(7));
                c.check("warned", err.contains("second signal"));
                c.check(
                    format!("exited {:.2} s after the second signal (at most 2)", t - t2),
                    t - t2 <= 2.0,
                );
                figure = format!(
                    "exit {} {:.2} s after the second signal",
                    code_text(code),
                    t - t2
                );
            }
            FlyCase::InstructWithoutWorker => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let up = until_airborne(&mut rig, 40.0, 0.5);
                c.check("in the air", up.is_some());
                let sock = rig.socket.display().to_string();
                let (code, text) = rig.client(&["instruct", "fly to the tree", "--socket", &sock]);
                c.check(
                    format!("the client exits 1 naming the reason: {}", text.trim()),
                    code == Some(1) && text.contains("no inference worker"),
                );
                let (code, o, e, _) = rig.wait_fly(60.0);
                exit = code;
                (out, err) = (o, e);
                c.check("the flight went on: exit 0", code == Some(0));
                figure = format!("client refused; fly exit {}", code_text(code));
            }
            FlyCase::SecondFlightAnchored => {
                rig.start_px4(0.0)?;
                rig.start_fly(true, &[])?;
                let (code1, ..) = rig.wait_fly(60.0);
                c.check("first flight: exit 0", code1 == Some(0));
                let end1 = rig.samples.last().map(horizontal);
                rig.samples.clear();
                rig.start_fly(true, &[])?;
                let (code, o, e, _) = rig.wait_fly(60.0);
                exit = code;
                (out, err) = (o, e);
                c.check("second flight: exit 0", code == Some(0));
                let end2 = rig.samples.last().map(horizontal);
                let (d, back) = match (end1, end2) {
                    (Some(a), Some(b)) => (dist2(a, b), dist2(b, [0.0, 0.0])),
                    _ => (0.0, 0.0),
                };
                c.check(
                    format!(
                        "the second flight went {d:.1} m from where the first ended (path {CASE_PATH_M} m, within 1 m)"
                    ),
                    (d - CASE_PATH_M).abs() <= 1.0,
                );
                c.check(
                    format!("and did not go back to PX4's origin ({back:.1} m from it)"),
                    back > CASE_PATH_M + 1.0,
                );
                figure = format!("second flight {d:.1} m from the first's end");
            }
        }
        let _ = rig.dir();
        Ok(())
    };
    if let Err(e) = body() {
        c.check(format!("the case could be set up: {e}"), false);
    }
    let passed = c.0.iter().all(|(_, ok)| *ok);
    FlyCaseResult {
        case,
        passed,
        checks: c.0,
        exit_code: exit,
        stderr: err,
        stdout: out,
        figure,
    }
}
