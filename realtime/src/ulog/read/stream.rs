//! The ENU/FLU state stream built from a log's local position and attitude: the one place the
//! replay converts PX4's NED/FRD into the stack's frames.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::UlogStreams;

/// One vehicle state on the log's clock, world ENU, body FLU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// Log timestamp, µs since PX4 boot.
    pub t_us: u64,
    /// Position ENU (m).
    pub p_enu_m: Vector3<f64>,
    /// Velocity ENU (m/s); zero where the log has none.
    pub v_enu_mps: Vector3<f64>,
    /// Acceleration ENU (m/s^2), where logged.
    pub a_enu_mps2: Option<Vector3<f64>>,
    /// Yaw about ENU up, from east, counter-clockwise (rad): from the attitude where present,
    /// else from the local position's heading.
    pub yaw_enu_rad: Option<f64>,
    /// Attitude body FLU -> world ENU: the latest `vehicle_attitude` at or before `t_us`.
    pub q_enu_flu: Option<UnitQuaternion<f64>>,
    /// Horizontal position valid (`xy_valid`; `true` where the log has no such field) and finite.
    pub xy_valid: bool,
    /// Vertical position valid (`z_valid`; `true` where absent) and finite.
    pub z_valid: bool,
}

/// NED -> ENU for a position, velocity or acceleration: (y, x, -z).
pub fn ned_to_enu(v_ned: [f64; 3]) -> Vector3<f64> {
    firmware_io::frames::ned_to_enu(&Vector3::from(v_ned))
}

/// Converts PX4's attitude (FRD body -> NED world, w x y z) to FLU body -> ENU world.
/// `None` when the quaternion is not finite or has (near) zero norm.
pub fn q_ned_frd_to_enu_flu(q_wxyz: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    if q_wxyz.iter().any(|c| !c.is_finite()) {
        return None;
    }
    let q = nalgebra::Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    let n = q.norm();
    if n < 1e-6 {
        return None;
    }
    let r_ned_frd = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    let r_enu_ned = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    let r_frd_flu = Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    Some(UnitQuaternion::from_rotation_matrix(
        &(r_enu_ned * r_ned_frd * r_frd_flu),
    ))
}

/// Yaw of a FLU->ENU attitude: the heading of the body x axis in the ENU x-y plane.
fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x_body = q * Vector3::x();
    x_body.y.atan2(x_body.x)
}

/// Wraps an angle to (-pi, pi].
fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// Merges the local position and attitude streams into one state per `vehicle_local_position`
/// sample (time-ordered), each carrying the latest attitude at or before its timestamp.
pub fn state_stream(log: &UlogStreams) -> Vec<StateSample> {
    let mut out = Vec::with_capacity(log.local_position.len());
    let mut att_idx = 0usize;
    let mut q_latest: Option<UnitQuaternion<f64>> = None;
    for lp in &log.local_position {
        while let Some(a) = log.attitude.get(att_idx) {
            if a.t_us > lp.t_us {
                break;
            }
            if let Some(q) = q_ned_frd_to_enu_flu(a.q_wxyz) {
                q_latest = Some(q);
            }
            att_idx += 1;
        }
        let p_enu_m = ned_to_enu(lp.p_ned_m);
        let finite_xy = p_enu_m.x.is_finite() && p_enu_m.y.is_finite();
        let finite_z = p_enu_m.z.is_finite();
        let v = lp
            .v_ned_mps
            .map(ned_to_enu)
            .filter(|v| v.iter().all(|c| c.is_finite()))
            .unwrap_or_else(Vector3::zeros);
        let yaw_enu_rad = q_latest.as_ref().map(yaw_of).or_else(|| {
            lp.heading_ned_rad
                .filter(|h| h.is_finite())
                .map(|h| wrap_pi(std::f64::consts::FRAC_PI_2 - h))
        });
        out.push(StateSample {
            t_us: lp.t_us,
            p_enu_m,
            v_enu_mps: v,
            a_enu_mps2: lp
                .a_ned_mps2
                .map(ned_to_enu)
                .filter(|a| a.iter().all(|c| c.is_finite())),
            yaw_enu_rad,
            q_enu_flu: q_latest,
            xy_valid: lp.xy_valid.unwrap_or(true) && finite_xy,
            z_valid: lp.z_valid.unwrap_or(true) && finite_z,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ned_enu_swaps_axes_and_flips_z() {
        assert_eq!(ned_to_enu([1.0, 2.0, -3.0]), Vector3::new(2.0, 1.0, 3.0));
    }

    #[test]
    fn identity_ned_attitude_faces_north_in_enu() {
        // PX4 identity: body x (forward) points north = ENU +y, so ENU yaw = +90 degrees.
        let q = q_ned_frd_to_enu_flu([1.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((yaw_of(&q) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Body up (FLU z) points to ENU up.
        assert!(((q * Vector3::z()) - Vector3::z()).norm() < 1e-12);
        // PX4 yaw of 90 degrees (facing east) is ENU yaw 0.
        let h = std::f64::consts::FRAC_PI_4;
        let q_east = q_ned_frd_to_enu_flu([h.cos(), 0.0, 0.0, h.sin()]).unwrap();
        assert!(yaw_of(&q_east).abs() < 1e-12);
        assert!(q_ned_frd_to_enu_flu([0.0; 4]).is_none());
        assert!(q_ned_frd_to_enu_flu([f64::NAN, 0.0, 0.0, 0.0]).is_none());
    }

    #[test]
    fn wrap_keeps_range() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-12);
    }
}
