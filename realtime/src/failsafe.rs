//! The failsafe state machine: a pure function of time and inputs.
//!
//! ## Overview
//! Every tick the executive fills a [`FailsafeInputs`] (times from the injected clock) and calls
//! [`Failsafe::step`] (or the pure [`evaluate`]); the returned [`FailsafeDecision`] says which
//! [`FailsafeMode`] to fly, whether to send setpoints, and carries a [`FailsafeEvent`] when the
//! mode changed (for the flight log and the operator). No clock is read here, nothing allocates,
//! the same inputs give the same outputs. The table is also in `docs/failsafe.md`.
//!
//! ## Conditions, from the highest priority down
//! | # | condition (checked at `now_ns`) | mode | action | commanding |
//! | --- | --- | --- | --- | --- |
//! | 1 | link lost: nothing heard from PX4 for `link_loss_ns` (or never) | `HoldState` | freeze the active trajectory and the executive's state; PX4 runs its own link-loss failsafe | no |
//! | 2 | OFFBOARD lost: PX4 left OFFBOARD after we had it | `StopCommanding` | stop the setpoint stream, report; never fight the pilot or PX4 | no |
//! | 3 | odometry stale: no vehicle state for `odometry_stale_ns` (or never) | `BrakeAndHold` | brake to zero velocity from the last known state and hold that position | yes |
//! | 4 | planner failed: status `Failed`, or no successful replan for `planner_stale_ns` | `BrakeTrajectory` | replace the active trajectory by a braking trajectory (decelerate at `a_max`), then hold its end | yes |
//! | 5 | inference dead: no heartbeat for `inference_dead_ns` | `Hold` | hold the current position | yes |
//! | 6 | reference missing, exhausted, or older than `reference_stale_ns` | `HoverAtReferenceEnd` | fly to the end of the reference (or stay, if none) and hover there | yes |
//! | 7 | inference stalled: no heartbeat for `inference_stall_ns` | `KeepLastReference` | keep flying the last valid reference (grace period), warn | yes |
//! | – | none of the above | `Nominal` | fly the planned trajectory | yes |
//!
//! A planner that misses its budget (`BudgetMissed`) is not a failure by itself: the previous
//! trajectory stays in force; only when no replan has succeeded for `planner_stale_ns` does row 4
//! apply.
//!
//! ## Priorities and recovery (hysteresis)
//! - When several conditions hold, the highest row wins.
//! - A more severe mode is entered at once.
//! - A less severe mode (including `Nominal`) is entered only once the current mode's condition —
//!   and every condition more severe than the target — has been clear without interruption for
//!   `recovery_ns`. A condition that comes back during that time restarts the wait.
//! - `StopCommanding` ends only when PX4 reports OFFBOARD active again (an operator or a script
//!   re-engaged it), then after `recovery_ns` like every other mode.

use crate::config::Config;
use firmware_io::time::s_to_ns;

/// Thresholds of the failsafe machine, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FailsafeConfig {
    /// Link lost after this long without a message from PX4.
    pub link_loss_ns: u64,
    /// Odometry stale after this long without a vehicle state.
    pub odometry_stale_ns: u64,
    /// Planner failed when no replan succeeded for this long (budget misses included).
    pub planner_stale_ns: u64,
    /// Reference stale when older than this.
    pub reference_stale_ns: u64,
    /// Inference stalled (grace period begins) after this long without a heartbeat.
    pub inference_stall_ns: u64,
    /// Inference dead (hold) after this long without a heartbeat.
    pub inference_dead_ns: u64,
    /// A condition must stay clear this long before a less severe mode is entered.
    pub recovery_ns: u64,
}

/// Default of [`FailsafeConfig::planner_stale_ns`] (not in the deployment file): 0.5 s.
pub const DEFAULT_PLANNER_STALE_NS: u64 = 500_000_000;
/// Default of [`FailsafeConfig::recovery_ns`] (not in the deployment file): 1.0 s.
pub const DEFAULT_RECOVERY_NS: u64 = 1_000_000_000;

