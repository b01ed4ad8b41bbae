//! Closed-form motion primitives the executive flies without the optimiser: hold a point, a
//! straight line with a trapezoidal speed profile (take-off, landing, the no-planner ablation),
//! and a constant-deceleration brake.
//!
//! ## Why here
//! These are the trajectories of the mission layer and of the failsafe overrides. They must be
//! available when the planner is not (failed, over budget, disabled), so they live beside the
//! executive, are `Copy`, allocate nothing and cannot fail.

use planner::profile::Trapezoid;
use planner::Vec3;

/// One sample of a trajectory: what a setpoint carries (world ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSample {
    /// Position, ENU, m.
    pub p_enu_m: Vec3,
    /// Velocity, ENU, m/s.
    pub v_enu_mps: Vec3,
    /// Acceleration, ENU, m/s^2.
    pub a_enu_mps2: Vec3,
    /// Yaw about ENU up, from east, rad.
    pub yaw_enu_rad: f64,
}

impl MotionSample {
    /// At rest at `p_enu_m`.
    pub fn at_rest(p_enu_m: Vec3, yaw_enu_rad: f64) -> MotionSample {
        MotionSample {
            p_enu_m,
            v_enu_mps: Vec3::zeros(),
            a_enu_mps2: Vec3::zeros(),
            yaw_enu_rad,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.p_enu_m.iter().all(|x| x.is_finite())
            && self.v_enu_mps.iter().all(|x| x.is_finite())
            && self.a_enu_mps2.iter().all(|x| x.is_finite())
            && self.yaw_enu_rad.is_finite()
    }
}

/// A straight line from `from` to `to` with a trapezoidal (or triangular) speed profile,
/// starting and ending at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineMotion {
    from_enu_m: Vec3,
    dir: Vec3,
    length_m: f64,
    profile: Trapezoid,
    yaw_enu_rad: f64,
}

impl LineMotion {
    /// A line at most `v_max_mps` fast with `a_max_mps2` ramps. Non-positive or non-finite
    /// limits are replaced by 0.1 (the line still ends, slowly) rather than panicking.
    pub fn new(
        from_enu_m: Vec3,
        to_enu_m: Vec3,
        v_max_mps: f64,
        a_max_mps2: f64,
        yaw_enu_rad: f64,
    ) -> LineMotion {
        let v_max = if v_max_mps.is_finite() && v_max_mps > 0.0 {
            v_max_mps
        } else {
            0.1
        };
        let a_max = if a_max_mps2.is_finite() && a_max_mps2 > 0.0 {
            a_max_mps2
        } else {
            0.1
        };
        let d = to_enu_m - from_enu_m;
        let length_m = d.norm();
        let dir = if length_m > 1e-9 {
            d / length_m
        } else {
            Vec3::zeros()
        };
        // from rest to rest; triangular when the line is too short to reach v_max
        LineMotion {
            from_enu_m,
            dir,
            length_m,
            profile: Trapezoid::new(length_m, 0.0, v_max, a_max),
            yaw_enu_rad,
        }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.profile.duration_s()
    }

    /// End point.
    pub fn end_enu_m(&self) -> Vec3 {
        self.from_enu_m + self.dir * self.length_m
    }

    /// Sample at `t_s` after the start (clamped to [0, duration]).
    pub fn sample(&self, t_s: f64) -> MotionSample {
        let (s, v, a) = self.profile.sample(t_s);
        MotionSample {
            p_enu_m: self.from_enu_m + self.dir * s.min(self.length_m),
            v_enu_mps: self.dir * v,
            a_enu_mps2: self.dir * a,
            yaw_enu_rad: self.yaw_enu_rad,
        }
    }
}

/// Constant deceleration along the current velocity until at rest, then hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeMotion {
    p0_enu_m: Vec3,
    v0_enu_mps: Vec3,
    decel_mps2: f64,
    t_stop_s: f64,
    yaw_enu_rad: f64,
}

