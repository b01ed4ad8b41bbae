//! The typed vehicle state decoded from telemetry ([`VehicleState`]), in ENU/FLU.
//!
//! `VehicleState` is `Copy` and fixed-size so it can live in a seqlock or triple-buffer slot.
//! Every group carries the vehicle's boot time of the message it came from (`time_boot_ms`) and
//! our monotonic receive time (`rx_ns`, as handed to [`crate::Link::poll`]).

use nalgebra::UnitQuaternion;

use crate::frames::Vec3;

/// PX4 flight mode, decoded from HEARTBEAT `custom_mode` (main mode byte 2, sub mode byte 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Px4Mode {
    /// No heartbeat seen yet.
    #[default]
    Unknown,
    /// Main mode 1.
    Manual,
    /// Main mode 2.
    Altctl,
    /// Main mode 3.
    Posctl,
    /// Main mode 4, sub mode 1.
    AutoReady,
    /// Main mode 4, sub mode 2.
    AutoTakeoff,
    /// Main mode 4, sub mode 3.
    AutoLoiter,
    /// Main mode 4, sub mode 4.
    AutoMission,
    /// Main mode 4, sub mode 5.
    AutoRtl,
    /// Main mode 4, sub mode 6.
    AutoLand,
    /// Main mode 4, sub mode 8.
    AutoFollowTarget,
    /// Main mode 4, sub mode 9.
    AutoPrecland,
    /// Main mode 4 with another sub mode.
    AutoOther(u8),
    /// Main mode 5.
    Acro,
    /// Main mode 6.
    Offboard,
    /// Main mode 7.
    Stabilized,
    /// Main mode 8.
    Rattitude,
    /// Any other main/sub mode pair.
    Other {
        /// Main mode byte.
        main: u8,
        /// Sub mode byte.
        sub: u8,
    },
}

/// PX4 main mode number of OFFBOARD.
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;

impl Px4Mode {
    /// Decodes PX4's `custom_mode`.
    pub fn from_custom_mode(custom_mode: u32) -> Self {
        let main = ((custom_mode >> 16) & 0xFF) as u8;
        let sub = ((custom_mode >> 24) & 0xFF) as u8;
        match main {
            1 => Self::Manual,
            2 => Self::Altctl,
            3 => Self::Posctl,
            4 => match sub {
                1 => Self::AutoReady,
                2 => Self::AutoTakeoff,
                3 => Self::AutoLoiter,
                4 => Self::AutoMission,
                5 => Self::AutoRtl,
                6 => Self::AutoLand,
                8 => Self::AutoFollowTarget,
                9 => Self::AutoPrecland,
                s => Self::AutoOther(s),
            },
            5 => Self::Acro,
            6 => Self::Offboard,
            7 => Self::Stabilized,
            8 => Self::Rattitude,
            m => Self::Other { main: m, sub },
        }
    }

    /// PX4's name of the mode, as QGroundControl shows it (`OFFBOARD`, `AUTO.LAND`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::Unknown => "UNKNOWN",
            Self::Manual => "MANUAL",
            Self::Altctl => "ALTCTL",
            Self::Posctl => "POSCTL",
            Self::AutoReady => "AUTO.READY",
            Self::AutoTakeoff => "AUTO.TAKEOFF",
            Self::AutoLoiter => "AUTO.LOITER",
            Self::AutoMission => "AUTO.MISSION",
            Self::AutoRtl => "AUTO.RTL",
            Self::AutoLand => "AUTO.LAND",
            Self::AutoFollowTarget => "AUTO.FOLLOW_TARGET",
            Self::AutoPrecland => "AUTO.PRECLAND",
            Self::AutoOther(_) => "AUTO.OTHER",
            Self::Acro => "ACRO",
            Self::Offboard => "OFFBOARD",
            Self::Stabilized => "STABILIZED",
            Self::Rattitude => "RATTITUDE",
            Self::Other { .. } => "OTHER",
        }
    }

    /// Encodes back into PX4's `custom_mode` (for simulators and tests).
    pub fn to_custom_mode(self) -> u32 {
        let (main, sub): (u32, u32) = match self {
            Self::Unknown => (0, 0),
            Self::Manual => (1, 0),
            Self::Altctl => (2, 0),
            Self::Posctl => (3, 0),
            Self::AutoReady => (4, 1),
            Self::AutoTakeoff => (4, 2),
            Self::AutoLoiter => (4, 3),
            Self::AutoMission => (4, 4),
            Self::AutoRtl => (4, 5),
            Self::AutoLand => (4, 6),
            Self::AutoFollowTarget => (4, 8),
            Self::AutoPrecland => (4, 9),
            Self::AutoOther(s) => (4, u32::from(s)),
            Self::Acro => (5, 0),
            Self::Offboard => (6, 0),
            Self::Stabilized => (7, 0),
            Self::Rattitude => (8, 0),
            Self::Other { main, sub } => (u32::from(main), u32::from(sub)),
        };
        (main << 16) | (sub << 24)
    }
}

