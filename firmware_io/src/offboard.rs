//! The OFFBOARD protocol as PX4 implements it, as a pure state machine ([`Offboard`]).
//!
//! ## Overview
//! Fed the time (`now_ns`, monotonic) and the latest [`VehicleState`], [`Offboard::step`] returns
//! what to do: whether setpoints must stream, and at most one command to send. It never reads a
//! clock and does no I/O, so tests and replays step it deterministically.
//!
//! ```text
//! Idle --start--> Prestreaming --(> prestream_s of setpoints)--> RequestingOffboard
//!   --(ACK accepted or heartbeat OFFBOARD)--> Arming --(ACK accepted / heartbeat armed)--> Active
//! Active --(heartbeat mode != OFFBOARD or disarmed)--> OffboardLost   (commanding stops)
//! Active --land--> Landing --(heartbeat disarmed)--> Landed
//! any command --(retries exhausted / denied)--> Failed(reason)
//! any non-idle phase --(no autopilot heartbeat for link_loss_timeout_s)--> LinkLost
//! ```
//! `OffboardLost`, `LinkLost`, `Failed` and `Landed` hold until [`Offboard::start`] is called again.

use crate::time::s_to_ns;
use mavlink::dialects::common::MavCmd;

use crate::state::{Px4Mode, VehicleState};

/// A command the state machine asks to send (COMMAND_LONG).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// MAV_CMD_DO_SET_MODE, param1 = 1 (custom), param2 = 6 (OFFBOARD).
    SetModeOffboard,
    /// MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1.
    Arm,
    /// MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0.
    Disarm,
    /// MAV_CMD_NAV_LAND.
    Land,
}

impl Command {
    /// The MAV_CMD.
    pub fn mav_cmd(self) -> MavCmd {
        match self {
            Self::SetModeOffboard => MavCmd::MAV_CMD_DO_SET_MODE,
            Self::Arm | Self::Disarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Self::Land => MavCmd::MAV_CMD_NAV_LAND,
        }
    }
    /// The MAV_CMD number.
    pub fn id(self) -> u16 {
        self.mav_cmd() as u32 as u16
    }
    /// param1..param7.
    pub fn params(self) -> [f32; 7] {
        match self {
            Self::SetModeOffboard => [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Self::Arm => [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Self::Disarm => [0.0; 7],
            // NAV_LAND: yaw NaN = keep current heading; lat/lon/alt 0 = here.
            Self::Land => [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0],
        }
    }
}

/// Why the protocol gave up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailReason {
    /// No accepting COMMAND_ACK after all retries.
    NoAck(Command),
    /// The autopilot denied the command with this MAV_RESULT.
    Denied(Command, u8),
}

/// Why OFFBOARD was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LostReason {
    /// The autopilot switched to another mode (pilot takeover, failsafe).
    ModeChanged(Px4Mode),
    /// The vehicle disarmed while in OFFBOARD.
    Disarmed,
}

/// Protocol phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Phase {
    /// Nothing requested.
    #[default]
    Idle,
    /// Streaming setpoints, waiting for `prestream_s` of them.
    Prestreaming,
    /// DO_SET_MODE sent, waiting for the ACK / mode.
    RequestingOffboard,
    /// ARM sent, waiting for the ACK / armed heartbeat.
    Arming,
    /// Armed in OFFBOARD: the planner's setpoints fly the vehicle.
    Active,
    /// OFFBOARD left while active; commanding stopped.
    OffboardLost(LostReason),
    /// NAV_LAND sent; waiting for PX4 to land and disarm.
    Landing,
    /// Landed and disarmed.
    Landed,
    /// Gave up.
    Failed(FailReason),
    /// No autopilot heartbeat for `link_loss_timeout_s`.
    LinkLost,
}

/// Timing and retry parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardConfig {
    /// Setpoints must stream this long before OFFBOARD is requested [s] (PX4 wants > 1 s).
    pub prestream_s: f64,
    /// A gap in the setpoint stream longer than this restarts the prestream count [s].
    pub max_setpoint_gap_s: f64,
    /// Wait this long for a COMMAND_ACK before resending [s].
    pub command_ack_timeout_s: f64,
    /// Resends before giving up.
    pub command_retries: u32,
    /// No autopilot heartbeat for this long is link loss [s].
    pub link_loss_timeout_s: f64,
    /// How long a command answered TEMPORARILY_REJECTED keeps being resent (every
    /// `command_ack_timeout_s`) without spending `command_retries` [s]: PX4 answers so while its
    /// pre-arm checks do not pass yet (the first ~3.6 s after boot in SITL), and an autopilot that
    /// starts after the stack is met exactly then.
    pub busy_wait_s: f64,
}

impl Default for OffboardConfig {
    fn default() -> Self {
        Self {
            prestream_s: 1.5,
            max_setpoint_gap_s: 0.5,
            command_ack_timeout_s: 0.5,
            command_retries: 3,
            link_loss_timeout_s: 3.0,
            busy_wait_s: 15.0,
        }
    }
}

