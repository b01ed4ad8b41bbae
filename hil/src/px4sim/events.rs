//! PX4's EVENT messages (MAVLink 410), as the real PX4 sends them instead of STATUSTEXT.
//!
//! ## Overview
//! PX4 reports commander and navigator messages ("Takeoff detected", "Failsafe activated",
//! "Connection to mission computer lost", ...) as MAVLink EVENT messages whose `id` names the
//! message in PX4's event metadata and whose `arguments` carry its parameters. [`Px4Event`] lists
//! the events the simulated PX4 sends, each with the id, log levels and arguments recorded in the
//! real flights (`shared/data/px4_sitl_fly/*/px4.ulg`, topic `event`; the names from the
//! observer's decode in `wire/events.jsonl`). [`event_message`] builds the MAVLink message
//! (the `mavlink` crate's common dialect has EVENT: id 410, CRC_EXTRA 160, 53 bytes).
//!
//! ## Why
//! The stack's receiver must meet the same traffic as from the real autopilot: no STATUSTEXT,
//! EVENT frames it may not decode.

use mavlink::dialects::common::{MavMessage, EVENT_DATA};

/// An event the simulated PX4 reports, with the figures PX4 put in its arguments.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Px4Event {
    /// `commander_arming_check_summary` + the mode/health reports PX4 sends with it (five
    /// events); `offboard_lost` adds `check_modes_offboard_signal_lost` "No offboard signal".
    ArmingCheckReport {
        /// The report after the setpoint stream stopped (sigint_midflight, 22.42 s).
        offboard_lost: bool,
    },
    /// `commander_armed_by` "Armed by external command".
    ArmedByExternalCommand,
    /// `commander_takeoff_detected` "Takeoff detected".
    TakeoffDetected,
    /// `commander_failsafe_enter_generic` "Failsafe activated: switching to RTL".
    FailsafeRtl,
    /// `vrtl_return_at` "RTL: start return at {alt AMSL} ({height} above destination)".
    RtlReturnAt {
        /// Return altitude AMSL [m].
        return_amsl_m: f64,
        /// Return height above the destination [m].
        above_destination_m: f64,
    },
    /// "RTL: land at destination".
    RtlLandAtDestination,
    /// "Landing at current position" (NAV_LAND accepted).
    LandingAtCurrentPosition,
    /// "Landing detected".
    LandingDetected,
    /// "Disarmed by landing".
    DisarmedByLanding,
    /// "Connection to mission computer lost".
    MissionComputerLost,
}

/// One EVENT as it goes on the wire: PX4's event id, log levels and arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventRecord {
    /// PX4 event id (from its event metadata).
    pub id: u32,
    /// Log levels: internal in the high nibble, external in the low one.
    pub log_levels: u8,
    /// Arguments, little-endian, zero-padded.
    pub arguments: [u8; 40],
}

/// PX4 event ids seen in the real flights (`px4.ulg`, topic `event`, field `id`).
pub mod ids {
    /// `commander_arming_check_summary`.
    pub const ARMING_CHECK_SUMMARY: u32 = 27_825_120;
    /// `check_modes_offboard_signal_lost` "No offboard signal".
    pub const NO_OFFBOARD_SIGNAL: u32 = 28_241_790;
    /// `check_modes_mission` "No valid mission available".
    pub const NO_VALID_MISSION: u32 = 17_154_777;
    /// `check_modes_manual_control` "No manual control input".
    pub const NO_MANUAL_CONTROL: u32 = 17_231_145;
    /// `check_rc_dl_no_dllink` "No connection to the ground control station".
    pub const NO_GCS_LINK: u32 = 23_579_003;
    /// `commander_health_summary`.
    pub const HEALTH_SUMMARY: u32 = 18_691_879;
    /// `commander_armed_by`.
    pub const ARMED_BY: u32 = 26_266_355;
    /// `commander_takeoff_detected`.
    pub const TAKEOFF_DETECTED: u32 = 21_054_825;
    /// `commander_failsafe_enter_generic`.
    pub const FAILSAFE_ENTER: u32 = 31_382_480;
    /// `vrtl_return_at`.
    pub const RTL_RETURN_AT: u32 = 22_161_044;
    /// "RTL: land at destination".
    pub const RTL_LAND_AT_DESTINATION: u32 = 16_962_474;
    /// "Landing at current position".
    pub const LANDING_AT_CURRENT_POSITION: u32 = 20_099_806;
    /// "Landing detected".
    pub const LANDING_DETECTED: u32 = 26_622_124;
    /// "Disarmed by landing".
    pub const DISARMED_BY_LANDING: u32 = 32_794_487;
    /// "Connection to mission computer lost".
    pub const MISSION_COMPUTER_LOST: u32 = 27_900_317;
}

