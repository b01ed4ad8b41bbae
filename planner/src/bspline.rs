//! Uniform cubic B-spline: evaluation in matrix form, derivative control points, start-state
//! constraint.
//!
//! ## Overview
//! `n` control points `Q_0..Q_{n-1}` and one knot span `dt` define `n - 3` cubic segments and a
//! duration `(n - 3) dt`. Segment `k` (time `[k dt, (k+1) dt]`) depends on `Q_k..Q_{k+3}`:
//! `p(u) = [1 u u^2 u^3] M [Q_k Q_{k+1} Q_{k+2} Q_{k+3}]^T`, `u in [0, 1]`, with the basis matrix
//! `M` below. The spline is C^2 at the knots; its derivatives are B-splines of one degree lower
//! whose control points are scaled differences (`V_i = (Q_{i+1} - Q_i) / dt`, and so on), which
//! is what the feasibility term and the validator use (convex-hull property).
//!
//! ## Why
//! Locality (a control point moves four segments only) keeps the cost gradients sparse and cheap;
//! the derivative control points bound |v| and give |a| exactly at the knots (acceleration is
//! piecewise linear), so feasibility is checked without sampling.

use crate::Vec3;

/// Uniform cubic B-spline basis matrix (rows: coefficients of 1, u, u^2, u^3), times 6.
const M6: [[f64; 4]; 4] = [
    [1.0, 4.0, 1.0, 0.0],
    [-3.0, 0.0, 3.0, 0.0],
    [3.0, -6.0, 3.0, 0.0],
    [-1.0, 3.0, -3.0, 1.0],
];

/// Position, velocity, acceleration and jerk of a spline at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplineState {
    /// Position, m.
    pub p: Vec3,
    /// Velocity, m/s.
    pub v: Vec3,
    /// Acceleration, m/s^2.
    pub a: Vec3,
    /// Jerk, m/s^3.
    pub j: Vec3,
}

/// Duration (s) of a spline with `n` control points and knot span `dt_s`; 0 below 4 points.
pub fn duration_s(n: usize, dt_s: f64) -> f64 {
    if n < 4 {
        0.0
    } else {
        (n - 3) as f64 * dt_s
    }
}

/// Evaluates the spline at `t_s`, clamped into `[0, duration]`. Needs at least 4 control points
/// and `dt_s > 0`; otherwise returns the first point (or the origin) at rest.
pub fn evaluate(cps: &[Vec3], dt_s: f64, t_s: f64) -> SplineState {
    let n = cps.len();
    if n < 4 || dt_s.is_nan() || dt_s <= 0.0 {
        let p = cps.first().copied().unwrap_or_else(Vec3::zeros);
        return SplineState {
            p,
            v: Vec3::zeros(),
            a: Vec3::zeros(),
            j: Vec3::zeros(),
        };
    }
    let segs = n - 3;
    let tau = if t_s.is_finite() { t_s / dt_s } else { 0.0 };
    let tau = tau.clamp(0.0, segs as f64);
    let k = (tau.floor() as usize).min(segs - 1);
    let u = tau - k as f64;
    evaluate_segment(&cps[k..k + 4], dt_s, u)
}

/// Positions of one spline sampled at non-decreasing (or any) times, with the power-basis
/// coefficients of the current segment kept between calls: a sample in the same segment as the
/// previous one costs a Horner evaluation (three multiply-adds per axis). Same clamping and
/// degenerate cases as [`evaluate`]'s position.
#[derive(Debug, Clone)]
pub struct PositionSampler<'a> {
    cps: &'a [Vec3],
    inv_dt: f64,
    segment: usize,
    c: [Vec3; 4],
}

impl<'a> PositionSampler<'a> {
    /// A sampler over `cps` with knot span `dt_s`.
    pub fn new(cps: &'a [Vec3], dt_s: f64) -> Self {
        Self {
            cps,
            inv_dt: 1.0 / dt_s,
            segment: usize::MAX,
            c: [Vec3::zeros(); 4],
        }
    }