impl FailsafeConfig {
    /// Thresholds from a validated deployment config: `link.link_loss_timeout_s`,
    /// `failsafe.odometry_stale_s`, `failsafe.reference_stale_s`, `inference.stall_timeout_s`,
    /// `failsafe.inference_dead_s`; [`DEFAULT_PLANNER_STALE_NS`] and [`DEFAULT_RECOVERY_NS`].
    pub fn from_config(c: &Config) -> Self {
        FailsafeConfig {
            link_loss_ns: s_to_ns(c.link.link_loss_timeout_s),
            odometry_stale_ns: s_to_ns(c.failsafe.odometry_stale_s),
            planner_stale_ns: DEFAULT_PLANNER_STALE_NS,
            reference_stale_ns: s_to_ns(c.failsafe.reference_stale_s),
            inference_stall_ns: s_to_ns(c.inference.stall_timeout_s),
            inference_dead_ns: s_to_ns(c.failsafe.inference_dead_s),
            recovery_ns: DEFAULT_RECOVERY_NS,
        }
    }
}

/// Outcome of the latest replan attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlannerStatus {
    /// The last replan produced a valid trajectory.
    #[default]
    Ok,
    /// The last replan ran out of its budget; the previous trajectory stays in force.
    BudgetMissed,
    /// The planner reported a failure (no valid trajectory, e.g. in collision or infeasible).
    Failed,
}

/// PX4's OFFBOARD state as the link sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OffboardState {
    /// Not yet engaged (pre-streaming, arming): not a failsafe condition.
    #[default]
    Engaging,
    /// PX4 is in OFFBOARD.
    Active,
    /// PX4 left OFFBOARD after it had been active.
    Lost,
}

/// What the executive knows at `now_ns`. Times are on the injected clock; `None` = never.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FailsafeInputs {
    /// Now.
    pub now_ns: u64,
    /// Time of the last message from PX4.
    pub link_last_heard_ns: Option<u64>,
    /// OFFBOARD state.
    pub offboard: OffboardState,
    /// Time of the last vehicle state (odometry).
    pub last_odometry_ns: Option<u64>,
    /// Outcome of the last replan.
    pub planner: PlannerStatus,
    /// Time of the last successful replan.
    pub last_plan_ok_ns: Option<u64>,
    /// Time the active reference was received (`None`: no reference yet).
    pub reference_received_ns: Option<u64>,
    /// The vehicle has reached the end of the active reference.
    pub reference_exhausted: bool,
    /// Time of the last heartbeat of the inference thread.
    pub inference_heartbeat_ns: Option<u64>,
}

/// Modes, in increasing severity (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[repr(u8)]
pub enum FailsafeMode {
    /// Fly the planned trajectory.
    #[default]
    Nominal = 0,
    /// Inference stalled: keep flying the last valid reference.
    KeepLastReference = 1,
    /// Reference missing, exhausted or stale: hover at its end.
    HoverAtReferenceEnd = 2,
    /// Inference dead: hold position.
    Hold = 3,
    /// Planner failed: fly a braking trajectory, then hold.
    BrakeTrajectory = 4,
    /// Odometry stale: brake and hold from the last known state.
    BrakeAndHold = 5,
    /// OFFBOARD lost: stop commanding, report.
    StopCommanding = 6,
    /// Link lost: hold internal state, stop commanding.
    HoldState = 7,
}

impl FailsafeMode {
    /// Whether setpoints are sent in this mode.
    pub fn commands_setpoints(self) -> bool {
        !matches!(self, FailsafeMode::StopCommanding | FailsafeMode::HoldState)
    }

