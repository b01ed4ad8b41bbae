//! Judging one flight: the checks of every case and the known bugs behind expected failures.

use super::{describe, setup_failure, FaultHook, Px4End, DROPOUT_S, HANG_S};
use crate::faults::{Change, FaultKind, FaultResult, MAX_REACTION_S};
use crate::px4sim::NavMode;
use crate::sim::{FlightTrace, ScenarioResult};
use realtime::failsafe::FailsafeMode;
use realtime::mission::Phase;

/// The bug behind the link-loss cases whose failsafe ends nominal.
const BUG_LINKLOST_ENGAGING: &str = "realtime/src/stack.rs offboard_state_of: firmware_io::Phase::LinkLost maps to OffboardState::Engaging, so once PX4 is heard again the failsafe de-escalates to nominal (heartbeat ACTIVE) although PX4 left OFFBOARD and the stack no longer streams; the table wants stop_commanding";
/// The bug behind the cases whose mission never stops after OFFBOARD is lost.
const BUG_STOP_FROZEN: &str = "realtime/src/executive/mod.rs, Executive::tick: StopCommanding freezes the mission (the `frozen` guard skips Mission::update), so Follow never turns Stopped after OFFBOARD is lost and the mission never ends";

/// After a link loss with PX4 out of OFFBOARD, the failsafe must end in a mode that does not
/// command (stop_commanding or hold_state); returns the bug when it does not.
fn ends_commanding(h: &FaultHook, fail: &mut Vec<String>) -> Option<&'static str> {
    let mode = h.last.map(|s| s.failsafe).unwrap_or_default();
    if mode.commands_setpoints() {
        fail.push(format!(
            "failsafe ends {} after PX4 was heard again in AUTO_LOITER, not stop_commanding",
            mode.name()
        ));
        Some(BUG_LINKLOST_ENGAGING)
    } else {
        None
    }
}

fn reaction_ms(reacted: Option<f64>, detect: Option<f64>) -> Option<f64> {
    Some((reacted? - detect?) * 1e3)
}