    /// Position at `t_s`, m.
    pub fn at(&mut self, t_s: f64) -> Vec3 {
        let n = self.cps.len();
        if n < 4 || self.inv_dt.is_nan() || self.inv_dt <= 0.0 || self.inv_dt.is_infinite() {
            return self.cps.first().copied().unwrap_or_else(Vec3::zeros);
        }
        let segs = n - 3;
        let tau = if t_s.is_finite() {
            t_s * self.inv_dt
        } else {
            0.0
        };
        let tau = tau.clamp(0.0, segs as f64);
        let k = ((tau as i64) as usize).min(segs - 1);
        if k != self.segment {
            let q = &self.cps[k..k + 4];
            for (r, cr) in self.c.iter_mut().enumerate() {
                *cr = (q[0] * M6[r][0] + q[1] * M6[r][1] + q[2] * M6[r][2] + q[3] * M6[r][3])
                    * (1.0 / 6.0);
            }
            self.segment = k;
        }
        let u = tau - k as f64;
        let [c0, c1, c2, c3] = self.c;
        c0 + (c1 + (c2 + c3 * u) * u) * u
    }
}

/// Evaluates one segment given its four control points at local parameter `u in [0, 1]`.
pub fn evaluate_segment(q: &[Vec3], dt_s: f64, u: f64) -> SplineState {
    // Coefficients of the polynomial basis: c_r = sum_c M6[r][c] Q_c / 6.
    let mut c = [Vec3::zeros(); 4];
    for (r, cr) in c.iter_mut().enumerate() {
        *cr = (q[0] * M6[r][0] + q[1] * M6[r][1] + q[2] * M6[r][2] + q[3] * M6[r][3]) / 6.0;
    }
    let (u2, u3) = (u * u, u * u * u);
    let inv = 1.0 / dt_s;
    SplineState {
        p: c[0] + c[1] * u + c[2] * u2 + c[3] * u3,
        v: (c[1] + c[2] * (2.0 * u) + c[3] * (3.0 * u2)) * inv,
        a: (c[2] * 2.0 + c[3] * (6.0 * u)) * (inv * inv),
        j: c[3] * (6.0 * inv * inv * inv),
    }
}

/// Derivative control points: `out[i] = (q[i+1] - q[i]) / dt_s` for `i < q.len() - 1`. Returns the
/// number written (`min(q.len() - 1, out.len())`). Applied to position control points this gives
/// the velocity control points (a quadratic B-spline), applied again the acceleration ones, etc.
pub fn derivative_control_points(q: &[Vec3], dt_s: f64, out: &mut [Vec3]) -> usize {
    let m = q.len().saturating_sub(1).min(out.len());
    let inv = 1.0 / dt_s;
    for i in 0..m {
        out[i] = (q[i + 1] - q[i]) * inv;
    }
    m
}

/// The first three control points that give position `p`, velocity `v` and acceleration `a` at
/// `t = 0` for knot span `dt_s`.
pub fn start_control_points(p: &Vec3, v: &Vec3, a: &Vec3, dt_s: f64) -> [Vec3; 3] {
    // p(0) = (Q0 + 4 Q1 + Q2)/6, v(0) = (Q2 - Q0)/(2 dt), a(0) = (Q0 - 2 Q1 + Q2)/dt^2.
    let dt2 = dt_s * dt_s;
    let q1 = p - a * (dt2 / 6.0);
    let q0 = q1 + a * (dt2 / 2.0) - v * dt_s;
    let q2 = q1 + a * (dt2 / 2.0) + v * dt_s;
    [q0, q1, q2]
}

