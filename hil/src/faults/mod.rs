//! The fault-injection flight suite: the real stack flown against the simulated PX4 while a
//! fault is injected during the Follow phase, with the reaction measured on the simulated clock.
//!
//! ## Overview
//! Every case ([`FaultKind`]) flies the same short built-in scenario ([`fault_scenario`]: a
//! 10 m corridor through a 2.8 m gap between two buildings) with [`crate::sim::SimRun`] and a
//! [`crate::sim::SimHooks`] implementation that injects the fault `INJECT_AFTER_FOLLOW_S` after
//! Follow begins. The hook records every failsafe-mode, mission-phase and OFFBOARD-phase change
//! from the stack's status after each step, and the time the fault became *detectable* (the last
//! good message plus the table's timeout, the first heartbeat that shows a mode change, ...).
//! The reaction time is `reacted_at - detectable_at`, both on the simulated clock.
//!
//! Every case asserts: no panic (the flight runs under `catch_unwind`), no collision with the
//! world (the vehicle radius included), the expected reaction within [`MAX_REACTION_S`], and
//! (when a Python with pyulog is given) a complete flight log whose `failsafe_event` records
//! match the transitions seen in the status ([`log_check`]).
//!
//! ## Why on the simulated clock
//! The sim runs faster than real time and deterministically: a reaction time measured in
//! simulated seconds is the time the stack's logic takes (its tick granularity included), not
//! the load of the machine running the test. The wall-clock cost of each step is recorded too
//! (CPU-hog case) but never asserted.

mod cases;
pub mod fly_process;
pub mod log_check;

pub use cases::fault_scenario;

use crate::sim::{SimError, SimOptions, SimRun};
use realtime::failsafe::FailsafeMode;
use realtime::mission::Phase;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// The largest accepted reaction time, s (the 100 ms).
pub const MAX_REACTION_S: f64 = 0.1;
/// Faults are injected this long after the Follow phase begins, s.
pub const INJECT_AFTER_FOLLOW_S: f64 = 1.0;
/// The flight goes on this long after the mission ended (Stopped/Landed), and after the fault
/// was lifted, to watch the vehicle in PX4's hands, s.
pub const OBSERVE_AFTER_DONE_S: f64 = 2.0;

/// One fault of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[non_exhaustive]
pub enum FaultKind {
    /// No fault: the reference flight, for comparison.
    Baseline,
    /// Both directions of the UDP link blackholed for 4 s, then restored.
    LinkCut,
    /// LOCAL_POSITION_NED and ODOMETRY blackholed for 1.5 s (the rest of the telemetry flows).
    OdometryDropout,
    /// The pilot switches PX4 to AUTO_LOITER (hold) in flight.
    PilotTakeover,
    /// The inference heartbeat stops (stall 1 s, dead 2 s in a derived config), then resumes.
    InferenceStall,
    /// NaN, infinite, empty and over-long polylines pushed through `Stack::set_reference`.
    GarbageReference,
    /// A finite reference 1 km away, through a building, with huge jumps; restored after 4 s.
    InfeasibleReference,
    /// The planner loop hangs for 2 s (no step, so no setpoint and no heartbeat).
    HungPlanner,
    /// One spinning thread per core for the whole flight.
    CpuHog,
    /// The autopilot's `time_boot_ms` jumps 5 s back, then 10 s forward, then back to normal.
    ClockJump,
    /// The pty transport: the pty pair (socat) killed for 2 s, then recreated at the same paths.
    PtyReopen,
}

impl FaultKind {
    /// Every case, in the order the suite runs them.
    pub const ALL: [FaultKind; 11] = [
        FaultKind::Baseline,
        FaultKind::LinkCut,
        FaultKind::OdometryDropout,
        FaultKind::PilotTakeover,
        FaultKind::InferenceStall,
        FaultKind::GarbageReference,
        FaultKind::InfeasibleReference,
        FaultKind::HungPlanner,
        FaultKind::CpuHog,
        FaultKind::ClockJump,
        FaultKind::PtyReopen,
    ];

    /// Short stable name (file names, table).
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Baseline => "baseline",
            FaultKind::LinkCut => "link_cut",
            FaultKind::OdometryDropout => "odometry_dropout",
            FaultKind::PilotTakeover => "pilot_takeover",
            FaultKind::InferenceStall => "inference_stall",
            FaultKind::GarbageReference => "garbage_reference",
            FaultKind::InfeasibleReference => "infeasible_reference",
            FaultKind::HungPlanner => "hung_planner",
            FaultKind::CpuHog => "cpu_hog",
            FaultKind::ClockJump => "clock_jump",
            FaultKind::PtyReopen => "pty_reopen",
        }
    }
}