    /// Stable snake_case name (logs, JSON).
    pub fn name(self) -> &'static str {
        match self {
            FailsafeMode::Nominal => "nominal",
            FailsafeMode::KeepLastReference => "keep_last_reference",
            FailsafeMode::HoverAtReferenceEnd => "hover_at_reference_end",
            FailsafeMode::Hold => "hold",
            FailsafeMode::BrakeTrajectory => "brake_trajectory",
            FailsafeMode::BrakeAndHold => "brake_and_hold",
            FailsafeMode::StopCommanding => "stop_commanding",
            FailsafeMode::HoldState => "hold_state",
        }
    }

    /// The mode with this `repr(u8)` value, if any.
    pub fn from_u8(v: u8) -> Option<Self> {
        ALL_MODES.get(v as usize).copied()
    }
}

const ALL_MODES: [FailsafeMode; 8] = [
    FailsafeMode::Nominal,
    FailsafeMode::KeepLastReference,
    FailsafeMode::HoverAtReferenceEnd,
    FailsafeMode::Hold,
    FailsafeMode::BrakeTrajectory,
    FailsafeMode::BrakeAndHold,
    FailsafeMode::StopCommanding,
    FailsafeMode::HoldState,
];

/// Why a mode was entered (the most severe condition active at that time).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FailsafeCause {
    /// Every condition clear (recovery to `Nominal`).
    AllClear = 0,
    /// Inference heartbeat older than the stall limit.
    InferenceStalled = 1,
    /// No reference yet.
    ReferenceMissing = 2,
    /// The vehicle reached the reference's end.
    ReferenceExhausted = 3,
    /// Reference older than its limit.
    ReferenceStale = 4,
    /// Inference heartbeat older than the dead limit.
    InferenceDead = 5,
    /// Planner reported failure.
    PlannerFailed = 6,
    /// No successful replan for too long.
    PlannerStale = 7,
    /// No odometry for too long.
    OdometryStale = 8,
    /// PX4 left OFFBOARD.
    OffboardLost = 9,
    /// Nothing heard from PX4 for too long.
    LinkLost = 10,
}

/// A mode change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FailsafeEvent {
    /// When.
    pub at_ns: u64,
    /// Previous mode.
    pub from: FailsafeMode,
    /// New mode.
    pub to: FailsafeMode,
    /// The condition that selected the new mode.
    pub cause: FailsafeCause,
}

/// What to do this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FailsafeDecision {
    /// The mode to fly.
    pub mode: FailsafeMode,
    /// Whether to send setpoints this tick.
    pub commanding: bool,
    /// The most severe condition active now (may differ from the mode's during recovery).
    pub active_cause: FailsafeCause,
    /// Set on the tick the mode changed.
    pub event: Option<FailsafeEvent>,
}

/// The machine's memory between ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FailsafeMemory {
    /// Current mode.
    pub mode: FailsafeMode,
    /// When the current mode was entered.
    pub since_ns: u64,
    /// Since when the conditions have allowed a less severe mode (`None`: not recovering).
    pub recovering_since_ns: Option<u64>,
}

fn older_than(now_ns: u64, t: Option<u64>, limit_ns: u64) -> bool {
    match t {
        None => true,
        Some(t) => now_ns.saturating_sub(t) > limit_ns,
    }
}