/// Control points that reproduce a polynomial of degree <= 3 exactly on `[0, (n-3) dt]`:
/// `Q_i = f(t_i) - dt^2 f''(t_i) / 6` with `t_i = (i - 1) dt`. `f` returns `(f(t), f''(t))`.
pub fn fit_polynomial(out: &mut [Vec3], dt_s: f64, f: impl Fn(f64) -> (Vec3, Vec3)) {
    let dt2 = dt_s * dt_s;
    for (i, q) in out.iter_mut().enumerate() {
        let t = (i as f64 - 1.0) * dt_s;
        let (p, pdd) = f(t);
        *q = p - pdd * (dt2 / 6.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_cps() -> Vec<Vec3> {
        (0..9)
            .map(|i| {
                let x = i as f64;
                Vec3::new(0.4 * x, (0.7 * x).sin(), 0.1 * x * x - 0.3 * x)
            })
            .collect()
    }

    #[test]
    fn position_sampler_matches_evaluate() {
        let q = sample_cps();
        let dt = 0.37;
        let t_end = duration_s(q.len(), dt);
        let mut sampler = PositionSampler::new(&q, dt);
        // Forward, then backward and jumping (the segment cache must follow).
        let times: Vec<f64> = (-5..=(t_end / 0.013) as i32 + 5)
            .map(|k| f64::from(k) * 0.013)
            .chain([2.0, 0.1, t_end, 0.9, f64::NAN, 1.4])
            .collect();
        for t in times {
            let a = evaluate(&q, dt, t).p;
            let b = sampler.at(t);
            assert!((a - b).norm() < 1e-12, "t {t}: {a} vs {b}");
        }
        assert_eq!(PositionSampler::new(&q[..3], dt).at(0.5), q[0]);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let q = sample_cps();
        let dt = 0.3;
        let h = 1e-5;
        let t_end = duration_s(q.len(), dt);
        let mut t = 0.01;
        while t < t_end - 0.01 {
            let s = evaluate(&q, dt, t);
            let sp = evaluate(&q, dt, t + h);
            let sm = evaluate(&q, dt, t - h);
            assert!(((sp.p - sm.p) / (2.0 * h) - s.v).norm() < 1e-6, "v at {t}");
            assert!(((sp.v - sm.v) / (2.0 * h) - s.a).norm() < 1e-5, "a at {t}");
            // Jerk is piecewise constant; away from knots the difference is exact.
            let frac = (t / dt).fract();
            if frac > 0.01 && frac < 0.99 {
                assert!(((sp.a - sm.a) / (2.0 * h) - s.j).norm() < 1e-4, "j at {t}");
            }
            t += 0.037;
        }
    }

    #[test]
    fn continuous_at_knots_up_to_acceleration() {
        let q = sample_cps();
        let dt = 0.25;
        for k in 1..q.len() - 3 {
            let left = evaluate_segment(&q[k - 1..k + 3], dt, 1.0);
            let right = evaluate_segment(&q[k..k + 4], dt, 0.0);
            assert!((left.p - right.p).norm() < 1e-12);
            assert!((left.v - right.v).norm() < 1e-12);
            assert!((left.a - right.a).norm() < 1e-11);
        }
    }

    #[test]
    fn derivative_control_points_are_the_derivative_spline() {
        // Velocity at knot k equals (V_k + V_{k+1}) / 2; acceleration at knot k equals A_k.
        let q = sample_cps();
        let dt = 0.4;
        let mut v = [Vec3::zeros(); 16];
        let mut a = [Vec3::zeros(); 16];
        let nv = derivative_control_points(&q, dt, &mut v);
        let na = derivative_control_points(&v[..nv], dt, &mut a);
        assert_eq!(nv, q.len() - 1);
        assert_eq!(na, q.len() - 2);
        for k in 0..q.len() - 3 {
            let s = evaluate(&q, dt, k as f64 * dt);
            assert!((s.v - (v[k] + v[k + 1]) / 2.0).norm() < 1e-12);
            assert!((s.a - a[k]).norm() < 1e-11);
        }
        // Convex hull: |v(t)| never exceeds the largest velocity control point norm.
        let vmax = v[..nv].iter().map(|x| x.norm()).fold(0.0, f64::max);
        let mut t = 0.0;
        while t <= duration_s(q.len(), dt) {
            assert!(evaluate(&q, dt, t).v.norm() <= vmax + 1e-12);
            t += 0.01;
        }
    }

    #[test]
    fn start_constraint_is_met() {
        let (p, v, a) = (
            Vec3::new(1.0, -2.0, 1.5),
            Vec3::new(0.5, 0.2, -0.1),
            Vec3::new(-1.0, 0.3, 0.2),
        );
        let dt = 0.27;
        let s3 = start_control_points(&p, &v, &a, dt);
        let q = [s3[0], s3[1], s3[2], Vec3::new(3.0, 0.0, 1.0)];
        let s = evaluate(&q, dt, 0.0);
        assert!((s.p - p).norm() < 1e-12);
        assert!((s.v - v).norm() < 1e-12);
        assert!((s.a - a).norm() < 1e-12);
    }

    #[test]
    fn polynomial_fit_is_exact() {
        let (p0, v0, a0) = (
            Vec3::new(1.0, 2.0, 3.0),
            Vec3::new(1.0, -0.5, 0.0),
            Vec3::new(-0.4, 0.1, 0.2),
        );
        let f = |t: f64| (p0 + v0 * t + a0 * (0.5 * t * t), a0);
        let mut q = [Vec3::zeros(); 8];
        let dt = 0.3;
        fit_polynomial(&mut q, dt, f);
        let mut t = 0.0;
        while t <= duration_s(q.len(), dt) {
            let s = evaluate(&q, dt, t);
            assert!((s.p - f(t).0).norm() < 1e-12);
            assert!((s.v - (v0 + a0 * t)).norm() < 1e-12);
            assert!((s.a - a0).norm() < 1e-12);
            t += 0.05;
        }
    }
}