/// How to run the suite.
#[derive(Debug, Clone)]
pub struct FaultOptions {
    /// The deployment file (default `configs/sim.toml`); the inference-stall case derives a copy
    /// with shorter inference timeouts.
    pub config_path: PathBuf,
    /// Seed of the simulated PX4's and the LiDAR's noise.
    pub seed: u64,
    /// Write each case's ULog flight log here as `<case>.ulg` (`None`: no logs, no log check).
    pub log_dir: Option<PathBuf>,
    /// A Python interpreter with pyulog to check the logs with (`None`: not checked).
    pub python: Option<PathBuf>,
    /// Run only these cases (empty: all of [`FaultKind::ALL`]).
    pub only: Vec<FaultKind>,
}

impl Default for FaultOptions {
    fn default() -> Self {
        FaultOptions {
            config_path: realtime::config::configs_dir().join("sim.toml"),
            seed: 1,
            log_dir: None,
            python: None,
            only: Vec::new(),
        }
    }
}

/// What changed in the stack's status, as seen after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// The failsafe mode changed (from, to).
    Failsafe(FailsafeMode, FailsafeMode),
    /// The mission phase changed (from, to).
    Phase(Phase, Phase),
}

/// A status change at a time on the stack's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// The stack's clock at the step that showed it, ns (the flight log's time base).
    pub at_ns: u64,
    /// Simulated time since the start of the flight, s.
    pub t_s: f64,
    /// What changed.
    pub change: Change,
}

/// The outcome of one case.
#[derive(Debug, Clone, Serialize)]
pub struct FaultResult {
    /// Which fault.
    pub kind: FaultKind,
    /// What was injected, in words.
    pub fault: String,
    /// The expected reaction, in words.
    pub expected: String,
    /// Simulated time the fault was injected, s.
    pub injected_at_s: Option<f64>,
    /// Simulated time the fault became detectable (last good input + the table's timeout), s.
    pub detectable_at_s: Option<f64>,
    /// The observed reaction, in words.
    pub reaction: String,
    /// Simulated time of the reaction, s.
    pub reacted_at_s: Option<f64>,
    /// `reacted_at_s - detectable_at_s`, ms.
    pub reaction_time_ms: Option<f64>,
    /// Every check passed.
    pub passed: bool,
    /// The checks that failed, in words (empty when passed).
    pub failures: Vec<String>,
    /// Measured extras (counters, PX4's own reaction, wall-clock step cost).
    pub notes: Vec<String>,
    /// A known bug elsewhere that explains an expected failure (the test lists these).
    pub known_failure: Option<String>,
    /// The flight panicked.
    pub panicked: bool,
    /// Collisions with the world.
    pub collisions: usize,
    /// Largest true speed from the injection to the end, m/s.
    pub max_speed_after_fault_mps: f64,
    /// The scenario succeeded (goal reached in time, no collision).
    pub flight_success: bool,
    /// Final mission phase.
    pub final_phase: String,
    /// Simulated time of the whole run, s.
    pub sim_time_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// Every status change seen during the flight.
    #[serde(skip)]
    pub transitions: Vec<Transition>,
    /// The stack's clock at the last step, ns.
    pub end_ns: u64,
    /// The flight log, when one was written.
    pub flight_log: Option<PathBuf>,
}

/// Runs every case of `opts` (all by default) and returns one result per case. A case whose
/// flight could not be set up is reported as failing with the reason; nothing here panics.
pub fn run_fault_suite(opts: &FaultOptions) -> Vec<FaultResult> {
    let kinds: Vec<FaultKind> = if opts.only.is_empty() {
        FaultKind::ALL.to_vec()
    } else {
        opts.only.clone()
    };
    kinds.into_iter().map(|k| run_fault_case(k, opts)).collect()
}

/// Runs one case; see [`run_fault_suite`].
pub fn run_fault_case(kind: FaultKind, opts: &FaultOptions) -> FaultResult {
    let wall = Instant::now();
    let mut result = match cases::prepare(kind, opts) {
        Ok(prepared) => fly(kind, prepared, opts),
        Err(e) => cases::setup_failure(kind, e),
    };
    result.wall_time_s = wall.elapsed().as_secs_f64();
    if let (Some(python), Some(_)) = (&opts.python, &result.flight_log) {
        log_check::check_into(python, &mut result);
    }
    result.passed = result.failures.is_empty();
    result
}

