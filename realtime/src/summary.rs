//! What a flight came to: the status at the end, the latency histograms, how a `fly` run ended
//! ([`Outcome`]) and its exit status ([`Outcome::exit_code`], the table in `docs/px4.md`).

use crate::executive::motion::MotionSample;
use crate::executive::{ExecCounters, ReplanReport, VehicleSnapshot};
use crate::failsafe::FailsafeMode;
use crate::mapping::MappingStats;
use crate::mission::Phase;
use crate::stats::LatencyStats;
use firmware_io::LinkStats;

/// How a `fly` run ended. Each has its own exit status (`docs/px4.md`, "Exit codes").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The mission ran to its end: landed and disarmed (exit 0).
    Completed,
    /// The autopilot was never found within `--wait-autopilot-s` (exit 3).
    AutopilotNeverFound,
    /// The autopilot was lost after we had armed it (exit 4).
    AutopilotLost,
    /// The mission ended by a failsafe: PX4 or the pilot left OFFBOARD, or the OFFBOARD sequence
    /// failed (exit 5).
    Aborted,
    /// Stopped by SIGINT/SIGTERM after the safe stop: landed and disarmed, on the ground at
    /// once, or PX4 took over (exit 6).
    Signalled,
    /// A second signal during the safe stop: exited at once, the vehicle may still fly (exit 7).
    SignalledTwice,
    /// `--max-duration-s` ran out (exit 8).
    MaxDuration,
}

impl Outcome {
    /// The process exit status.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Completed => 0,
            Outcome::AutopilotNeverFound => 3,
            Outcome::AutopilotLost => 4,
            Outcome::Aborted => 5,
            Outcome::Signalled => 6,
            Outcome::SignalledTwice => 7,
            Outcome::MaxDuration => 8,
        }
    }

    /// One line for the console.
    pub fn describe(self) -> &'static str {
        match self {
            Outcome::Completed => "mission completed: landed and disarmed",
            Outcome::AutopilotNeverFound => "the autopilot was never found",
            Outcome::AutopilotLost => "the autopilot was lost in flight",
            Outcome::Aborted => {
                "mission aborted: the autopilot left OFFBOARD (pilot or PX4 failsafe) or refused it"
            }
            Outcome::Signalled => "stopped by a signal after a safe stop",
            Outcome::SignalledTwice => {
                "stopped at once by a second signal: the vehicle may still be flying"
            }
            Outcome::MaxDuration => "stopped: --max-duration-s reached",
        }
    }
}

/// Where the stack is (cheap to take every step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackStatus {
    /// Clock time of the last step, ns.
    pub now_ns: u64,
    /// Mission phase.
    pub phase: Phase,
    /// OFFBOARD protocol phase.
    pub offboard: firmware_io::Phase,
    /// Failsafe mode.
    pub failsafe: FailsafeMode,
    /// Executive counters.
    pub counters: ExecCounters,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Commands sent (attempts included).
    pub commands_sent: u64,
    /// Link counters.
    pub link: LinkStats,
    /// Mapping counters.
    pub mapping: MappingStats,
    /// The vehicle as last received (`None` before the first state).
    pub vehicle: Option<VehicleSnapshot>,
    /// The last setpoint produced.
    pub last_setpoint: Option<MotionSample>,
    /// The last replan, if any ran.
    pub last_replan: Option<ReplanReport>,
}

/// What a flight came to: counters and latency histograms.
#[derive(Debug, Clone)]
pub struct FlightSummary {
    /// The status at the end.
    pub status: StackStatus,
    /// Per-stage latency histograms (replan, tick, polyline arrival to use, link round trip,
    /// tick lateness where measured).
    pub latency: LatencyStats,
    /// The flight log's write error, when it had one (the flight went on without the log).
    pub log_error: Option<String>,
    /// How a `fly` run ended (`None` for the lockstep stack).
    pub outcome: Option<Outcome>,
}

impl FlightSummary {
    /// A human-readable table of the counters and the histograms.
    pub fn report(&self) -> String {
        let c = &self.status.counters;
        format!(
            "phase {} | offboard {:?} | failsafe {}\nticks {} replans {} accepted {} deadline misses {} failed {} references {} failsafe events {}\nsetpoints sent {} commands sent {}\n{}\n{}{}",
            self.status.phase.name(),
            self.status.offboard,
            self.status.failsafe.name(),
            c.ticks,
            c.replans,
            c.replans_accepted,
            c.deadline_misses,
            c.replans_failed,
            c.references,
            c.failsafe_events,
            self.status.setpoints_sent,
            self.status.commands_sent,
            link_line(&self.status.link),
            self.log_error
                .as_ref()
                .map_or(String::new(), |e| format!("flight log: FAILED: {e}\n")),
            self.latency.table()
        )
    }
}

/// One line of link counters for the summary: what came in, what was dropped and why.
pub fn link_line(l: &LinkStats) -> String {
    format!(
        "link: {} frames in ({} decoded), dropped: {} bad CRC, {} garbage bytes, {} truncated bytes, \
         {} unknown id, {} foreign ids, {} unsigned, {} bad signature, {} replayed, {} from refused \
         senders ({} peer moves); {} frames out, {} not sent",
        l.rx_frames,
        l.decoded,
        l.bad_crc,
        l.garbage_bytes,
        l.truncated_bytes,
        l.unknown_id,
        l.ignored_foreign,
        l.unsigned_rejected,
        l.bad_signature,
        l.replayed,
        l.peer_refused,
        l.peer_moves,
        l.tx_frames,
        l.tx_dropped
    )
}
