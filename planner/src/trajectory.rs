//! The planner's product: a uniform cubic B-spline in a fixed-capacity buffer, sampled into
//! setpoints by the real-time loop.
//!
//! `Clone` copies a fixed array (no heap), so the loop can keep the last good trajectory and the
//! failsafes ([`Trajectory::hold`], [`Trajectory::brake`]) are built without allocation.

use crate::bspline;
use crate::params::MAX_CONTROL_POINTS;
use crate::Vec3;
use heapless::Vec as HVec;

/// One setpoint of a trajectory (ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    /// Position, m.
    pub p_enu_m: Vec3,
    /// Velocity, m/s.
    pub v_enu_mps: Vec3,
    /// Acceleration, m/s^2.
    pub a_enu_mps2: Vec3,
    /// Jerk, m/s^3.
    pub j_enu_mps3: Vec3,
}

/// A uniform cubic B-spline trajectory starting at t = 0 (the replan's start).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    cps: HVec<Vec3, MAX_CONTROL_POINTS>,
    dt_s: f64,
}

/// Speed below which [`Trajectory::yaw_along`] holds the last heading, m/s.
pub const YAW_HOLD_SPEED_MPS: f64 = 0.1;

impl Trajectory {
    /// A trajectory from control points and knot span. `None` if fewer than 4 or more than
    /// [`MAX_CONTROL_POINTS`] points, a non-finite point, or `dt_s` not positive and finite.
    pub fn from_control_points(cps: &[Vec3], dt_s: f64) -> Option<Self> {
        if cps.len() < 4 || !(dt_s > 0.0 && dt_s.is_finite()) {
            return None;
        }
        if !cps.iter().all(|p| p.iter().all(|c| c.is_finite())) {
            return None;
        }
        let mut v = HVec::new();
        v.extend_from_slice(cps).ok()?;
        Some(Self { cps: v, dt_s })
    }

    /// Hover at `p_enu_m`: every sample is `p_enu_m` at rest (duration 1 s, then held).
    pub fn hold(p_enu_m: Vec3) -> Self {
        let mut cps = HVec::new();
        for _ in 0..4 {
            // Capacity is far above 4.
            let _ = cps.push(p_enu_m);
        }
        Self { cps, dt_s: 1.0 }
    }

    /// Decelerate at `a_max_mps2` along the current velocity to rest, then hold. The current
    /// acceleration is not matched (a failsafe takes over with a step in acceleration).
    /// Non-finite input or a non-positive `a_max_mps2` gives [`Trajectory::hold`] at the start
    /// position (or the origin if that is not finite either).
    pub fn brake(start: &crate::StartState, a_max_mps2: f64) -> Self {
        let p0 = start.p_enu_m;
        if !p0.iter().all(|c| c.is_finite()) {
            return Self::hold(Vec3::zeros());
        }
        let v0 = start.v_enu_mps;
        let speed = v0.norm();
        if !speed.is_finite() || speed < 1e-6 || !(a_max_mps2 > 0.0 && a_max_mps2.is_finite()) {
            return Self::hold(p0);
        }
        let t_stop = speed / a_max_mps2;
        let acc = -v0 / speed * a_max_mps2;
        const SEGMENTS: usize = 4;
        let dt = t_stop / SEGMENTS as f64;
        let mut cps = [Vec3::zeros(); SEGMENTS + 3];
        bspline::fit_polynomial(&mut cps, dt, |t| (p0 + v0 * t + acc * (0.5 * t * t), acc));
        Self::from_control_points(&cps, dt).unwrap_or_else(|| Self::hold(p0))
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        bspline::duration_s(self.cps.len(), self.dt_s)
    }

    /// Knot span, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Control points, ENU m.
    pub fn control_points(&self) -> &[Vec3] {
        &self.cps
    }

