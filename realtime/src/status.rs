//! What the loop publishes for the control socket's `status` and the console's status line:
//! a `Copy` snapshot for a latest-value slot, and its JSON.

use crate::failsafe::{FailsafeMode, OffboardState};
use crate::mission::Phase;
use firmware_io::Px4Mode;

/// Where the autopilot is, as the link sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autopilot {
    /// No heartbeat from the autopilot yet (or again, after it was lost on the ground).
    #[default]
    Waiting,
    /// Its heartbeat says armed under a mode that is not ours: we do not take control (never
    /// arm or command a vehicle that is flying under another mode); waiting for it to disarm.
    ArmedElsewhere,
    /// Heartbeats arrive; the OFFBOARD sequence runs.
    Found,
    /// Lost (no heartbeat for `link_loss_timeout_s`) after we had armed it: the mission cannot
    /// go on; PX4 flies its own failsafe.
    LostInFlight,
}

impl Autopilot {
    /// Short name (status, console).
    pub fn name(self) -> &'static str {
        match self {
            Autopilot::Waiting => "waiting",
            Autopilot::ArmedElsewhere => "armed_elsewhere",
            Autopilot::Found => "found",
            Autopilot::LostInFlight => "lost_in_flight",
        }
    }
}

/// What the executive publishes for `status` (`Copy`, for a [`LatestSlot`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusSnapshot {
    /// Executive clock, ns.
    pub time_ns: u64,
    /// Mission phase.
    pub phase: Phase,
    /// Failsafe mode.
    pub mode: FailsafeMode,
    /// OFFBOARD state.
    pub offboard: OffboardState,
    /// The OFFBOARD protocol's own phase (e.g. why the handshake gave up).
    pub link_phase: firmware_io::Phase,
    /// The autopilot's lifecycle (waiting for it, found, lost).
    pub autopilot: Autopilot,
    /// PX4's mode from its last heartbeat.
    pub px4_mode: Px4Mode,
    /// Vehicle armed.
    pub armed: bool,
    /// Position ENU, m.
    pub p_enu_m: [f64; 3],
    /// Velocity ENU, m/s.
    pub v_enu_mps: [f64; 3],
    /// Straight-line distance from the vehicle to the end of the reference in force, m.
    pub distance_to_go_m: Option<f64>,
    /// Loop ticks so far.
    pub ticks: u64,
    /// Ticks that woke after their deadline's budget.
    pub deadline_misses: u64,
    /// Replans so far.
    pub replans: u64,
    /// Replans that ran out of budget.
    pub budget_misses: u64,
    /// Polylines received.
    pub polylines_received: u64,
    /// Id of the instruction being flown (0: none).
    pub instruction_id: u64,
    /// The flight log stopped on a write error (disk full, device gone); set when it happens.
    pub log_write_failed: bool,
    /// No inference worker takes instructions (`[inference] enabled = false`, or references from
    /// a scenario): `instruct` is refused with an error instead of answering ok and dropping
    /// the text.
    pub imagination_off: bool,
    /// Land requests the loop turned into a landing (each `land` that found the vehicle in
    /// the air).
    pub land_seq: u64,
    /// Of those, the latest whose NAV_LAND the autopilot acknowledged.
    pub land_acked_seq: u64,
    /// Hold requests the loop carried out.
    pub hold_seq: u64,
    /// The MAVLink link's counters (received, dropped by reason, refused senders, sent).
    pub link: firmware_io::LinkStats,
}

impl StatusSnapshot {
    /// The JSON object of a `status` response.
    pub fn to_json(&self) -> serde_json::Value {
        let offboard = match self.offboard {
            OffboardState::Engaging => "engaging",
            OffboardState::Active => "active",
            OffboardState::Lost => "lost",
        };
        serde_json::json!({
            "time_ns": self.time_ns,
            "phase": self.phase.name(),
            "mode": self.mode.name(),
            "autopilot": self.autopilot.name(),
            "px4_mode": self.px4_mode.name(),
            "offboard": offboard,
            "armed": self.armed,
            "p_enu_m": self.p_enu_m,
            "v_enu_mps": self.v_enu_mps,
            "speed_mps": (self.v_enu_mps[0].powi(2) + self.v_enu_mps[1].powi(2) + self.v_enu_mps[2].powi(2)).sqrt(),
            "distance_to_go_m": self.distance_to_go_m,
            "ticks": self.ticks,
            "deadline_misses": self.deadline_misses,
            "replans": self.replans,
            "budget_misses": self.budget_misses,
            "polylines_received": self.polylines_received,
            "instruction_id": self.instruction_id,
            "land_requests": self.land_seq,
            "land_acknowledged": self.land_acked_seq,
            "hold_requests": self.hold_seq,
            "log_write_failed": self.log_write_failed,
            "imagination": !self.imagination_off,
            "link": link_json(&self.link),
        })
    }
}

/// The link counters of `status` and of the flight summary, by name.
pub fn link_json(l: &firmware_io::LinkStats) -> serde_json::Value {
    serde_json::json!({
        "rx_bytes": l.rx_bytes,
        "rx_frames": l.rx_frames,
        "decoded": l.decoded,
        "garbage_bytes": l.garbage_bytes,
        "bad_crc": l.bad_crc,
        "unknown_id": l.unknown_id,
        "truncated_bytes": l.truncated_bytes,
        "ignored_foreign": l.ignored_foreign,
        "unsigned_rejected": l.unsigned_rejected,
        "bad_signature": l.bad_signature,
        "replayed": l.replayed,
        "peer_refused": l.peer_refused,
        "peer_moves": l.peer_moves,
        "seq_lost": l.seq_lost,
        "tx_frames": l.tx_frames,
        "tx_dropped": l.tx_dropped,
    })
}