fn record(id: u32, log_levels: u8, args: &[u8]) -> EventRecord {
    let mut arguments = [0u8; 40];
    let n = args.len().min(40);
    arguments[..n].copy_from_slice(&args[..n]);
    EventRecord {
        id,
        log_levels,
        arguments,
    }
}

/// The arming-check summary arguments PX4 sent (all four flights): all checks well, and with
/// bit 4 of byte 3 when the offboard signal is gone.
fn summary_args(offboard_lost: bool) -> [u8; 17] {
    let third = if offboard_lost { 58 } else { 122 };
    [
        0,
        0,
        0,
        if offboard_lost { 16 } else { 0 },
        0,
        128,
        0,
        0,
        0,
        176,
        third,
        127,
        128,
        176,
        third,
        127,
        128,
    ]
}

impl Px4Event {
    /// The EVENT records this event puts on the wire, in PX4's order (at most 6).
    pub fn records(&self) -> impl Iterator<Item = EventRecord> {
        let mut out = [None; 6];
        match *self {
            Px4Event::ArmingCheckReport { offboard_lost } => {
                let mut k = 0;
                let mut push = |r| {
                    out[k] = Some(r);
                    k += 1;
                };
                push(record(
                    ids::ARMING_CHECK_SUMMARY,
                    136,
                    &summary_args(offboard_lost),
                ));
                if offboard_lost {
                    push(record(ids::NO_OFFBOARD_SIGNAL, 51, &[0, 64, 0, 0, 20]));
                }
                push(record(ids::NO_VALID_MISSION, 102, &[8, 0, 0, 0, 20]));
                push(record(ids::NO_MANUAL_CONTROL, 68, &[255, 255, 255, 255, 7]));
                push(record(ids::NO_GCS_LINK, 102, &[255, 255, 255, 255, 12]));
                push(record(ids::HEALTH_SUMMARY, 136, &[0, 10, 12, 2, 56]));
            }
            Px4Event::ArmedByExternalCommand => out[0] = Some(record(ids::ARMED_BY, 102, &[4])),
            Px4Event::TakeoffDetected => out[0] = Some(record(ids::TAKEOFF_DETECTED, 102, &[])),
            Px4Event::FailsafeRtl => {
                out[0] = Some(record(ids::FAILSAFE_ENTER, 66, &[0, 0, 6, 0, 6]));
            }
            Px4Event::RtlReturnAt {
                return_amsl_m,
                above_destination_m,
            } => {
                let mut args = [0u8; 6];
                args[..4].copy_from_slice(&(return_amsl_m.round() as i32).to_le_bytes());
                args[4..].copy_from_slice(&(above_destination_m.round() as i16).to_le_bytes());
                out[0] = Some(record(ids::RTL_RETURN_AT, 102, &args));
            }
            Px4Event::RtlLandAtDestination => {
                out[0] = Some(record(ids::RTL_LAND_AT_DESTINATION, 102, &[]));
            }
            Px4Event::LandingAtCurrentPosition => {
                out[0] = Some(record(ids::LANDING_AT_CURRENT_POSITION, 102, &[]));
            }
            Px4Event::LandingDetected => out[0] = Some(record(ids::LANDING_DETECTED, 102, &[])),
            Px4Event::DisarmedByLanding => {
                out[0] = Some(record(ids::DISARMED_BY_LANDING, 102, &[6]));
            }
            Px4Event::MissionComputerLost => {
                out[0] = Some(record(ids::MISSION_COMPUTER_LOST, 34, &[]));
            }
        }
        out.into_iter().flatten()
    }
}

/// The MAVLink EVENT message of `rec`, broadcast (destination system and component 0, as PX4
/// sends its events), stamped `time_boot_ms`, with PX4's per-component `sequence`.
pub fn event_message(rec: &EventRecord, time_boot_ms: u32, sequence: u16) -> MavMessage {
    MavMessage::EVENT(EVENT_DATA {
        id: rec.id,
        event_time_boot_ms: time_boot_ms,
        sequence,
        destination_component: 0,
        destination_system: 0,
        log_levels: rec.log_levels,
        arguments: rec.arguments,
    })
}
