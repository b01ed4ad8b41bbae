//! The cases: the scenario, the injecting hook, and the judgement of each flight.

use super::{Change, FaultKind, FaultOptions, FaultResult, Transition, INJECT_AFTER_FOLLOW_S};
use crate::px4sim::{NavMode, SimPx4Link};
use crate::scenario::Scenario;
use crate::sim::{SimHooks, SimOptions, SimTransport, StepControl};
use nalgebra::Vector3;
use realtime::config::Config;
use realtime::failsafe::FailsafeMode;
use realtime::mission::Phase;
use realtime::stack::{snapshot_of, Stack, StackStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

mod judge;
pub(super) use judge::evaluate;

const SCENARIO_TOML: &str = r#"
name = "fault_corridor"
category = "Pass"
instruction = "Fly through the gap between the two buildings."
description = "fault-injection suite: a 10 m corridor through a 2.8 m gap"

[start]
p_enu_m = [0.0, 0.0, 0.0]
yaw_deg = 0.0
takeoff_alt_m = 2.0

[imagination]
source = "polyline"
points_enu_m = [[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [2.0, 0.0, 2.0], [3.0, 0.0, 2.0], [4.0, 0.0, 2.0], [5.0, 0.0, 2.0], [6.0, 0.0, 2.0], [7.0, 0.0, 2.0], [8.0, 0.0, 2.0], [9.0, 0.0, 2.0], [10.0, 0.0, 2.0]]

[[obstacles]]
type = "box"
min_enu_m = [6.0, -6.0, 0.0]
max_enu_m = [8.0, -1.4, 6.0]

[[obstacles]]
type = "box"
min_enu_m = [6.0, 1.4, 0.0]
max_enu_m = [8.0, 6.0, 6.0]

[success]
radius_m = 1.0
max_time_s = 30.0
"#;

/// The suite's scenario: take off to 2 m, fly 10 m east through a 2.8 m gap between two
/// buildings (x 6..8 m), land. Built in, so the suite does not depend on `scenarios/`.
///
/// # Errors
/// Never in practice (the text is fixed); the parser's message otherwise.
pub fn fault_scenario() -> Result<Scenario, String> {
    Scenario::from_toml_str(SCENARIO_TOML, "hil::faults::fault_scenario").map_err(|e| e.to_string())
}

/// Inference timeouts of the stall case's derived config, s.
const STALL_TIMEOUT_S: f64 = 1.0;
const INFERENCE_DEAD_S: f64 = 2.0;
/// How long the link cut, the odometry dropout and the planner hang last, s.
const LINK_CUT_S: f64 = 4.0;
const DROPOUT_S: f64 = 1.5;
const HANG_S: f64 = 2.0;
/// The inference heartbeat resumes this long after Hold was entered, s.
const STALL_RESUME_AFTER_HOLD_S: f64 = 1.0;
/// The infeasible reference is replaced by the scenario's after this long, s.
const INFEASIBLE_FOR_S: f64 = 4.0;
/// How long the pty pair stays closed, s.
const PTY_CLOSED_S: f64 = 2.0;
/// Cases whose mission must stop are flown at most this long after the injection, s.
const STOP_CASE_CAP_S: f64 = 8.0;

pub(super) struct Prepared {
    pub scenario: Scenario,
    pub sim_options: SimOptions,
    pub hook: FaultHook,
}

/// Sets a case up: scenario, options (a derived config for the stall case), hook.
pub(super) fn prepare(kind: FaultKind, opts: &FaultOptions) -> Result<Prepared, String> {
    let scenario = fault_scenario()?;
    let mut config_path = opts.config_path.clone();
    if kind == FaultKind::InferenceStall {
        config_path = derived_config(&opts.config_path)?;
    }
    let cfg = Config::load(&config_path).map_err(|e| e.to_string())?;
    let sim_options = SimOptions {
        config_path,
        seed: opts.seed,
        extra_time_s: 20.0,
        watch_inference: kind == FaultKind::InferenceStall,
        transport: if kind == FaultKind::PtyReopen {
            SimTransport::Pty
        } else {
            SimTransport::Udp
        },
        ..SimOptions::default()
    };
    let reference: Vec<Vector3<f64>> = crate::scenario::imagined_polyline(&scenario)
        .unwrap_or_default()
        .iter()
        .map(|p| p - scenario.start_enu_m())
        .collect();
    Ok(Prepared {
        scenario,
        sim_options,
        hook: FaultHook::new(kind, &cfg, reference),
    })
}

/// A copy of the deployment file with `inference.stall_timeout_s` and
/// `failsafe.inference_dead_s` shortened, in the temp dir.
fn derived_config(base: &std::path::Path) -> Result<std::path::PathBuf, String> {
    let text = std::fs::read_to_string(base).map_err(|e| format!("{}: {e}", base.display()))?;
    let mut doc: toml::Table = text
        .parse()
        .map_err(|e| format!("{}: {e}", base.display()))?;
    let mut set = |table: &str, key: &str, v: f64| -> Result<(), String> {
        doc.get_mut(table)
            .and_then(|t| t.as_table_mut())
            .ok_or_else(|| format!("{}: no [{table}] table", base.display()))?
            .insert(key.into(), toml::Value::Float(v));
        Ok(())
    };
    set("inference", "stall_timeout_s", STALL_TIMEOUT_S)?;
    set("failsafe", "inference_dead_s", INFERENCE_DEAD_S)?;
    let dir = std::env::temp_dir().join(format!("imagineuav-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join("sim_inference_stall.toml");
    std::fs::write(&path, doc.to_string()).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// A result for a case whose flight never ran.
pub(super) fn setup_failure(kind: FaultKind, why: String) -> FaultResult {
    FaultResult {
        kind,
        fault: describe(kind).0.into(),
        expected: describe(kind).1.into(),
        injected_at_s: None,
        detectable_at_s: None,
        reaction: "-".into(),
        reacted_at_s: None,
        reaction_time_ms: None,
        passed: false,
        failures: vec![why],
        notes: Vec::new(),
        known_failure: None,
        panicked: false,
        collisions: 0,
        max_speed_after_fault_mps: 0.0,
        flight_success: false,
        final_phase: "-".into(),
        sim_time_s: 0.0,
        wall_time_s: 0.0,
        transitions: Vec::new(),
        end_ns: 0,
        flight_log: None,
    }
}

fn describe(kind: FaultKind) -> (&'static str, &'static str) {
    match kind {
        FaultKind::Baseline => ("No fault.", "the flight succeeds without a failsafe above hover_at_reference_end"),
        FaultKind::LinkCut => ("Both directions of the UDP link blackholed for 4 s, then restored.",
            "PX4 holds (AUTO_LOITER) 1 s after the last setpoint (COM_OF_LOSS_T); the stack enters hold_state once nothing was heard for link_loss_timeout_s, sends nothing after the restore, the mission stops"),
        FaultKind::OdometryDropout => ("LOCAL_POSITION_NED and ODOMETRY blackholed for 1.5 s, heartbeat and attitude still flowing.",
            "brake_and_hold once the last state is older than odometry_stale_s, recovery to nominal after the restore, the flight completes"),
        FaultKind::PilotTakeover => ("The pilot switches PX4 to AUTO_LOITER (hold) in flight.",
            "stop_commanding and the mission Stopped at the first heartbeat showing the mode; no setpoint afterwards"),
        FaultKind::InferenceStall => ("The inference heartbeat stops (derived config: stall 1 s, dead 2 s), resumes 1 s after Hold.",
            "keep_last_reference after stall_timeout_s, hold after inference_dead_s, recovery and a completed flight after it resumes"),
        FaultKind::GarbageReference => ("NaN, infinite, empty and 129-point polylines pushed through Stack::set_reference.",
            "every one refused with an error, no reference taken in, the flight completes on the old reference"),
        FaultKind::InfeasibleReference => ("A finite reference 1 km away through a building with 2 km jumps, replaced by the scenario's after 4 s.",
            "refused by the references' geofence (sim.toml: 15 m / 60 m; without one the planner refuses every trajectory along it); no collision, |v| within v_max (+10 %), the flight completes after the good reference returns"),
        FaultKind::HungPlanner => ("The planner loop does not run for 2 s: no setpoint, no heartbeat.",
            "PX4's offboard-loss failsafe (COM_OF_LOSS_T = 1 s) holds the vehicle; the resumed stack sees the mode, enters stop_commanding and stops"),
        FaultKind::CpuHog => ("One spinning thread per core for the whole flight.",
            "the flight completes; deadline misses counted"),
        FaultKind::PtyReopen => ("The pty transport: the socat pty pair killed for 2 s (both ends vanish), then recreated at the same paths; the simulated PX4 reopens its end.",
            "brake_and_hold once the last state is older than odometry_stale_s; PX4's offboard-loss hold after COM_OF_LOSS_T; the stack reopens its device by itself and hears PX4 again, then stop_commanding (PX4 left OFFBOARD)"),
        FaultKind::ClockJump => ("The autopilot's time_boot_ms jumps 5 s back, then 10 s forward, then back to normal, 1 s apart.",
            "no panic, states still accepted (staleness is judged on the receive time), no failsafe, the flight completes"),
    }
}

/// What the simulated PX4 says at the end.
pub(super) struct Px4End {
    mode: NavMode,
    failsafe_count: u32,
    last_failsafe_s: Option<f64>,
    rx_setpoints: u64,
}

impl Px4End {
    pub(super) fn of(px4: &SimPx4Link) -> Px4End {
        let v = px4.core().vehicle();
        Px4End {
            mode: v.mode(),
            failsafe_count: v.failsafe_count(),
            last_failsafe_s: v.last_failsafe_s(),
            rx_setpoints: px4.core().stats().rx_setpoints,
        }
    }
}

/// The hook of every case: injects the fault and records what the stack did.
pub(super) struct FaultHook {
    kind: FaultKind,
    origin_ns: u64,
    tick_s: f64,
    link_loss_s: f64,
    odometry_stale_s: f64,
    of_loss_s: f64,
    v_max_mps: f64,
    replan_budget_s: f64,
    reference: Vec<Vector3<f64>>,
    follow_start_s: Option<f64>,
    inject_s: Option<f64>,
    detect_s: Option<f64>,
    detect2_s: Option<f64>,
    hold_seen_s: Option<f64>,
    resumed: bool,
    garbage_tried: u32,
    garbage_refused: u32,
    references_before: Option<u64>,
    px4_rx_setpoints: u64,
    reaction_seen: bool,
    rx_setpoints_at_reaction: Option<u64>,
    last: Option<StackStatus>,
    pub(super) transitions: Vec<Transition>,
    hog: Option<(Arc<AtomicBool>, Vec<JoinHandle<()>>)>,
    step_wall: Option<Instant>,
    wall_over_budget: u64,
    wall_max_s: f64,
    steps: u64,
    pty_request: Option<PtyAction>,
    pty_reopened_s: Option<f64>,
    heard_again_s: Option<f64>,
}

/// What the runner must do to the pty pair after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum PtyAction {
    /// Kill it.
    Close,
    /// Recreate it.
    Reopen,
}

impl FaultHook {
    fn new(kind: FaultKind, cfg: &Config, reference: Vec<Vector3<f64>>) -> FaultHook {
        FaultHook {
            kind,
            origin_ns: 0,
            tick_s: 0.01,
            link_loss_s: cfg.link.link_loss_timeout_s,
            odometry_stale_s: cfg.failsafe.odometry_stale_s,
            of_loss_s: crate::px4sim::commander::CommanderParams::default().of_loss_t_s,
            v_max_mps: cfg.planner.v_max_mps,
            replan_budget_s: cfg.loop_.replan_budget_ms * 1e-3,
            reference,
            follow_start_s: None,
            inject_s: None,
            detect_s: None,
            detect2_s: None,
            hold_seen_s: None,
            resumed: false,
            garbage_tried: 0,
            garbage_refused: 0,
            references_before: None,
            px4_rx_setpoints: 0,
            reaction_seen: false,
            rx_setpoints_at_reaction: None,
            last: None,
            transitions: Vec::new(),
            hog: None,
            step_wall: None,
            wall_over_budget: 0,
            wall_max_s: 0.0,
            steps: 0,
            pty_request: None,
            pty_reopened_s: None,
            heard_again_s: None,
        }
    }

    pub(super) fn take_pty_request(&mut self) -> Option<PtyAction> {
        self.pty_request.take()
    }

    pub(super) fn set_origin(&mut self, origin_ns: u64, tick_ns: u64) {
        self.origin_ns = origin_ns;
        self.tick_s = tick_ns as f64 * 1e-9;
        if self.kind == FaultKind::CpuHog {
            let stop = Arc::new(AtomicBool::new(false));
            let n = std::thread::available_parallelism().map_or(2, |n| n.get());
            let threads = (0..n)
                .filter_map(|_| {
                    let stop = stop.clone();
                    std::thread::Builder::new()
                        .name("fault-cpu-hog".into())
                        .spawn(move || {
                            let mut x = 0u64;
                            while !stop.load(Ordering::Relaxed) {
                                x = std::hint::black_box(
                                    x.wrapping_mul(6364136223846793005).wrapping_add(1),
                                );
                            }
                        })
                        .ok()
                })
                .collect();
            self.hog = Some((stop, threads));
        }
    }

    pub(super) fn stop_background(&mut self) {
        if let Some((stop, threads)) = self.hog.take() {
            stop.store(true, Ordering::Relaxed);
            for t in threads {
                let _ = t.join();
            }
        }
    }

    /// Whether the flight has run long enough after the fault for its case: the cases whose
    /// mission should stop are cut `STOP_CASE_CAP_S` after the injection even if it did not.
    pub(super) fn past_cap(&self, t_s: f64) -> bool {
        let stops = matches!(
            self.kind,
            FaultKind::LinkCut
                | FaultKind::PilotTakeover
                | FaultKind::HungPlanner
                | FaultKind::PtyReopen
        );
        stops && self.inject_s.is_some_and(|i| t_s > i + STOP_CASE_CAP_S)
    }

    /// Whether the fault has been lifted for [`super::OBSERVE_AFTER_DONE_S`] (true when it was
    /// never injected).
    pub(super) fn fault_over(&self, t_s: f64) -> bool {
        let lasts_s = match self.kind {
            FaultKind::LinkCut => LINK_CUT_S,
            FaultKind::OdometryDropout => DROPOUT_S,
            FaultKind::HungPlanner => HANG_S,
            FaultKind::InfeasibleReference => INFEASIBLE_FOR_S,
            FaultKind::ClockJump => 2.0,
            FaultKind::PtyReopen => PTY_CLOSED_S,
            _ => 0.0,
        };
        self.inject_s
            .is_none_or(|i| t_s >= i + lasts_s + super::OBSERVE_AFTER_DONE_S)
    }

    fn s_of(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.origin_ns) as f64 * 1e-9
    }

    fn ns_of(&self, s: f64) -> u64 {
        self.origin_ns + (s.max(0.0) * 1e9).round() as u64
    }

    /// The simulated time of the step about to run, s.
    fn step_s(&self, t_s: f64) -> f64 {
        t_s + self.tick_s
    }

    fn first_change_to(&self, mode: FailsafeMode, after_s: f64) -> Option<f64> {
        self.transitions.iter().find_map(|tr| match tr.change {
            Change::Failsafe(_, to) if to == mode && tr.t_s >= after_s => Some(tr.t_s),
            _ => None,
        })
    }

    fn worst_mode_after(&self, after_s: f64) -> FailsafeMode {
        self.transitions
            .iter()
            .filter(|tr| tr.t_s >= after_s)
            .filter_map(|tr| match tr.change {
                Change::Failsafe(_, to) => Some(to),
                Change::Phase(..) => None,
            })
            .max()
            .unwrap_or_default()
    }
}

impl SimHooks for FaultHook {
    fn before_step(
        &mut self,
        t_s: f64,
        ctl: &mut StepControl,
        px4: &mut SimPx4Link,
        stack: &mut Stack,
    ) {
        self.step_wall = Some(Instant::now());
        self.px4_rx_setpoints = px4.core().stats().rx_setpoints;
        if self.reaction_seen && self.rx_setpoints_at_reaction.is_none() {
            self.rx_setpoints_at_reaction = Some(self.px4_rx_setpoints);
        }
        let now_s = self.step_s(t_s);
        let now_ns = self.ns_of(now_s);
        if self.kind == FaultKind::InferenceStall {
            // the inference worker's heartbeat: alive until the fault, again once resumed
            if self.inject_s.is_none() || self.resumed {
                stack.inference_heartbeat().store(now_ns, Ordering::Release);
            }
        }
        let Some(f0) = self.follow_start_s.map(|f| f + INJECT_AFTER_FOLLOW_S) else {
            return;
        };
        if now_s < f0 {
            return;
        }
        let first = self.inject_s.is_none();
        if first {
            self.inject_s = Some(now_s);
        }
        let since = now_s - self.inject_s.unwrap_or(now_s);
        let vstate = *stack.vehicle_state();
        match self.kind {
            FaultKind::Baseline => {}
            FaultKind::LinkCut => {
                if since < LINK_CUT_S {
                    if first {
                        self.detect_s = vstate.last_rx_ns.map(|t| self.s_of(t) + self.link_loss_s);
                        self.detect2_s = vstate
                            .heartbeat
                            .rx_ns
                            .map(|t| self.s_of(t) + self.link_loss_s);
                    }
                    ctl.px4_to_stack = false;
                    ctl.stack_to_px4 = false;
                }
            }
            FaultKind::OdometryDropout => {
                if since < DROPOUT_S {
                    if first {
                        self.detect_s = snapshot_of(&vstate)
                            .map(|s| self.s_of(s.stamp_ns) + self.odometry_stale_s);
                    }
                    ctl.position_telemetry = false;
                }
            }
            FaultKind::PilotTakeover => {
                if first {
                    let t = px4.core().time_s();
                    px4.core_mut().vehicle_mut().command_set_mode(4, 3, t);
                }
                let hb = vstate.heartbeat;
                if self.detect_s.is_none()
                    && hb.mode != firmware_io::Px4Mode::Offboard
                    && hb
                        .rx_ns
                        .is_some_and(|t| self.s_of(t) >= now_s - self.tick_s)
                {
                    self.detect_s = hb.rx_ns.map(|t| self.s_of(t));
                }
            }
            FaultKind::InferenceStall => {
                if first {
                    let beat = stack.inference_heartbeat().load(Ordering::Acquire);
                    self.detect_s = Some(self.s_of(beat) + STALL_TIMEOUT_S);
                    self.detect2_s = Some(self.s_of(beat) + INFERENCE_DEAD_S);
                }
                if let Some(h) = self.hold_seen_s {
                    if now_s >= h + STALL_RESUME_AFTER_HOLD_S {
                        self.resumed = true;
                    }
                }
            }
            FaultKind::GarbageReference => {
                if first {
                    self.references_before = self.last.map(|s| s.counters.references);
                    let p = snapshot_of(&vstate).map_or(Vector3::zeros(), |s| s.p_enu_m);
                    let too_long = vec![p; realtime::reference::MAX_REFERENCE_POINTS + 1];
                    let garbage: [&[Vector3<f64>]; 5] = [
                        &[Vector3::new(f64::NAN, 0.0, 2.0)],
                        &[p, Vector3::new(f64::INFINITY, 0.0, 2.0)],
                        &[],
                        &too_long,
                        &[p, Vector3::new(3.0, f64::NEG_INFINITY, f64::NAN)],
                    ];
                    for g in garbage {
                        self.garbage_tried += 1;
                        if stack.set_reference(g).is_err() {
                            self.garbage_refused += 1;
                        }
                    }
                }
            }
            FaultKind::InfeasibleReference => {
                if first {
                    let p = snapshot_of(&vstate).map_or(Vector3::zeros(), |s| s.p_enu_m);
                    let bad = [
                        p,
                        Vector3::new(1000.0, 500.0, 2.0),
                        Vector3::new(-1000.0, 500.0, 2.0),
                        Vector3::new(1000.0, 500.0, 80.0),
                    ];
                    let _ = stack.set_reference(&bad);
                } else if !self.resumed && since >= INFEASIBLE_FOR_S {
                    self.resumed = true;
                    let _ = stack.set_reference(&self.reference);
                }
            }
            FaultKind::HungPlanner => {
                if since < HANG_S {
                    if first {
                        self.detect_s = px4
                            .core()
                            .vehicle()
                            .last_setpoint_s()
                            .map(|t| t + self.of_loss_s);
                    }
                    ctl.run_stack = false;
                }
            }
            FaultKind::CpuHog => {}
            FaultKind::PtyReopen => {
                if first {
                    self.detect_s =
                        snapshot_of(&vstate).map(|s| self.s_of(s.stamp_ns) + self.odometry_stale_s);
                    self.pty_request = Some(PtyAction::Close);
                }
                if self.pty_reopened_s.is_none() {
                    // nothing can cross a pulled cable (and writing to it would fail)
                    ctl.px4_to_stack = false;
                    ctl.stack_to_px4 = false;
                    if since >= PTY_CLOSED_S {
                        self.pty_request = Some(PtyAction::Reopen);
                        self.pty_reopened_s = Some(now_s);
                    }
                } else if self.heard_again_s.is_none() {
                    let reopened_ns = self.ns_of(self.pty_reopened_s.unwrap_or(now_s));
                    if vstate.last_rx_ns.is_some_and(|t| t > reopened_ns) {
                        self.heard_again_s = vstate.last_rx_ns.map(|t| self.s_of(t));
                    }
                }
            }
            FaultKind::ClockJump => {
                let offset_ms = if since < 1.0 {
                    -5000
                } else if since < 2.0 {
                    10_000
                } else {
                    0
                };
                px4.core_mut().set_time_boot_offset_ms(offset_ms);
            }
        }
    }

    fn after_step(&mut self, _t_s: f64, status: &StackStatus) {
        if let Some(w) = self.step_wall.take() {
            let dt = w.elapsed().as_secs_f64();
            self.wall_max_s = self.wall_max_s.max(dt);
            if dt > self.replan_budget_s {
                self.wall_over_budget += 1;
            }
            self.steps += 1;
        }
        let t = self.s_of(status.now_ns);
        if let Some(prev) = self.last {
            if prev.failsafe != status.failsafe {
                self.transitions.push(Transition {
                    at_ns: status.now_ns,
                    t_s: t,
                    change: Change::Failsafe(prev.failsafe, status.failsafe),
                });
            }
            if prev.phase != status.phase {
                self.transitions.push(Transition {
                    at_ns: status.now_ns,
                    t_s: t,
                    change: Change::Phase(prev.phase, status.phase),
                });
            }
        }
        if status.phase == Phase::Follow && self.follow_start_s.is_none() {
            self.follow_start_s = Some(t);
        }
        if self.kind == FaultKind::InferenceStall
            && status.failsafe == FailsafeMode::Hold
            && self.hold_seen_s.is_none()
        {
            self.hold_seen_s = Some(t);
        }
        if self.inject_s.is_some() && !self.reaction_seen {
            self.reaction_seen = match self.kind {
                FaultKind::LinkCut => status.failsafe == FailsafeMode::HoldState,
                FaultKind::PilotTakeover | FaultKind::HungPlanner | FaultKind::PtyReopen => {
                    status.failsafe == FailsafeMode::StopCommanding
                }
                _ => false,
            };
        }
        self.last = Some(*status);
    }
}