impl BrakeMotion {
    /// Brake from (`p0`, `v0`) at `a_max_mps2`.
    pub fn new(p0_enu_m: Vec3, v0_enu_mps: Vec3, a_max_mps2: f64, yaw_enu_rad: f64) -> BrakeMotion {
        let a = if a_max_mps2.is_finite() && a_max_mps2 > 0.0 {
            a_max_mps2
        } else {
            1.0
        };
        let speed = v0_enu_mps.norm();
        let v0 = if speed.is_finite() {
            v0_enu_mps
        } else {
            Vec3::zeros()
        };
        BrakeMotion {
            p0_enu_m,
            v0_enu_mps: v0,
            decel_mps2: a,
            t_stop_s: if speed.is_finite() { speed / a } else { 0.0 },
            yaw_enu_rad,
        }
    }

    /// Time to stop, s.
    pub fn duration_s(&self) -> f64 {
        self.t_stop_s
    }

    /// Where it comes to rest.
    pub fn stop_enu_m(&self) -> Vec3 {
        self.sample(self.t_stop_s).p_enu_m
    }

    /// Sample at `t_s` after the brake began.
    pub fn sample(&self, t_s: f64) -> MotionSample {
        let t = if t_s.is_finite() {
            t_s.clamp(0.0, self.t_stop_s)
        } else {
            0.0
        };
        let speed = self.v0_enu_mps.norm();
        if speed < 1e-9 {
            return MotionSample::at_rest(self.p0_enu_m, self.yaw_enu_rad);
        }
        let dir = self.v0_enu_mps / speed;
        let v = (speed - self.decel_mps2 * t).max(0.0);
        let s = speed * t - 0.5 * self.decel_mps2 * t * t;
        let a = if t < self.t_stop_s {
            -self.decel_mps2
        } else {
            0.0
        };
        MotionSample {
            p_enu_m: self.p0_enu_m + dir * s,
            v_enu_mps: dir * v,
            a_enu_mps2: dir * a,
            yaw_enu_rad: self.yaw_enu_rad,
        }
    }
}

/// One of the closed-form motions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Hold a point.
    Hold(MotionSample),
    /// A straight line.
    Line(LineMotion),
    /// A brake to rest.
    Brake(BrakeMotion),
}

impl Motion {
    /// Sample at `t_s` after it began.
    pub fn sample(&self, t_s: f64) -> MotionSample {
        match self {
            Motion::Hold(s) => *s,
            Motion::Line(l) => l.sample(t_s),
            Motion::Brake(b) => b.sample(t_s),
        }
    }

    /// Duration, s (0 for a hold).
    pub fn duration_s(&self) -> f64 {
        match self {
            Motion::Hold(_) => 0.0,
            Motion::Line(l) => l.duration_s(),
            Motion::Brake(b) => b.duration_s(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_reaches_its_end_within_limits() {
        let l = LineMotion::new(Vec3::zeros(), Vec3::new(0.0, 0.0, 3.0), 1.0, 2.0, 0.5);
        assert!((l.duration_s() - 3.5).abs() < 1e-9, "{}", l.duration_s());
        let mut t = 0.0;
        while t < l.duration_s() {
            let s = l.sample(t);
            assert!(s.v_enu_mps.norm() <= 1.0 + 1e-9);
            assert!(s.a_enu_mps2.norm() <= 2.0 + 1e-9);
            t += 0.01;
        }
        let end = l.sample(100.0);
        assert!((end.p_enu_m - Vec3::new(0.0, 0.0, 3.0)).norm() < 1e-9);
        assert_eq!(end.v_enu_mps, Vec3::zeros());
        // a short line is triangular
        let short = LineMotion::new(Vec3::zeros(), Vec3::new(0.1, 0.0, 0.0), 5.0, 1.0, 0.0);
        assert!((short.sample(short.duration_s()).p_enu_m.x - 0.1).abs() < 1e-9);
        assert!(short.sample(short.duration_s() / 2.0).v_enu_mps.x < 5.0);
    }

    #[test]
    fn brake_stops_at_v_squared_over_two_a() {
        let b = BrakeMotion::new(Vec3::zeros(), Vec3::new(2.0, 0.0, 0.0), 4.0, 0.0);
        assert!((b.duration_s() - 0.5).abs() < 1e-12);
        assert!((b.stop_enu_m().x - 0.5).abs() < 1e-12);
        assert_eq!(b.sample(10.0).v_enu_mps, Vec3::zeros());
        let nan = BrakeMotion::new(Vec3::zeros(), Vec3::new(f64::NAN, 0.0, 0.0), 4.0, 0.0);
        assert!(nan.sample(0.1).is_finite());
    }
}