/// What the caller must do after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Output {
    /// Keep streaming setpoints (false: stop commanding).
    pub stream_setpoints: bool,
    /// Send this command now (COMMAND_LONG, with `confirmation` = attempt number).
    pub command: Option<(Command, u8)>,
    /// The phase changed in this step (to the phase now returned by [`Offboard::phase`]).
    pub changed: bool,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    cmd: Command,
    sent_ns: u64,
    attempt: u8,
    /// Retries spent of `command_retries` (resends while busy do not count).
    spent: u32,
    /// First send of this command (for `busy_wait_s`).
    first_ns: u64,
    /// The latest answer to it was TEMPORARILY_REJECTED.
    busy: bool,
}

/// The OFFBOARD state machine.
#[derive(Debug, Clone)]
pub struct Offboard {
    cfg: OffboardConfig,
    phase: Phase,
    stream_since_ns: Option<u64>,
    last_setpoint_ns: Option<u64>,
    pending: Option<Pending>,
    phase_since_ns: u64,
    land_done: bool,
}

impl Offboard {
    /// A new machine in [`Phase::Idle`].
    pub fn new(cfg: OffboardConfig) -> Self {
        Self {
            cfg,
            phase: Phase::Idle,
            stream_since_ns: None,
            last_setpoint_ns: None,
            pending: None,
            phase_since_ns: 0,
            land_done: false,
        }
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Starts (or restarts after a loss/failure) the sequence: prestream, OFFBOARD, arm.
    pub fn start(&mut self, now_ns: u64) {
        self.set_phase(Phase::Prestreaming, now_ns);
        self.stream_since_ns = None;
        self.pending = None;
    }

    /// Requests a landing (NAV_LAND) from Active (or any airborne phase).
    pub fn land(&mut self, now_ns: u64) {
        self.pending = None;
        self.land_done = false;
        self.set_phase(Phase::Landing, now_ns);
    }

    /// The caller tells the machine a setpoint went out at `now_ns`.
    pub fn note_setpoint_sent(&mut self, now_ns: u64) {
        let gap_ns = s_to_ns(self.cfg.max_setpoint_gap_s);
        match self.last_setpoint_ns {
            Some(t) if now_ns.saturating_sub(t) <= gap_ns && self.stream_since_ns.is_some() => {}
            _ => self.stream_since_ns = Some(now_ns),
        }
        self.last_setpoint_ns = Some(now_ns);
    }

    fn set_phase(&mut self, p: Phase, now_ns: u64) {
        self.phase = p;
        self.phase_since_ns = now_ns;
    }

    fn streaming_for_ns(&self, now_ns: u64) -> u64 {
        match (self.stream_since_ns, self.last_setpoint_ns) {
            (Some(s), Some(l))
                if now_ns.saturating_sub(l) <= s_to_ns(self.cfg.max_setpoint_gap_s) =>
            {
                now_ns.saturating_sub(s)
            }
            _ => 0,
        }
    }

    /// Drives the command/ACK exchange for `cmd`; returns Some(true) when done, Some(false) on
    /// failure (phase set), None while waiting. `confirmed` says the effect is already visible.
    fn exchange(
        &mut self,
        cmd: Command,
        st: &VehicleState,
        now_ns: u64,
        confirmed: bool,
        out: &mut Output,
    ) -> Option<bool> {
        if confirmed {
            self.pending = None;
            return Some(true);
        }
        let timeout_ns = s_to_ns(self.cfg.command_ack_timeout_s);
        match self.pending {
            Some(p) if p.cmd == cmd => {
                if let Some(ack) = st.last_ack {
                    if ack.command == cmd.id() && ack.rx_ns >= p.sent_ns {
                        match ack.result {
                            0 => {
                                self.pending = None;
                                return Some(true);
                            }
                            5 => {
                                // In progress: extend the wait.
                                if now_ns.saturating_sub(ack.rx_ns) < timeout_ns {
                                    return None;
                                }
                            }
                            1 => {
                                // Temporarily rejected: resend on timeout, without spending the
                                // retry budget while within `busy_wait_s`.
                                if let Some(pp) = self.pending.as_mut() {
                                    pp.busy = true;
                                }
                            }
                            r => {
                                self.pending = None;
                                self.set_phase(Phase::Failed(FailReason::Denied(cmd, r)), now_ns);
                                out.changed = true;
                                return Some(false);
                            }
                        }
                    }
                }
                let p = self.pending.unwrap_or(p);
                if now_ns.saturating_sub(p.sent_ns) >= timeout_ns {
                    let busy_ok =
                        p.busy && now_ns.saturating_sub(p.first_ns) < s_to_ns(self.cfg.busy_wait_s);
                    if busy_ok {
                        // A retransmission all the same: the next confirmation number.
                        let attempt = p.attempt.saturating_add(1);
                        self.pending = Some(Pending {
                            sent_ns: now_ns,
                            busy: false,
                            attempt,
                            ..p
                        });
                        out.command = Some((cmd, attempt));
                        return None;
                    }
                    if p.spent >= self.cfg.command_retries {
                        self.pending = None;
                        self.set_phase(Phase::Failed(FailReason::NoAck(cmd)), now_ns);
                        out.changed = true;
                        return Some(false);
                    }
                    let attempt = p.attempt.saturating_add(1);
                    self.pending = Some(Pending {
                        cmd,
                        sent_ns: now_ns,
                        attempt,
                        spent: p.spent + 1,
                        first_ns: p.first_ns,
                        busy: false,
                    });
                    out.command = Some((cmd, attempt));
                }
                None
            }
            _ => {
                self.pending = Some(Pending {
                    cmd,
                    sent_ns: now_ns,
                    attempt: 0,
                    spent: 0,
                    first_ns: now_ns,
                    busy: false,
                });
                out.command = Some((cmd, 0));
                None
            }
        }
    }

    /// One step: `now_ns` monotonic, `st` the latest vehicle state.
    pub fn step(&mut self, now_ns: u64, st: &VehicleState) -> Output {
        let before = self.phase;
        let mut out = Output {
            stream_setpoints: false,
            command: None,
            changed: false,
        };
        let link_lost = st.heartbeat_lost(now_ns, s_to_ns(self.cfg.link_loss_timeout_s));
        let in_play = matches!(
            self.phase,
            Phase::Prestreaming
                | Phase::RequestingOffboard
                | Phase::Arming
                | Phase::Active
                | Phase::Landing
        );
        if in_play && link_lost && now_ns.saturating_sub(self.phase_since_ns) > 0 {
            // Give a freshly started sequence the full timeout before declaring loss.
            let since_start = now_ns.saturating_sub(self.phase_since_ns);
            if st.heartbeat.rx_ns.is_some() || since_start > s_to_ns(self.cfg.link_loss_timeout_s) {
                self.pending = None;
                self.set_phase(Phase::LinkLost, now_ns);
            }
        }
        // Heartbeats that arrived after we entered the current phase.
        let fresh_hb = st.heartbeat.rx_ns.is_some_and(|t| t >= self.phase_since_ns);
        match self.phase {
            Phase::Idle
            | Phase::Landed
            | Phase::Failed(_)
            | Phase::LinkLost
            | Phase::OffboardLost(_) => {}
            Phase::Prestreaming => {
                out.stream_setpoints = true;
                if self.streaming_for_ns(now_ns) > s_to_ns(self.cfg.prestream_s) {
                    self.set_phase(Phase::RequestingOffboard, now_ns);
                    self.pending = None;
                }
            }
            Phase::RequestingOffboard => {
                out.stream_setpoints = true;
                let confirmed = fresh_hb && st.heartbeat.mode == Px4Mode::Offboard;
                if self.exchange(Command::SetModeOffboard, st, now_ns, confirmed, &mut out)
                    == Some(true)
                {
                    self.set_phase(Phase::Arming, now_ns);
                }
            }
            Phase::Arming => {
                out.stream_setpoints = true;
                let confirmed =
                    fresh_hb && st.heartbeat.armed && st.heartbeat.mode == Px4Mode::Offboard;
                if self.exchange(Command::Arm, st, now_ns, confirmed, &mut out) == Some(true) {
                    self.set_phase(Phase::Active, now_ns);
                }
            }
            Phase::Active => {
                out.stream_setpoints = true;
                if fresh_hb {
                    if st.heartbeat.mode != Px4Mode::Offboard {
                        self.set_phase(
                            Phase::OffboardLost(LostReason::ModeChanged(st.heartbeat.mode)),
                            now_ns,
                        );
                        out.stream_setpoints = false;
                    } else if !st.heartbeat.armed {
                        self.set_phase(Phase::OffboardLost(LostReason::Disarmed), now_ns);
                        out.stream_setpoints = false;
                    }
                }
            }
            Phase::Landing => {
                let landed = fresh_hb && !st.heartbeat.armed;
                if landed {
                    self.pending = None;
                    self.set_phase(Phase::Landed, now_ns);
                } else if !self.land_done {
                    let confirmed = fresh_hb && st.heartbeat.mode == Px4Mode::AutoLand;
                    if self.exchange(Command::Land, st, now_ns, confirmed, &mut out) == Some(true) {
                        self.land_done = true;
                    }
                }
            }
        }
        out.changed |= self.phase != before;
        if matches!(
            self.phase,
            Phase::OffboardLost(_)
                | Phase::LinkLost
                | Phase::Failed(_)
                | Phase::Landed
                | Phase::Landing
                | Phase::Idle
        ) {
            out.stream_setpoints = false;
        }
        out
    }
}
