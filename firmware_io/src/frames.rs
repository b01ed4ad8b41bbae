//! Frame conversions at the wire: world ENU <-> PX4 local NED, body FLU <-> FRD, quaternions.
//!
//! ## Why here
//! Everything above this crate is ENU (world) and FLU (body); PX4 speaks NED/FRD. The conversion
//! lives in exactly one place so no other crate ever sees an NED number.
//!
//! ENU -> NED swaps x and y and negates z (`x_ned = y_enu`, `y_ned = x_enu`, `z_ned = -z_enu`); the
//! same map takes NED back to ENU. FLU -> FRD negates y and z. Yaw: `yaw_ned = pi/2 - yaw_enu`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A 3-vector of f64 (the frame is in the name of every binding that holds one).
pub type Vec3 = Vector3<f64>;

/// World ENU vector -> PX4 local NED vector (and back: the map is its own inverse).
#[inline]
pub fn enu_to_ned(v_enu: &Vec3) -> Vec3 {
    Vec3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// PX4 local NED vector -> world ENU vector.
#[inline]
pub fn ned_to_enu(v_ned: &Vec3) -> Vec3 {
    Vec3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// Body FRD vector (e.g. PX4 body rates) -> body FLU vector (and back).
#[inline]
pub fn frd_to_flu(v_frd: &Vec3) -> Vec3 {
    Vec3::new(v_frd.x, -v_frd.y, -v_frd.z)
}

/// Wraps an angle to (-pi, pi].
#[inline]
pub fn wrap_pi(a_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = a_rad % two_pi;
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

/// ENU yaw (0 = east, counter-clockwise) -> NED yaw (0 = north, clockwise), wrapped to (-pi, pi].
#[inline]
pub fn yaw_enu_to_ned(yaw_enu_rad: f64) -> f64 {
    wrap_pi(std::f64::consts::FRAC_PI_2 - yaw_enu_rad)
}

/// NED yaw -> ENU yaw, wrapped to (-pi, pi].
#[inline]
pub fn yaw_ned_to_enu(yaw_ned_rad: f64) -> f64 {
    wrap_pi(std::f64::consts::FRAC_PI_2 - yaw_ned_rad)
}

/// PX4 attitude (rotation body FRD -> world NED, as w,x,y,z) -> rotation body FLU -> world ENU.
///
/// `q_enu_flu = q_enu_ned * q_ned_frd * q_frd_flu`, where `q_enu_ned` is the rotation taking NED
/// coordinates to ENU coordinates and `q_frd_flu` the one taking FLU to FRD (pi about x).
pub fn q_ned_frd_to_enu_flu(w: f64, x: f64, y: f64, z: f64) -> UnitQuaternion<f64> {
    let q_ned_frd = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    // NED -> ENU: the matrix [[0,1,0],[1,0,0],[0,0,-1]] = rotation of pi about (1,1,0)/sqrt2.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let q_enu_ned = UnitQuaternion::from_quaternion(Quaternion::new(0.0, h, h, 0.0));
    // FLU -> FRD: rotation of pi about x.
    let q_frd_flu = UnitQuaternion::from_quaternion(Quaternion::new(0.0, 1.0, 0.0, 0.0));
    q_enu_ned * q_ned_frd * q_frd_flu
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_round_trip() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        let n = enu_to_ned(&p);
        assert_eq!(n, Vec3::new(2.0, 1.0, -3.0));
        assert_eq!(ned_to_enu(&n), p);
    }

    #[test]
    fn yaw_conventions() {
        // Facing north: ENU yaw pi/2, NED yaw 0. Facing east: ENU 0, NED pi/2.
        assert!(yaw_enu_to_ned(std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((yaw_enu_to_ned(0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        for k in -20..20 {
            let y = k as f64 * 0.37;
            let back = yaw_ned_to_enu(yaw_enu_to_ned(y));
            assert!(wrap_pi(back - y).abs() < 1e-12);
            assert!(yaw_enu_to_ned(y) > -std::f64::consts::PI - 1e-12);
            assert!(yaw_enu_to_ned(y) <= std::f64::consts::PI + 1e-12);
        }
    }

    #[test]
    fn attitude_level_north_is_enu_yaw_half_pi() {
        // PX4 identity attitude: body x forward = north, level.
        let q = q_ned_frd_to_enu_flu(1.0, 0.0, 0.0, 0.0);
        let fwd_enu = q * Vec3::x();
        assert!((fwd_enu - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        let up_enu = q * Vec3::z();
        assert!((up_enu - Vec3::z()).norm() < 1e-12);
        // PX4 yaw 90 deg (facing east): ENU forward = +x.
        let s = std::f64::consts::FRAC_PI_4;
        let q = q_ned_frd_to_enu_flu(s.cos(), 0.0, 0.0, s.sin());
        assert!((q * Vec3::x() - Vec3::x()).norm() < 1e-12);
        let (_, _, yaw) = q.euler_angles();
        assert!((yaw - yaw_ned_to_enu(std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
    }
}