/// Judges one flight.
pub(in crate::faults) fn evaluate(
    kind: FaultKind,
    h: &FaultHook,
    res: &ScenarioResult,
    trace: &FlightTrace,
    px4: &Px4End,
) -> FaultResult {
    let (fault, expected) = describe(kind);
    let mut r = setup_failure(kind, String::new());
    r.failures.clear();
    r.fault = fault.into();
    r.expected = expected.into();
    r.injected_at_s = h.inject_s;
    r.detectable_at_s = h.detect_s;
    r.collisions = res.collisions;
    r.flight_success = res.success;
    r.final_phase = res.final_phase.clone();
    r.sim_time_s = res.sim_time_s;
    r.transitions = h.transitions.clone();
    let inject = h.inject_s.unwrap_or(f64::INFINITY);
    r.max_speed_after_fault_mps = trace
        .t_s
        .iter()
        .zip(&trace.v_enu_mps)
        .filter(|(t, _)| **t + h.tick_s >= inject)
        .map(|(_, v)| v.norm())
        .fold(0.0, f64::max);
    let fail = &mut r.failures;
    if h.inject_s.is_none() && kind != FaultKind::Baseline {
        fail.push("the fault was never injected (Follow never began)".into());
    }
    if res.collisions > 0 {
        fail.push(format!("{} collision(s)", res.collisions));
    }
    let within = |ms: Option<f64>, what: &str, fail: &mut Vec<String>| match ms {
        Some(ms) if (0.0..=MAX_REACTION_S * 1e3).contains(&ms) => {}
        Some(ms) => fail.push(format!(
            "{what} after {ms:.0} ms (limit {:.0} ms)",
            MAX_REACTION_S * 1e3
        )),
        None => fail.push(format!("no {what}")),
    };
    let need_success = |fail: &mut Vec<String>| {
        if !res.success {
            fail.push(format!("flight failed: {}", res.failure));
        }
    };
    let no_setpoints_after = |fail: &mut Vec<String>| {
        if let Some(n) = h.rx_setpoints_at_reaction {
            if px4.rx_setpoints > n {
                fail.push(format!(
                    "PX4 received {} setpoint(s) after the stack stopped commanding",
                    px4.rx_setpoints - n
                ));
            }
        }
    };
    let c = h.last.map(|s| s.counters).unwrap_or_default();
    r.notes.push(format!(
        "replans {} (failed {}, deadline misses {}), references taken {}",
        c.replans, c.replans_failed, c.deadline_misses, c.references
    ));
    let changes: Vec<String> = h
        .transitions
        .iter()
        .filter(|tr| tr.t_s + h.tick_s >= inject)
        .map(|tr| match tr.change {
            Change::Failsafe(a, b) => format!("{}->{} {:.2} s", a.name(), b.name(), tr.t_s),
            Change::Phase(a, b) => format!("phase {}->{} {:.2} s", a.name(), b.name(), tr.t_s),
        })
        .collect();
    if !changes.is_empty() {
        r.notes
            .push(format!("after the fault: {}", changes.join(", ")));
    }
    match kind {
        FaultKind::Baseline | FaultKind::CpuHog => {
            r.reaction = "keeps flying".into();
            need_success(fail);
            let worst = h.worst_mode_after(0.0);
            if worst > FailsafeMode::HoverAtReferenceEnd {
                fail.push(format!("failsafe {} entered", worst.name()));
            }
            r.notes.push(format!(
                "wall-clock: {} of {} sim steps took longer than the {:.0} ms replan budget, slowest step {:.1} ms",
                h.wall_over_budget,
                h.steps,
                h.replan_budget_s * 1e3,
                h.wall_max_s * 1e3
            ));
        }
        FaultKind::LinkCut => {
            r.reacted_at_s = h.first_change_to(FailsafeMode::HoldState, inject);
            r.reaction_time_ms = reaction_ms(r.reacted_at_s, h.detect_s);
            r.reaction = "hold_state".into();
            within(r.reaction_time_ms, "hold_state", fail);
            let stopped = h.transitions.iter().find_map(|tr| match tr.change {
                Change::Phase(_, Phase::Stopped) if tr.t_s >= inject => Some(tr.t_s),
                _ => None,
            });
            if let (Some(t), Some(d)) = (stopped, h.detect2_s) {
                r.notes.push(format!(
                    "the OFFBOARD machine declared link loss (no heartbeat for link_loss_timeout_s) and the mission stopped at {t:.2} s, {:.0} ms after the last heartbeat + the timeout",
                    (t - d) * 1e3
                ));
            }
            match px4.last_failsafe_s {
                Some(t) if px4.failsafe_count > 0 => r.notes.push(format!(
                    "PX4 offboard-loss hold at {t:.2} s ({:.0} ms after the cut)",
                    (t - inject) * 1e3
                )),
                _ => fail.push("PX4's offboard-loss failsafe never triggered".into()),
            }
            if px4.mode != NavMode::AutoLoiter {
                fail.push(format!("PX4 ends in {:?}, not AUTO_LOITER", px4.mode));
            }
            if res.final_phase != Phase::Stopped.name() {
                fail.push(format!("mission ends {}, not stopped", res.final_phase));
            }
            if let Some(bug) = ends_commanding(h, fail) {
                r.known_failure = Some(bug.into());
            }
            no_setpoints_after(fail);
        }
        FaultKind::OdometryDropout => {
            r.reacted_at_s = h.first_change_to(FailsafeMode::BrakeAndHold, inject);
            r.reaction_time_ms = reaction_ms(r.reacted_at_s, h.detect_s);
            r.reaction = "brake_and_hold".into();
            within(r.reaction_time_ms, "brake_and_hold", fail);
            if let Some(t) = h.first_change_to(FailsafeMode::Nominal, inject) {
                r.notes.push(format!(
                    "back to nominal {:.2} s after the restore",
                    t - inject - DROPOUT_S
                ));
            }
            need_success(fail);
        }
        FaultKind::PilotTakeover => {
            r.reacted_at_s = h.first_change_to(FailsafeMode::StopCommanding, inject);
            r.reaction_time_ms = reaction_ms(r.reacted_at_s, h.detect_s);
            r.reaction = "stop_commanding".into();
            within(r.reaction_time_ms, "stop_commanding", fail);
            if res.final_phase != Phase::Stopped.name() {
                fail.push(format!("mission ends {}, not stopped", res.final_phase));
                r.known_failure = Some(BUG_STOP_FROZEN.into());
            }
            no_setpoints_after(fail);
        }
        FaultKind::InferenceStall => {
            let keep = h.first_change_to(FailsafeMode::KeepLastReference, inject);
            let hold = h.first_change_to(FailsafeMode::Hold, inject);
            let keep_ms = reaction_ms(keep, h.detect_s);
            let hold_ms = reaction_ms(hold, h.detect2_s);
            within(keep_ms, "keep_last_reference", fail);
            within(hold_ms, "hold", fail);
            r.reacted_at_s = keep;
            r.reaction_time_ms = keep_ms;
            r.reaction = format!(
                "keep_last_reference, then hold {}",
                hold_ms.map_or("never".into(), |ms| format!(
                    "{ms:.0} ms after inference_dead_s"
                ))
            );
            need_success(fail);
        }
        FaultKind::GarbageReference => {
            r.reaction = format!("{}/{} refused", h.garbage_refused, h.garbage_tried);
            if h.garbage_refused != h.garbage_tried || h.garbage_tried == 0 {
                fail.push(format!(
                    "only {} of {} garbage polylines refused",
                    h.garbage_refused, h.garbage_tried
                ));
            }
            // the scenario's own reference is the only one ever taken in
            if c.references != 1 || h.references_before != Some(1) {
                fail.push(format!(
                    "references taken in: {} (before the fault {:?}), want 1",
                    c.references, h.references_before
                ));
            }
            let worst = h.worst_mode_after(inject);
            if worst > FailsafeMode::HoverAtReferenceEnd {
                fail.push(format!("failsafe {} entered", worst.name()));
            }
            need_success(fail);
        }
        FaultKind::InfeasibleReference => {
            r.reaction = format!(
                "worst failsafe {}, {} replan(s) failed, {} reference(s) fenced",
                h.worst_mode_after(inject).name(),
                c.replans_failed,
                c.references_fenced
            );
            let limit = h.v_max_mps * 1.1;
            if r.max_speed_after_fault_mps > limit {
                fail.push(format!(
                    "|v| {:.2} m/s over v_max + 10 % ({limit:.2} m/s)",
                    r.max_speed_after_fault_mps
                ));
            }
            need_success(fail);
        }
        FaultKind::HungPlanner => {
            r.reacted_at_s = px4.last_failsafe_s.filter(|_| px4.failsafe_count > 0);
            r.reaction_time_ms = reaction_ms(r.reacted_at_s, h.detect_s);
            r.reaction = "PX4 offboard-loss hold".into();
            within(r.reaction_time_ms, "PX4 offboard-loss hold", fail);
            match h.first_change_to(FailsafeMode::StopCommanding, inject) {
                Some(t) => r.notes.push(format!(
                    "the resumed stack entered stop_commanding {:.0} ms after it resumed",
                    (t - inject - HANG_S) * 1e3
                )),
                None => fail.push("the resumed stack never entered stop_commanding".into()),
            }
            if px4.mode != NavMode::AutoLoiter {
                fail.push(format!("PX4 ends in {:?}, not AUTO_LOITER", px4.mode));
            }
            if res.final_phase != Phase::Stopped.name() {
                fail.push(format!("mission ends {}, not stopped", res.final_phase));
                r.known_failure = Some(BUG_STOP_FROZEN.into());
            }
            no_setpoints_after(fail);
        }
        FaultKind::PtyReopen => {
            r.reacted_at_s = h.first_change_to(FailsafeMode::BrakeAndHold, inject);
            r.reaction_time_ms = reaction_ms(r.reacted_at_s, h.detect_s);
            r.reaction = "brake_and_hold".into();
            within(r.reaction_time_ms, "brake_and_hold", fail);
            match (h.pty_reopened_s, h.heard_again_s) {
                (Some(o), Some(t)) => {
                    r.notes.push(format!(
                        "the stack heard PX4 again {:.0} ms after the pair was recreated",
                        (t - o) * 1e3
                    ));
                    if t - o > 0.5 {
                        fail.push(format!(
                            "the stack took {:.0} ms to reopen its device (limit 500 ms)",
                            (t - o) * 1e3
                        ));
                    }
                }
                _ => fail.push("the stack never heard PX4 again after the pty came back".into()),
            }
            if px4.failsafe_count == 0 {
                fail.push("PX4's offboard-loss failsafe never triggered".into());
            }
            if let Some(bug) = ends_commanding(h, fail) {
                r.known_failure = Some(bug.into());
            }
            if res.final_phase != Phase::Stopped.name() {
                fail.push(format!("mission ends {}, not stopped", res.final_phase));
                r.known_failure = Some(BUG_STOP_FROZEN.into());
            }
            no_setpoints_after(fail);
        }
        FaultKind::ClockJump => {
            let worst = h.worst_mode_after(inject);
            r.reaction = format!("states accepted, worst failsafe {}", worst.name());
            if worst > FailsafeMode::HoverAtReferenceEnd {
                fail.push(format!("failsafe {} entered", worst.name()));
            }
            need_success(fail);
        }
    }
    r
}