    /// The setpoint at `t_s` (clamped below at 0). Past the end: the final position, zero
    /// velocity, acceleration and jerk.
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        let t_end = self.duration_s();
        let s = bspline::evaluate(&self.cps, self.dt_s, t_s.max(0.0).min(t_end));
        if t_s.is_nan() || t_s > t_end {
            return TrajectorySample {
                p_enu_m: s.p,
                v_enu_mps: Vec3::zeros(),
                a_enu_mps2: Vec3::zeros(),
                j_enu_mps3: Vec3::zeros(),
            };
        }
        TrajectorySample {
            p_enu_m: s.p,
            v_enu_mps: s.v,
            a_enu_mps2: s.a,
            j_enu_mps3: s.j,
        }
    }

    /// Heading (rad, ENU: 0 = east, counter-clockwise) of the horizontal velocity at `t_s`. Where
    /// the vehicle is slower than [`YAW_HOLD_SPEED_MPS`] the heading of the latest earlier time it
    /// was faster is held; `fallback_yaw_rad` if it never was.
    pub fn yaw_along(&self, t_s: f64, fallback_yaw_rad: f64) -> f64 {
        let t_end = self.duration_s();
        let step = (self.dt_s / 4.0).max(1e-3);
        let mut t = if t_s.is_finite() {
            t_s.clamp(0.0, t_end)
        } else {
            0.0
        };
        // Bounded walk back: at most 4 samples per knot span.
        let max_steps = 4 * self.cps.len() + 4;
        for _ in 0..max_steps {
            let v = bspline::evaluate(&self.cps, self.dt_s, t).v;
            if v.x.hypot(v.y) >= YAW_HOLD_SPEED_MPS {
                return v.y.atan2(v.x);
            }
            if t <= 0.0 {
                break;
            }
            t = (t - step).max(0.0);
        }
        fallback_yaw_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StartState;

    #[test]
    fn hold_is_at_rest() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        let t = Trajectory::hold(p);
        for ts in [0.0, 0.5, 1.0, 5.0] {
            let s = t.sample(ts);
            assert!((s.p_enu_m - p).norm() < 1e-12);
            assert!(s.v_enu_mps.norm() < 1e-12);
        }
        assert_eq!(t.yaw_along(0.3, 0.7), 0.7);
    }

    #[test]
    fn brake_stops_along_velocity() {
        let st = StartState {
            p_enu_m: Vec3::new(0.0, 0.0, 2.0),
            v_enu_mps: Vec3::new(2.0, 0.0, 0.0),
            a_enu_mps2: Vec3::new(0.0, 1.0, 0.0),
        };
        let t = Trajectory::brake(&st, 2.0);
        assert!((t.duration_s() - 1.0).abs() < 1e-12);
        let s0 = t.sample(0.0);
        assert!((s0.v_enu_mps - st.v_enu_mps).norm() < 1e-9);
        let s_end = t.sample(1.0);
        assert!(s_end.v_enu_mps.norm() < 1e-9);
        assert!((s_end.p_enu_m - Vec3::new(1.0, 0.0, 2.0)).norm() < 1e-9);
        let after = t.sample(3.0);
        assert!((after.p_enu_m - s_end.p_enu_m).norm() < 1e-12);
        assert_eq!(after.a_enu_mps2, Vec3::zeros());
        assert!(t.sample(0.5).a_enu_mps2.norm() <= 2.0 + 1e-9);
        // Heading east while moving, held once stopped.
        assert!(t.yaw_along(0.2, 1.0).abs() < 1e-9);
        assert!(t.yaw_along(10.0, 1.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_control_points() {
        let q = [Vec3::zeros(); 3];
        assert!(Trajectory::from_control_points(&q, 0.1).is_none());
        let q = [Vec3::zeros(); 5];
        assert!(Trajectory::from_control_points(&q, 0.0).is_none());
        assert!(Trajectory::from_control_points(&[Vec3::zeros(); 200], 0.1).is_none());
        let mut q = [Vec3::zeros(); 5];
        q[2].x = f64::INFINITY;
        assert!(Trajectory::from_control_points(&q, 0.1).is_none());
    }
}