/// Landed state from EXTENDED_SYS_STATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LandedState {
    /// Not reported (0, or no message yet).
    #[default]
    Undefined,
    /// On the ground.
    OnGround,
    /// In the air.
    InAir,
    /// Taking off.
    Takeoff,
    /// Landing.
    Landing,
}

/// Last autopilot HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeartbeatState {
    /// Our receive time of the last autopilot heartbeat [ns, monotonic]; `None` before the first.
    pub rx_ns: Option<u64>,
    /// Armed (base_mode bit 128).
    pub armed: bool,
    /// Decoded PX4 mode.
    pub mode: Px4Mode,
    /// Raw `custom_mode`.
    pub custom_mode: u32,
    /// Raw `system_status` (MAV_STATE).
    pub system_status: u8,
    /// Heartbeats received.
    pub count: u32,
}

/// Position/velocity in world ENU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematics {
    /// Vehicle boot time of the message [ms] (ODOMETRY: time_usec / 1000).
    pub time_boot_ms: u32,
    /// Receive time [ns, monotonic]; `None` before the first message.
    pub rx_ns: Option<u64>,
    /// Position, world ENU [m].
    pub p_enu_m: Vec3,
    /// Velocity, world ENU [m/s].
    pub v_enu_mps: Vec3,
}

/// Attitude and body rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Vehicle boot time of the message [ms].
    pub time_boot_ms: u32,
    /// Receive time [ns, monotonic]; `None` before the first message.
    pub rx_ns: Option<u64>,
    /// Rotation body FLU -> world ENU.
    pub q_enu_flu: UnitQuaternion<f64>,
    /// Body rates about FLU axes [rad/s].
    pub w_flu_radps: Vec3,
}

impl Default for Attitude {
    fn default() -> Self {
        Self {
            time_boot_ms: 0,
            rx_ns: None,
            q_enu_flu: UnitQuaternion::identity(),
            w_flu_radps: Vec3::zeros(),
        }
    }
}

/// Battery from SYS_STATUS.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Battery {
    /// Receive time [ns]; `None` before the first SYS_STATUS.
    pub rx_ns: Option<u64>,
    /// Voltage [V]; `None` when the autopilot does not send it (UINT16_MAX).
    pub voltage_v: Option<f64>,
    /// Current [A]; `None` when not sent (-1).
    pub current_a: Option<f64>,
    /// Remaining [%]; `None` when not sent (-1).
    pub remaining_pct: Option<u8>,
}

/// Last COMMAND_ACK addressed to us (or broadcast).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CommandAck {
    /// Receive time [ns, monotonic].
    pub rx_ns: u64,
    /// MAV_CMD number.
    pub command: u16,
    /// MAV_RESULT number (0 accepted, 1 temporarily rejected, 2 denied, 3 unsupported, 4 failed,
    /// 5 in progress, 6 cancelled).
    pub result: u8,
}

/// The vehicle state as this crate reports it upward: world ENU, body FLU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Last autopilot heartbeat.
    pub heartbeat: HeartbeatState,
    /// From LOCAL_POSITION_NED.
    pub local_position: Kinematics,
    /// From ODOMETRY (position, velocity in world ENU; velocity converted from the body frame
    /// where PX4 sends it in the body frame).
    pub odometry: Kinematics,
    /// From ATTITUDE_QUATERNION.
    pub attitude: Attitude,
    /// From ODOMETRY.
    pub odometry_attitude: Attitude,
    /// From EXTENDED_SYS_STATE.
    pub landed: LandedState,
    /// From SYS_STATUS.
    pub battery: Battery,
    /// Last COMMAND_ACK; `None` before the first.
    pub last_ack: Option<CommandAck>,
    /// Monotonic receive time of the newest accepted autopilot frame of any type.
    pub last_rx_ns: Option<u64>,
}

impl VehicleState {
    /// Armed flag of the last heartbeat.
    pub fn armed(&self) -> bool {
        self.heartbeat.armed
    }

    /// Mode of the last heartbeat.
    pub fn mode(&self) -> Px4Mode {
        self.heartbeat.mode
    }

    /// True when no autopilot heartbeat arrived within `timeout_ns` of `now_ns` (or never).
    pub fn heartbeat_lost(&self, now_ns: u64, timeout_ns: u64) -> bool {
        match self.heartbeat.rx_ns {
            None => true,
            Some(t) => now_ns.saturating_sub(t) > timeout_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_round_trip() {
        assert_eq!(Px4Mode::from_custom_mode(0x0006_0000), Px4Mode::Offboard);
        // From the PX4 SITL capture: 50593792 = AUTO_LOITER.
        assert_eq!(Px4Mode::from_custom_mode(50_593_792), Px4Mode::AutoLoiter);
        for m in [
            Px4Mode::Manual,
            Px4Mode::AutoLand,
            Px4Mode::Offboard,
            Px4Mode::AutoOther(7),
            Px4Mode::Other { main: 9, sub: 1 },
        ] {
            assert_eq!(Px4Mode::from_custom_mode(m.to_custom_mode()), m);
        }
    }
}
