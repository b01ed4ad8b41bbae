//! Setpoints ([`Setpoint`], ENU) -> SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED.
//!
//! The type_mask sets the "ignore" bit of every field the setpoint leaves out
//! (x 1, y 2, z 4, vx 8, vy 16, vz 32, ax 64, ay 128, az 256, force 512, yaw 1024, yaw_rate 2048);
//! position is always sent, FORCE is never set (PX4 rejects FORCE with acceleration).

use mavlink::dialects::common::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};

use crate::frames::{enu_to_ned, yaw_enu_to_ned, Vec3};

/// Ignore bit: vx.
pub const IGNORE_VX: u16 = 8;
/// Ignore bits: vx, vy, vz.
pub const IGNORE_VEL: u16 = 8 | 16 | 32;
/// Ignore bits: ax, ay, az.
pub const IGNORE_ACC: u16 = 64 | 128 | 256;
/// Ignore bit: yaw.
pub const IGNORE_YAW: u16 = 1024;
/// Ignore bit: yaw rate.
pub const IGNORE_YAW_RATE: u16 = 2048;

/// One trajectory sample for PX4, world ENU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Position, world ENU [m].
    pub p_enu_m: Vec3,
    /// Velocity feed-forward, world ENU [m/s].
    pub v_enu_mps: Option<Vec3>,
    /// Acceleration feed-forward, world ENU [m/s^2].
    pub a_enu_mps2: Option<Vec3>,
    /// Yaw, ENU (0 = east, counter-clockwise) [rad].
    pub yaw_enu_rad: Option<f64>,
    /// Yaw rate about world up [rad/s].
    pub yaw_rate_enu_radps: Option<f64>,
}

/// A setpoint field is not finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("setpoint field {0} is not finite")]
pub struct BadSetpoint(pub &'static str);

impl Setpoint {
    /// A position-only setpoint.
    pub fn position(p_enu_m: Vec3) -> Self {
        Self {
            p_enu_m,
            v_enu_mps: None,
            a_enu_mps2: None,
            yaw_enu_rad: None,
            yaw_rate_enu_radps: None,
        }
    }

    /// The type_mask matching the fields present.
    pub fn type_mask(&self) -> u16 {
        let mut m = 0;
        if self.v_enu_mps.is_none() {
            m |= IGNORE_VEL;
        }
        if self.a_enu_mps2.is_none() {
            m |= IGNORE_ACC;
        }
        if self.yaw_enu_rad.is_none() {
            m |= IGNORE_YAW;
        }
        if self.yaw_rate_enu_radps.is_none() {
            m |= IGNORE_YAW_RATE;
        }
        m
    }

    /// Checks every present field is finite.
    ///
    /// # Errors
    /// [`BadSetpoint`] naming the field.
    pub fn validate(&self) -> Result<(), BadSetpoint> {
        let fin = |v: &Vec3| v.iter().all(|x| x.is_finite());
        if !fin(&self.p_enu_m) {
            return Err(BadSetpoint("p_enu_m"));
        }
        if self.v_enu_mps.as_ref().is_some_and(|v| !fin(v)) {
            return Err(BadSetpoint("v_enu_mps"));
        }
        if self.a_enu_mps2.as_ref().is_some_and(|v| !fin(v)) {
            return Err(BadSetpoint("a_enu_mps2"));
        }
        if self.yaw_enu_rad.is_some_and(|y| !y.is_finite()) {
            return Err(BadSetpoint("yaw_enu_rad"));
        }
        if self.yaw_rate_enu_radps.is_some_and(|y| !y.is_finite()) {
            return Err(BadSetpoint("yaw_rate_enu_radps"));
        }
        Ok(())
    }

    /// The MAVLink message (NED); ignored fields are sent as 0.
    pub fn to_message(
        &self,
        time_boot_ms: u32,
        target_system: u8,
        target_component: u8,
    ) -> MavMessage {
        let p = enu_to_ned(&self.p_enu_m);
        let v = self
            .v_enu_mps
            .map(|v| enu_to_ned(&v))
            .unwrap_or_else(Vec3::zeros);
        let a = self
            .a_enu_mps2
            .map(|a| enu_to_ned(&a))
            .unwrap_or_else(Vec3::zeros);
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            afx: a.x as f32,
            afy: a.y as f32,
            afz: a.z as f32,
            yaw: self.yaw_enu_rad.map(yaw_enu_to_ned).unwrap_or(0.0) as f32,
            // ENU yaw rate is about up, NED yaw rate about down.
            yaw_rate: self.yaw_rate_enu_radps.map(|r| -r).unwrap_or(0.0) as f32,
            type_mask: PositionTargetTypemask::from_bits_truncate(self.type_mask()),
            target_system,
            target_component,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_match_px4_capture() {
        // setpoints.csv: 2552 = position + yaw, 2048 = pos+vel+acc+yaw, 3072 = pos+vel+acc.
        let mut sp = Setpoint::position(Vec3::new(0.0, 0.0, 3.0));
        sp.yaw_enu_rad = Some(0.0);
        assert_eq!(sp.type_mask(), 2552);
        sp.v_enu_mps = Some(Vec3::zeros());
        sp.a_enu_mps2 = Some(Vec3::zeros());
        assert_eq!(sp.type_mask(), 2048);
        sp.yaw_enu_rad = None;
        assert_eq!(sp.type_mask(), 3072);
    }

    #[test]
    fn message_is_ned() {
        let sp = Setpoint {
            p_enu_m: Vec3::new(1.0, 2.0, 3.0),
            v_enu_mps: Some(Vec3::new(0.1, 0.2, 0.3)),
            a_enu_mps2: None,
            yaw_enu_rad: Some(std::f64::consts::FRAC_PI_2),
            yaw_rate_enu_radps: Some(0.5),
        };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = sp.to_message(5, 1, 1) else {
            panic!()
        };
        assert_eq!((m.x, m.y, m.z), (2.0, 1.0, -3.0));
        assert_eq!((m.vx, m.vy, m.vz), (0.2, 0.1, -0.3));
        assert!(m.yaw.abs() < 1e-6);
        assert_eq!(m.yaw_rate, -0.5);
        assert_eq!(m.type_mask.bits(), IGNORE_ACC);
        assert!(Setpoint::position(Vec3::new(f64::NAN, 0.0, 0.0))
            .validate()
            .is_err());
    }
}