/// The most severe condition active in `i`, and the mode it calls for.
pub fn classify(cfg: &FailsafeConfig, i: &FailsafeInputs) -> (FailsafeMode, FailsafeCause) {
    use FailsafeCause as C;
    use FailsafeMode as M;
    let now = i.now_ns;
    if older_than(now, i.link_last_heard_ns, cfg.link_loss_ns) {
        return (M::HoldState, C::LinkLost);
    }
    if i.offboard == OffboardState::Lost {
        return (M::StopCommanding, C::OffboardLost);
    }
    if older_than(now, i.last_odometry_ns, cfg.odometry_stale_ns) {
        return (M::BrakeAndHold, C::OdometryStale);
    }
    if i.planner == PlannerStatus::Failed {
        return (M::BrakeTrajectory, C::PlannerFailed);
    }
    // Before the first replan the stale clock does not run (there is nothing to go stale).
    if let Some(t) = i.last_plan_ok_ns {
        if now.saturating_sub(t) > cfg.planner_stale_ns {
            return (M::BrakeTrajectory, C::PlannerStale);
        }
    }
    let inference_age_over = |limit| older_than(now, i.inference_heartbeat_ns, limit);
    if inference_age_over(cfg.inference_dead_ns) {
        return (M::Hold, C::InferenceDead);
    }
    match i.reference_received_ns {
        None => return (M::HoverAtReferenceEnd, C::ReferenceMissing),
        Some(_) if i.reference_exhausted => return (M::HoverAtReferenceEnd, C::ReferenceExhausted),
        Some(t) if now.saturating_sub(t) > cfg.reference_stale_ns => {
            return (M::HoverAtReferenceEnd, C::ReferenceStale)
        }
        Some(_) => {}
    }
    if inference_age_over(cfg.inference_stall_ns) {
        return (M::KeepLastReference, C::InferenceStalled);
    }
    (M::Nominal, C::AllClear)
}

/// One step of the machine: the pure core of [`Failsafe::step`].
pub fn evaluate(
    cfg: &FailsafeConfig,
    mem: &FailsafeMemory,
    i: &FailsafeInputs,
) -> (FailsafeMemory, FailsafeDecision) {
    let now = i.now_ns;
    let (target, cause) = classify(cfg, i);
    let mut next = *mem;
    let mut event = None;
    if target > mem.mode {
        // Escalate at once.
        next = FailsafeMemory {
            mode: target,
            since_ns: now,
            recovering_since_ns: None,
        };
    } else if target == mem.mode {
        next.recovering_since_ns = None;
    } else {
        // De-escalate only after the conditions stayed clear for `recovery_ns`.
        let since = mem.recovering_since_ns.unwrap_or(now);
        if now.saturating_sub(since) >= cfg.recovery_ns {
            next = FailsafeMemory {
                mode: target,
                since_ns: now,
                recovering_since_ns: None,
            };
        } else {
            next.recovering_since_ns = Some(since);
        }
    }
    if next.mode != mem.mode {
        event = Some(FailsafeEvent {
            at_ns: now,
            from: mem.mode,
            to: next.mode,
            cause,
        });
    }
    let decision = FailsafeDecision {
        mode: next.mode,
        commanding: next.mode.commands_setpoints(),
        active_cause: cause,
        event,
    };
    (next, decision)
}

/// The failsafe machine: configuration plus memory; [`step`](Self::step) once per tick.
#[derive(Debug, Clone, Copy)]
pub struct Failsafe {
    cfg: FailsafeConfig,
    mem: FailsafeMemory,
}

impl Failsafe {
    /// A machine in `initial` mode entered at `now_ns`.
    ///
    /// Start in [`FailsafeMode::HoverAtReferenceEnd`] (nothing to fly yet) or
    /// [`FailsafeMode::Nominal`]; a start before the link is up escalates on the first step anyway.
    pub fn new(cfg: FailsafeConfig, initial: FailsafeMode, now_ns: u64) -> Self {
        Failsafe {
            cfg,
            mem: FailsafeMemory {
                mode: initial,
                since_ns: now_ns,
                recovering_since_ns: None,
            },
        }
    }

    /// Evaluate the inputs of this tick; see [`evaluate`].
    pub fn step(&mut self, i: &FailsafeInputs) -> FailsafeDecision {
        let (mem, d) = evaluate(&self.cfg, &self.mem, i);
        self.mem = mem;
        d
    }

    /// The current mode.
    pub fn mode(&self) -> FailsafeMode {
        self.mem.mode
    }

    /// The memory (mode, since when, recovering since when).
    pub fn memory(&self) -> FailsafeMemory {
        self.mem
    }

    /// The thresholds.
    pub fn config(&self) -> &FailsafeConfig {
        &self.cfg
    }
}