fn fly(kind: FaultKind, prepared: cases::Prepared, opts: &FaultOptions) -> FaultResult {
    let cases::Prepared {
        scenario,
        sim_options,
        mut hook,
    } = prepared;
    let log = opts
        .log_dir
        .as_ref()
        .map(|d| d.join(format!("{}.ulg", kind.name())));
    let sim_options = SimOptions {
        flight_log: log.clone(),
        ..sim_options
    };
    let flown =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<_, SimError> {
            let mut run = SimRun::new(&scenario, &sim_options)?;
            hook.set_origin(run.stack().status().now_ns, run.stack().tick_period_ns());
            let mut done_at: Option<f64> = None;
            loop {
                if run.done() {
                    let t = run.time_s();
                    let observed = t - *done_at.get_or_insert(t) >= OBSERVE_AFTER_DONE_S;
                    if observed && hook.fault_over(t) {
                        break;
                    }
                }
                if hook.past_cap(run.time_s()) {
                    break;
                }
                run.step(&mut hook)?;
                match hook.take_pty_request() {
                    Some(cases::PtyAction::Close) => {
                        run.close_pty();
                    }
                    Some(cases::PtyAction::Reopen) => {
                        run.reopen_pty()?;
                    }
                    None => {}
                }
            }
            let end_ns = run.stack().status().now_ns;
            let px4_end = cases::Px4End::of(run.px4());
            let (res, trace) = run.finish()?;
            Ok((res, trace, end_ns, px4_end))
        }));
    hook.stop_background();
    match flown {
        Ok(Ok((res, trace, end_ns, px4_end))) => {
            let mut r = cases::evaluate(kind, &hook, &res, &trace, &px4_end);
            r.end_ns = end_ns;
            r.flight_log = log;
            r
        }
        Ok(Err(e)) => cases::setup_failure(kind, format!("flight: {e}")),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "(no message)".into());
            let mut r = cases::setup_failure(kind, format!("panicked: {msg}"));
            r.panicked = true;
            r
        }
    }
}

fn opt_s(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

/// The suite's table (Markdown): fault, injected at, detectable at, reaction, reaction time,
/// outcome with the reasons of a failure; then the notes of each case.
pub fn fault_table(results: &[FaultResult]) -> String {
    let mut s = String::from(
        "| fault | injected at (s) | detectable at (s) | reaction | reaction time (ms) | outcome |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in results {
        let outcome = if r.passed {
            "PASS".to_string()
        } else {
            let known = r
                .known_failure
                .as_ref()
                .map_or(String::new(), |k| format!(" (known: {k})"));
            format!("FAIL: {}{known}", r.failures.join("; "))
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.kind.name(),
            opt_s(r.injected_at_s),
            opt_s(r.detectable_at_s),
            r.reaction,
            r.reaction_time_ms.map_or("-".into(), |v| format!("{v:.0}")),
            outcome
        ));
    }
    s.push('\n');
    for r in results {
        s.push_str(&format!(
            "- {}: {} Expected: {}. Final phase {}, {} collision(s), max |v| after the fault {:.2} m/s, {:.1} s simulated in {:.1} s wall.",
            r.kind.name(),
            r.fault,
            r.expected,
            r.final_phase,
            r.collisions,
            r.max_speed_after_fault_mps,
            r.sim_time_s,
            r.wall_time_s
        ));
        for n in &r.notes {
            s.push_str(&format!(" {n}."));
        }
        s.push('\n');
    }
    s
}

/// The table of the process-level `fly` cases ([`fly_process`]): case, exit status, figure,
/// outcome (the failed checks).
pub fn fly_case_table(results: &[fly_process::FlyCaseResult]) -> String {
    let mut s = String::from(
        "| fly case (real binary, simulated PX4 over UDP) | exit | figure | outcome |\n|---|---|---|---|\n",
    );
    for r in results {
        let outcome = if r.passed {
            "PASS".to_string()
        } else {
            let failed: Vec<&str> = r
                .checks
                .iter()
                .filter(|(_, ok)| !ok)
                .map(|(w, _)| w.as_str())
                .collect();
            format!("FAIL: {}", failed.join("; "))
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r.case.name(),
            r.exit_code.map_or("-".into(), |c| c.to_string()),
            r.figure,
            outcome
        ));
    }
    s.push('\n');
    s
}
