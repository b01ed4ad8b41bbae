//! Our own heartbeat: identity as an onboard computer, state reflecting the stack's health.

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};

/// The stack's health as the heartbeat reports it (MAV_STATE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Health {
    /// Starting up.
    Boot,
    /// Ready, not commanding.
    Standby,
    /// Running normally.
    #[default]
    Active,
    /// A fault the stack is handling (e.g. planner over budget, stale odometry).
    Critical,
    /// The stack has lost control of its own behaviour.
    Emergency,
}

impl Health {
    /// The MAV_STATE value.
    pub fn mav_state(self) -> MavState {
        match self {
            Self::Boot => MavState::MAV_STATE_BOOT,
            Self::Standby => MavState::MAV_STATE_STANDBY,
            Self::Active => MavState::MAV_STATE_ACTIVE,
            Self::Critical => MavState::MAV_STATE_CRITICAL,
            Self::Emergency => MavState::MAV_STATE_EMERGENCY,
        }
    }
}

/// HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER with `health`.
pub fn heartbeat_message(health: Health) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: health.mav_state(),
        mavlink_version: 3,
    })
}
