//! Trapezoidal speed profile along the reference window, used to place the initial control
//! points in time.
//!
//! ## Why
//! A uniform B-spline's speed is set by the spacing of its control points. Spacing them evenly
//! from a standing start asks for an acceleration step the optimiser then spends many iterations
//! (and a time re-allocation) undoing. Placing them at `s(t_i)` of an accelerate-cruise-brake
//! profile (from the current along-path speed to rest at the local goal, at a fraction of a_max)
//! starts L-BFGS near a feasible spline.
//!
//! The same profile times the executive's straight lines (take-off, landing) and the
//! no-planner waypoint follower (`realtime::executive`): one trapezoid in the tree (issue 14).

/// An accelerate / cruise / brake profile over a length, from `v0` to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    v0: f64,
    vp: f64,
    a_up: f64,
    a_down: f64,
    t1: f64,
    t2: f64,
    t3: f64,
    s1: f64,
    s2: f64,
    len: f64,
}

impl Trapezoid {
    /// Profile over `len_m` from speed `v0_mps` (clamped to >= 0), cruising at most at
    /// `v_cruise_mps`, accelerating and braking at `a_mps2` (or harder when `v0` needs it to
    /// stop in time). Degenerate lengths give a zero-length profile.
    pub fn new(len_m: f64, v0_mps: f64, v_cruise_mps: f64, a_mps2: f64) -> Self {
        let l = len_m.max(0.0);
        let v0 = v0_mps.max(0.0).min(v_cruise_mps.max(v0_mps));
        let a = a_mps2.max(1e-6);
        let zero = Self {
            v0: 0.0,
            vp: 0.0,
            a_up: a,
            a_down: a,
            t1: 0.0,
            t2: 0.0,
            t3: 0.0,
            s1: 0.0,
            s2: 0.0,
            len: 0.0,
        };
        if l <= 1e-9 {
            return zero;
        }
        // Braking from v0 alone at `a` overshoots: brake uniformly harder.
        if v0 * v0 / (2.0 * a) >= l {
            let ad = v0 * v0 / (2.0 * l);
            let t3 = v0 / ad;
            return Self {
                v0,
                vp: v0,
                a_up: a,
                a_down: ad,
                t1: 0.0,
                t2: 0.0,
                t3,
                s1: 0.0,
                s2: 0.0,
                len: l,
            };
        }
        let mut vp = v_cruise_mps.max(v0);
        let d_acc = |vp: f64| (vp * vp - v0 * v0) / (2.0 * a);
        let d_dec = |vp: f64| vp * vp / (2.0 * a);
        if d_acc(vp) + d_dec(vp) > l {
            vp = ((2.0 * a * l + v0 * v0) / 2.0).sqrt();
        }
        let s1 = d_acc(vp);
        let s2 = l - d_dec(vp);
        let t1 = (vp - v0) / a;
        let t2 = t1 + if vp > 0.0 { (s2 - s1) / vp } else { 0.0 };
        let t3 = t2 + vp / a;
        Self {
            v0,
            vp,
            a_up: a,
            a_down: a,
            t1,
            t2,
            t3,
            s1,
            s2,
            len: l,
        }
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.t3
    }

    /// Length of the profile, m.
    pub fn length_m(&self) -> f64 {
        self.len
    }

    /// (distance, speed, tangential acceleration) at `t_s`, clamped to the profile (a
    /// non-finite time reads as 0): at and after the end, (length, 0, 0).
    pub fn sample(&self, t_s: f64) -> (f64, f64, f64) {
        let t = if t_s.is_finite() {
            t_s.clamp(0.0, self.t3)
        } else {
            0.0
        };
        if t >= self.t3 {
            (self.len, 0.0, 0.0)
        } else if t < self.t1 {
            (
                self.v0 * t + 0.5 * self.a_up * t * t,
                self.v0 + self.a_up * t,
                self.a_up,
            )
        } else if t < self.t2 {
            (self.s1 + self.vp * (t - self.t1), self.vp, 0.0)
        } else {
            let u = t - self.t2;
            (
                (self.s2 + self.vp * u - 0.5 * self.a_down * u * u).min(self.len),
                (self.vp - self.a_down * u).max(0.0),
                -self.a_down,
            )
        }
    }

    /// Distance travelled at time `t_s` (clamped to the profile).
    pub fn s_at(&self, t_s: f64) -> f64 {
        let t = t_s.clamp(0.0, self.t3);
        if t <= self.t1 {
            self.v0 * t + 0.5 * self.a_up * t * t
        } else if t <= self.t2 {
            self.s1 + self.vp * (t - self.t1)
        } else {
            let u = t - self.t2;
            self.s2 + self.vp * u - 0.5 * self.a_down * u * u
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_is_consistent_with_s_at_and_its_derivatives() {
        for (l, v0, vc, a) in [
            (7.0, 0.0, 1.6, 1.8),
            (1.0, 0.0, 2.0, 1.0),
            (3.0, 1.5, 1.0, 2.0),
            (0.5, 2.0, 2.0, 1.0),
            (10.0, 0.8, 2.0, 1.5),
        ] {
            let p = Trapezoid::new(l, v0, vc, a);
            let t_end = p.duration_s();
            let dt = 1e-5;
            for k in 1..200 {
                let t = t_end * k as f64 / 200.0;
                let (s, v, acc) = p.sample(t);
                assert!((s - p.s_at(t)).abs() < 1e-9, "{l} {v0}: s at {t}");
                let v_num = (p.s_at(t + dt) - p.s_at(t - dt)) / (2.0 * dt);
                assert!(
                    (v - v_num).abs() < 1e-3,
                    "{l} {v0}: v {v} vs {v_num} at {t}"
                );
                assert!(acc.abs() <= a.max(v0 * v0 / (2.0 * l)) + 1e-9);
            }
            assert_eq!(p.sample(t_end + 1.0), (l, 0.0, 0.0));
            assert_eq!(p.sample(f64::NAN).0, 0.0);
            assert!((p.sample(0.0).1 - v0.min(vc.max(v0))).abs() < 1e-12);
        }
    }

    #[test]
    fn reaches_the_end_at_rest() {
        for (l, v0, vc, a) in [
            (7.0, 0.0, 1.6, 1.8),
            (1.0, 0.0, 2.0, 1.0),
            (3.0, 1.5, 1.0, 2.0),
            (0.5, 2.0, 2.0, 1.0),
        ] {
            let p = Trapezoid::new(l, v0, vc, a);
            let t = p.duration_s();
            assert!(
                (p.s_at(t) - l).abs() < 1e-9,
                "{l} {v0} {vc} {a}: {}",
                p.s_at(t)
            );
            // Monotone.
            let mut prev = 0.0;
            for k in 0..=100 {
                let s = p.s_at(t * k as f64 / 100.0);
                assert!(s >= prev - 1e-12);
                prev = s;
            }
            // Starts at v0 (numerically).
            let h = 1e-6;
            assert!((p.s_at(h) / h - v0.min(vc.max(v0))).abs() < 1e-3);
        }
        assert_eq!(Trapezoid::new(0.0, 0.0, 1.0, 1.0).duration_s(), 0.0);
    }
}
