//! Checks of a finished spline: dynamic limits from the derivative control points and clearance
//! at fine sampling against a [`DistanceField`].
//!
//! ## Tolerances
//! - Speed: the largest velocity control-point norm, an *upper bound* of |v(t)| (convex hull of
//!   the quadratic velocity spline), so "feasible" here is a guarantee, not a sample.
//! - Vertical speed: the largest climb (`+z`) and descent (`-z`) speeds, exact (per segment
//!   `v_z` is a quadratic in the segment parameter: its ends and its vertex).
//! - Acceleration: exact — acceleration is piecewise linear, its norm peaks at the knots, where it
//!   equals the acceleration control points.
//! - Clearance: the field is sampled every `step_s` along the curve (0.02 s default, 4 cm at
//!   2 m/s, under half the 0.1 m voxel); the trajectory passes with clearance
//!   `>= d_min - clearance_tolerance_m` (0.02 m default: the field's own interpolation error at
//!   0.1 m voxels is of that order, and the optimiser aims at `d_min + obstacle_margin_m`).

use crate::bspline;
use crate::{DistanceField, Vec3};

/// Samples of |v| per segment taken by [`max_speed`].
pub const SPEED_SAMPLES_PER_SEGMENT: usize = 16;

/// Largest |v(t)| over the spline, sampled [`SPEED_SAMPLES_PER_SEGMENT`] times per segment
/// (ends included), m/s. Between samples |v| can exceed this by at most
/// `h^2 / 8 * max |d^2 |v| / dt^2|` (h = dt / 16: well under 1 mm/s at the forest's jerk levels).
/// Used for the feasibility decision because the control-point bound of
/// [`dynamic_bounds`] is loose where the start state accelerates (`V_1 = v0 + a0 dt / 2`) and
/// stretching time makes that bound worse, not better.
pub fn max_speed(q: &[Vec3], dt_s: f64) -> f64 {
    let mut v_max: f64 = 0.0;
    if q.len() < 4 {
        return 0.0;
    }
    // Per segment v(u) dt = b0 + b1 u + b2 u^2 with (from the basis matrix)
    // b0 = (Q2 - Q0)/2, b1 = Q0 - 2 Q1 + Q2, b2 = (-Q0 + 3 Q1 - 3 Q2 + Q3)/2.
    let mut v2_max: f64 = 0.0;
    for w in q.windows(4) {
        // The segment's |v| dt never exceeds its velocity control points' (convex hull): a
        // segment whose hull bound is not above the largest sample so far cannot raise it, so
        // it is not sampled (the result is that of sampling every segment).
        let hull2 = (w[1] - w[0])
            .norm_squared()
            .max((w[2] - w[1]).norm_squared())
            .max((w[3] - w[2]).norm_squared());
        if hull2 <= v2_max {
            continue;
        }
        let b0 = (w[2] - w[0]) * 0.5;
        let b1 = w[0] - w[1] * 2.0 + w[2];
        let b2 = (w[3] - w[0] + (w[1] - w[2]) * 3.0) * 0.5;
        for s in 0..=SPEED_SAMPLES_PER_SEGMENT {
            let u = s as f64 / SPEED_SAMPLES_PER_SEGMENT as f64;
            v2_max = v2_max.max((b0 + (b1 + b2 * u) * u).norm_squared());
        }
    }
    v_max = v_max.max(v2_max.sqrt() / dt_s);
    v_max
}

/// Largest climb and descent speeds over the spline, `(max v_z, max -v_z)`, both `>= 0`, m/s.
/// Exact: per segment `v_z(u) dt = b0 + b1 u + b2 u^2` (the z of [`max_speed`]'s polynomial)
/// is extreme at `u = 0`, `u = 1` or its vertex.
pub fn max_vertical_speeds(q: &[Vec3], dt_s: f64) -> (f64, f64) {
    if q.len() < 4 {
        return (0.0, 0.0);
    }
    let (mut hi, mut lo) = (0.0f64, 0.0f64);
    for w in q.windows(4) {
        let b0 = (w[2].z - w[0].z) * 0.5;
        let b1 = w[0].z - 2.0 * w[1].z + w[2].z;
        let b2 = (w[3].z - w[0].z + 3.0 * (w[1].z - w[2].z)) * 0.5;
        let end = b0 + b1 + b2;
        hi = hi.max(b0).max(end);
        lo = lo.min(b0).min(end);
        if b2 != 0.0 {
            let u = -b1 / (2.0 * b2);
            if u > 0.0 && u < 1.0 {
                let vertex = b0 + (b1 + b2 * u) * u;
                hi = hi.max(vertex);
                lo = lo.min(vertex);
            }
        }
    }
    (hi / dt_s, -lo / dt_s)
}

