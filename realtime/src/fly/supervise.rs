//! The main thread of `fly` while the run lasts: signals, the wait for the autopilot, the end
//! of the mission, the 1 Hz status line. It only reads the status slot the loop publishes and
//! sets the operator's stop request; it never touches the vehicle itself.

use super::Shared;
use crate::clock::Clock;
use crate::loop_core::{OperatorRequests, StopAction};
use crate::mission::Phase;
use crate::status::{Autopilot, StatusSnapshot};
use crate::summary::Outcome;
use std::io::Write;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// How long after touchdown PX4 may take to disarm before the run ends anyway (PX4 disarms
/// ~2 s after landing with `COM_DISARM_LAND`; the real flights in `shared/data/px4_sitl_fly`).
const DISARM_WAIT_NS: u64 = 10_000_000_000;
/// After PX4 or the pilot left OFFBOARD there is nothing left to command: the run ends after
/// this long (for the last log records).
const STOPPED_LINGER_NS: u64 = 500_000_000;
/// Supervision period.
const PERIOD: Duration = Duration::from_millis(20);

pub(super) struct Supervisor<'a> {
    pub(super) sh: &'a Shared,
    pub(super) operator: &'a OperatorRequests,
    pub(super) signals: &'a AtomicU32,
    pub(super) t_start_ns: u64,
    pub(super) deadline_ns: Option<u64>,
    pub(super) wait_autopilot_ns: Option<u64>,
    pub(super) on_signal: StopAction,
    pub(super) progress: bool,
    pub(super) url: &'a str,
}

fn airborne(s: &StatusSnapshot) -> bool {
    s.armed
        || matches!(
            s.phase,
            Phase::Takeoff | Phase::Follow | Phase::HoverAtEnd | Phase::Landing
        )
}

/// The 1 Hz status line.
pub fn progress_line(t_s: f64, s: &StatusSnapshot) -> String {
    let v = s.v_enu_mps;
    let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let to_go = s
        .distance_to_go_m
        .map_or_else(|| "-".to_string(), |d| format!("{d:.1} m"));
    let ap = match s.autopilot {
        Autopilot::Found => format!(
            "PX4 {} {}",
            s.px4_mode.name(),
            if s.armed { "armed" } else { "disarmed" }
        ),
        other => format!("autopilot {}", other.name()),
    };
    format!(
        "[{t_s:7.1} s] {} | {} | {} | pos ({:.1}, {:.1}, {:.1}) m | {speed:.1} m/s | to go {to_go}",
        s.phase.name(),
        ap,
        s.mode.name(),
        s.p_enu_m[0],
        s.p_enu_m[1],
        s.p_enu_m[2]
    )
}

/// A failed OFFBOARD handshake in words.
fn describe_failure(why: firmware_io::FailReason) -> String {
    use firmware_io::FailReason;
    let name = |c: firmware_io::Command| match c {
        firmware_io::Command::SetModeOffboard => "the switch to OFFBOARD",
        firmware_io::Command::Arm => "arming",
        firmware_io::Command::Disarm => "disarming",
        firmware_io::Command::Land => "the landing",
    };
    match why {
        FailReason::NoAck(c) => format!("{} was not acknowledged after every retry", name(c)),
        FailReason::Denied(c, r) => format!("{} was refused (MAV_RESULT {r})", name(c)),
    }
}

impl Supervisor<'_> {
    /// Runs until the run should end; returns how it ended.
    pub(super) fn run(&self) -> Outcome {
        let mut handled_signals = 0u32;
        let mut stopping = false;
        let mut ever_found = false;
        let mut landed_since: Option<u64> = None;
        let mut stopped_since: Option<u64> = None;
        let mut next_progress = self.t_start_ns + 1_000_000_000;
        loop {
            std::thread::sleep(PERIOD);
            let now = self.sh.clock.now_ns();
            let st = self.sh.status.read().map(|s| s.value);
            let n = self.signals.load(Ordering::Acquire);
            if n > handled_signals {
                handled_signals = n;
                let up = st.as_ref().is_some_and(airborne);
                if stopping {
                    tracing::warn!(
                        "second signal: exiting at once; the vehicle may still be flying \
                         (PX4's offboard-loss failsafe takes over)"
                    );
                    return Outcome::SignalledTwice;
                }
                if !up {
                    tracing::info!("signal on the ground: exiting");
                    return Outcome::Signalled;
                }
                stopping = true;
                self.operator.request(self.on_signal);
                match self.on_signal {
                    StopAction::Land => tracing::warn!(
                        "signal: landing where the vehicle is (on_signal = land); \
                         streaming until it has landed and disarmed; a second signal exits at once"
                    ),
                    StopAction::Hold => tracing::warn!(
                        "signal: holding where the vehicle is (on_signal = hold) until it is \
                         landed (control land) or PX4 takes over; a second signal exits at once"
                    ),
                }
            }
            let Some(st) = st else { continue };
            if st.autopilot != Autopilot::Waiting {
                ever_found = true;
            }
            if !ever_found {
                if let Some(w) = self.wait_autopilot_ns {
                    if now.saturating_sub(self.t_start_ns) > w {
                        tracing::error!(
                            "no heartbeat from the autopilot on {} within --wait-autopilot-s {:.1} s",
                            self.url,
                            w as f64 * 1e-9
                        );
                        return Outcome::AutopilotNeverFound;
                    }
                }
            }
            if st.autopilot == Autopilot::LostInFlight {
                return Outcome::AutopilotLost;
            }
            if let firmware_io::Phase::Failed(why) = st.link_phase {
                if !st.armed {
                    tracing::error!(
                        "PX4 did not take the vehicle into OFFBOARD: {}; nothing was flown",
                        describe_failure(why)
                    );
                    return Outcome::Aborted;
                }
            }
            let done = |o: Outcome| if stopping { Outcome::Signalled } else { o };
            match st.phase {
                Phase::Landed => {
                    let since = *landed_since.get_or_insert(now);
                    if !st.armed {
                        tracing::info!("landed and disarmed");
                        return done(Outcome::Completed);
                    }
                    if now.saturating_sub(since) > DISARM_WAIT_NS {
                        tracing::warn!(
                            "landed, but PX4 did not disarm within {} s; exiting",
                            DISARM_WAIT_NS / 1_000_000_000
                        );
                        return done(Outcome::Completed);
                    }
                }
                Phase::Stopped => {
                    let since = *stopped_since.get_or_insert(now);
                    if now.saturating_sub(since) > STOPPED_LINGER_NS {
                        tracing::warn!(
                            "PX4 left OFFBOARD (now {}): the mission has ended; PX4 flies the vehicle",
                            st.px4_mode.name()
                        );
                        return done(Outcome::Aborted);
                    }
                }
                _ => {}
            }
            if self.deadline_ns.is_some_and(|d| now >= d) {
                return Outcome::MaxDuration;
            }
            if self.progress && now >= next_progress {
                next_progress += 1_000_000_000;
                let t_s = now.saturating_sub(self.t_start_ns) as f64 * 1e-9;
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "{}", progress_line(t_s, &st));
                let _ = out.flush();
            }
        }
    }
}
