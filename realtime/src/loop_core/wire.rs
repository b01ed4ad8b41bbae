//! What crosses between the loop side and the link side of the tick core (latest-value slot
//! values), and the conversions both sides use.

use crate::executive::motion::MotionSample;
use crate::executive::VehicleSnapshot;
use crate::failsafe::{FailsafeMode, OffboardState};
use crate::mission::Phase;
use crate::status::Autopilot;
use firmware_io::{Health, LinkStats, Px4Mode, Setpoint, VehicleState};

/// The vehicle as the loop sees it, from the link's decoded state: ODOMETRY where PX4 sends it,
/// else LOCAL_POSITION_NED (both already ENU).
pub fn snapshot_of(st: &VehicleState) -> Option<VehicleSnapshot> {
    let k = if st.odometry.rx_ns.is_some() {
        &st.odometry
    } else {
        &st.local_position
    };
    let stamp_ns = k.rx_ns?;
    let yaw_enu_rad = if st.attitude.rx_ns.is_some() {
        st.attitude.q_enu_flu.euler_angles().2
    } else {
        0.0
    };
    Some(VehicleSnapshot {
        stamp_ns,
        p_enu_m: k.p_enu_m,
        v_enu_mps: k.v_enu_mps,
        yaw_enu_rad,
    })
}

/// The failsafe machine's view of the OFFBOARD protocol phase.
pub fn offboard_state_of(p: firmware_io::Phase) -> OffboardState {
    match p {
        firmware_io::Phase::Active => OffboardState::Active,
        // the autopilot is not in our OFFBOARD any more: after a link loss PX4 has left it by
        // its own offboard-loss failsafe (COM_OF_LOSS_T), so recovery is the pilot's call
        firmware_io::Phase::OffboardLost(_) | firmware_io::Phase::LinkLost => OffboardState::Lost,
        _ => OffboardState::Engaging,
    }
}

/// The heartbeat's health for a failsafe mode.
pub fn health_of(mode: FailsafeMode, phase: Phase) -> Health {
    match mode {
        FailsafeMode::Nominal
        | FailsafeMode::KeepLastReference
        | FailsafeMode::HoverAtReferenceEnd => {
            if phase == Phase::WaitingOffboard {
                Health::Standby
            } else {
                Health::Active
            }
        }
        _ => Health::Critical,
    }
}

/// A setpoint for the link from a trajectory sample.
pub fn setpoint_of(s: &MotionSample) -> Setpoint {
    Setpoint {
        p_enu_m: s.p_enu_m,
        v_enu_mps: Some(s.v_enu_mps),
        a_enu_mps2: Some(s.a_enu_mps2),
        yaw_enu_rad: Some(s.yaw_enu_rad),
        yaw_rate_enu_radps: None,
    }
}

/// What the link side publishes for the loop (a `Copy` value for a latest-value slot).
#[derive(Debug, Clone, Copy, Default)]
pub struct LinkView {
    /// The vehicle state (`None` before the first).
    pub snapshot: Option<VehicleSnapshot>,
    /// Time of the last message from the autopilot.
    pub link_last_heard_ns: Option<u64>,
    /// The OFFBOARD protocol phase.
    pub offboard: firmware_io::Phase,
    /// The autopilot's lifecycle.
    pub autopilot: Autopilot,
    /// PX4's mode from its last heartbeat.
    pub px4_mode: Px4Mode,
    /// The vehicle is armed.
    pub armed: bool,
    /// The vehicle reports being on the ground.
    pub landed: bool,
    /// Land requests of the loop ([`LoopOut::land_seq`]) whose NAV_LAND PX4 acknowledged (or
    /// that found PX4 already landing).
    pub land_acked_seq: u64,
    /// The link's counters.
    pub stats: LinkStats,
}

/// What the loop side publishes each tick (a `Copy` value for a latest-value slot).
#[derive(Debug, Clone, Copy)]
pub struct LoopOut {
    /// Tick number (1, 2, ...).
    pub tick_seq: u64,
    /// Tick time, ns.
    pub tick_ns: u64,
    /// The setpoint of this tick.
    pub setpoint: Option<MotionSample>,
    /// The health to report in the heartbeat.
    pub health: Health,
    /// Land requests so far (the link sends NAV_LAND when it grows).
    pub land_seq: u64,
    /// The mission phase.
    pub phase: Phase,
}

impl LoopOut {
    /// The value before the first tick.
    pub fn initial(now_ns: u64) -> LoopOut {
        LoopOut {
            tick_seq: 0,
            tick_ns: now_ns,
            setpoint: None,
            health: Health::Boot,
            land_seq: 0,
            phase: Phase::WaitingOffboard,
        }
    }
}