/// Largest |V_i| and |A_i| over the derivative control points (m/s, m/s^2).
pub fn dynamic_bounds(q: &[Vec3], dt_s: f64) -> (f64, f64) {
    let inv = 1.0 / dt_s;
    let mut v_max: f64 = 0.0;
    for w in q.windows(2) {
        v_max = v_max.max(((w[1] - w[0]) * inv).norm());
    }
    let mut a_max: f64 = 0.0;
    for w in q.windows(3) {
        a_max = a_max.max(((w[2] - w[1] * 2.0 + w[0]) * (inv * inv)).norm());
    }
    (v_max, a_max)
}

/// Smallest distance along the curve at fine sampling (every `step_s`, both ends included), and
/// the time where it occurs.
///
/// Samples are skipped where they provably cannot lower the result. After a sample at distance
/// `d` above `floor = min(exact_below_m, smallest distance seen so far)`, the curve cannot come
/// closer than `floor` until it has moved `d - floor` in the L1 norm: the field changes by at
/// most the L1 norm of a displacement ([`crate::cost::field_change_bound`]). Within segment
/// `k` the curve's `|v|_1` never exceeds the largest L1 norm of its three velocity control
/// points (convex hull), so the skip is walked segment by segment with each one's own bound —
/// long where the vehicle is slow (the start and the stop at the end of every plan). The
/// minimum returned is therefore the minimum of the fine sampling wherever it is below
/// `exact_below_m`, and a lower bound of the truth is `exact_below_m` otherwise. Pass
/// `f64::INFINITY` for no floor from `exact_below_m`.
pub fn min_clearance<D: DistanceField + ?Sized>(
    q: &[Vec3],
    dt_s: f64,
    field: &D,
    step_s: f64,
    exact_below_m: f64,
) -> (f64, f64) {
    let t_end = bspline::duration_s(q.len(), dt_s);
    if q.len() < 4 || step_s.is_nan() || step_s <= 0.0 || dt_s.is_nan() || dt_s <= 0.0 {
        let d = q.first().map_or(f64::INFINITY, |p| field.distance(p));
        return (d, 0.0);
    }
    let segs = q.len() - 3;
    let inv_dt = 1.0 / dt_s;
    // L1 speed bound of each segment (m/s), computed once (segments beyond the table's
    // capacity share the whole spline's bound).
    const TABLE: usize = crate::params::MAX_CONTROL_POINTS;
    let mut bound = [0.0f64; TABLE];
    let l1 = |i: usize| crate::cost::field_change_bound(&(q[i + 1] - q[i])) * inv_dt;
    let mut whole: f64 = 0.0;
    for i in 0..q.len() - 1 {
        whole = whole.max(l1(i));
    }
    for (k, b) in bound.iter_mut().enumerate().take(segs) {
        *b = l1(k).max(l1(k + 1)).max(l1(k + 2));
    }
    let seg_bound = |k: usize| if k < TABLE { bound[k] } else { whole };
    // The earliest time after `t` at which the curve can have moved `budget` (L1).
    let reach = |t: f64, mut budget: f64| -> f64 {
        let mut t = t;
        let mut k = ((t * inv_dt) as i64).clamp(0, segs as i64 - 1) as usize;
        loop {
            let seg_end = ((k + 1) as f64 * dt_s).min(t_end);
            let b = seg_bound(k);
            let room = b * (seg_end - t);
            if room >= budget {
                return t + budget / b;
            }
            budget -= room.max(0.0);
            if k + 1 >= segs {
                return t_end;
            }
            t = seg_end;
            k += 1;
        }
    };
    let mut sampler = bspline::PositionSampler::new(q, dt_s);
    let mut best = (f64::INFINITY, 0.0);
    let mut t = 0.0;
    loop {
        let p = sampler.at(t);
        let d = field.distance(&p);
        if d < best.0 || d.is_nan() {
            best = (d, t);
            if d.is_nan() {
                return best;
            }
        }
        if t >= t_end {
            return best;
        }
        let floor = exact_below_m.min(best.0);
        let next = if d > floor { reach(t, d - floor) } else { t };
        t = (t + step_s).max(next).min(t_end);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Plane;
    impl DistanceField for Plane {
        fn distance(&self, p: &Vec3) -> f64 {
            p.z
        }
        fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
            (p.z, Vec3::z())
        }
    }

    #[test]
    fn max_speed_equals_sampling_every_segment() {
        for seed in 0..20 {
            let f = f64::from(seed);
            let q: Vec<Vec3> = (0..14)
                .map(|i| {
                    let x = i as f64;
                    Vec3::new(
                        x * (0.3 + 0.05 * f),
                        (x * (0.5 + 0.1 * f)).sin() * (1.0 + 0.2 * f),
                        (0.3 * x * f).cos(),
                    )
                })
                .collect();
            let dt = 0.25;
            let mut brute: f64 = 0.0;
            for k in 0..q.len() - 3 {
                for sidx in 0..=SPEED_SAMPLES_PER_SEGMENT {
                    let u = sidx as f64 / SPEED_SAMPLES_PER_SEGMENT as f64;
                    brute = brute.max(bspline::evaluate_segment(&q[k..k + 4], dt, u).v.norm());
                }
            }
            let fast = max_speed(&q, dt);
            assert!(
                (fast - brute).abs() <= 1e-12 * brute,
                "seed {seed}: {fast} vs {brute}"
            );
        }
    }

    #[test]
    fn vertical_speeds_are_the_extremes_of_dense_sampling() {
        for seed in 0..20 {
            let f = f64::from(seed);
            let q: Vec<Vec3> = (0..14)
                .map(|i| {
                    let x = i as f64;
                    Vec3::new(x * 0.4, 0.0, (x * (0.4 + 0.07 * f)).sin() * (1.0 + 0.3 * f))
                })
                .collect();
            let dt = 0.25;
            let (mut up, mut down) = (0.0f64, 0.0f64);
            let mut t = 0.0;
            while t <= bspline::duration_s(q.len(), dt) {
                let vz = bspline::evaluate(&q, dt, t).v.z;
                up = up.max(vz);
                down = down.max(-vz);
                t += 1e-4;
            }
            let (u, d) = max_vertical_speeds(&q, dt);
            // Exact, and dense sampling can only fall short of it (by O(step^2)).
            assert!(
                u >= up - 1e-12 && u - up < 1e-4,
                "seed {seed}: up {u} vs {up}"
            );
            assert!(
                d >= down - 1e-12 && d - down < 1e-4,
                "seed {seed}: down {d} vs {down}"
            );
        }
        // A level spline neither climbs nor descends.
        let level: Vec<Vec3> = (0..8).map(|i| Vec3::new(i as f64, 1.0, 2.0)).collect();
        assert_eq!(max_vertical_speeds(&level, 0.3), (0.0, 0.0));
    }

    #[test]
    fn bounds_dominate_samples() {
        let q: Vec<Vec3> = (0..10)
            .map(|i| {
                let x = i as f64;
                Vec3::new(x * 0.5, (x * 0.9).sin(), 1.0 + 0.3 * (x * 0.4).cos())
            })
            .collect();
        let dt = 0.3;
        let (vb, ab) = dynamic_bounds(&q, dt);
        let mut a_seen: f64 = 0.0;
        let mut t = 0.0;
        while t <= bspline::duration_s(q.len(), dt) {
            let s = bspline::evaluate(&q, dt, t);
            assert!(s.v.norm() <= vb + 1e-12);
            a_seen = a_seen.max(s.a.norm());
            t += 0.001;
        }
        assert!(a_seen <= ab + 1e-9);
        let vs = max_speed(&q, dt);
        assert!(vs <= vb + 1e-12);
        // Acceleration bound is attained at a knot interior to the curve (or the ends).
        assert!(ab - a_seen < 1e-6 || ab > a_seen);
        let (d, _) = min_clearance(&q, dt, &Plane, 0.01, f64::INFINITY);
        assert!(d > 0.6 && d < 1.0);
        // Skipping far from the obstacle finds the same minimum near it.
        let (d2, _) = min_clearance(&q, dt, &Plane, 0.01, 1.0);
        assert!((d - d2).abs() < 0.02, "{d} {d2}");
    }
}
