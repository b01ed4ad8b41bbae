//! Cost terms of the B-spline optimisation, each with its analytic gradient.
//!
//! ## Overview
//! `J = w_s J_smooth + w_o J_obs + w_f J_feas + w_r J_ref` over the control points `Q`:
//! - smoothness: `sum |Q_{i+3} - 3 Q_{i+2} + 3 Q_{i+1} - Q_i|^2` (jerk, default) or
//!   `sum |Q_{i+2} - 2 Q_{i+1} + Q_i|^2` (acceleration, the paper's form);
//! - obstacle hinge: `sum max(0, d_thr - d(Q_i))^2` with `d` and its gradient from a
//!   [`DistanceField`] at each free control point;
//! - feasibility hinge on the *norms* of the derivative control points:
//!   `sum max(0, |V_i|^2 / v_lim^2 - 1)^2 + sum max(0, |A_i|^2 / a_lim^2 - 1)^2`, dimensionless.
//!   A norm limit, not a per-axis one (a per-axis limit lets |v| reach sqrt(3) v_max);
//! - reference: `sum |Q_i - proj(Q_i)|^2`, the squared distance of each free control point to
//!   the reference polyline (projection onto its segments). Its gradient is `2 (Q_i - proj)`
//!   wherever the projection is unique (envelope theorem).
//!
//! Every function *adds* its weighted gradient into `grad` (same length as `q`) and returns its
//! weighted cost. No allocation.

use crate::params::Smoothness;
use crate::{DistanceField, Vec3};
use core::ops::Range;

/// Smoothness term and gradient.
pub fn smoothness(q: &[Vec3], form: Smoothness, w: f64, grad: &mut [Vec3]) -> f64 {
    let mut cost = 0.0;
    match form {
        Smoothness::Jerk => {
            for i in 0..q.len().saturating_sub(3) {
                let d = q[i + 3] - q[i + 2] * 3.0 + q[i + 1] * 3.0 - q[i];
                cost += d.norm_squared();
                let g = d * (2.0 * w);
                grad[i] -= g;
                grad[i + 1] += g * 3.0;
                grad[i + 2] -= g * 3.0;
                grad[i + 3] += g;
            }
        }
        Smoothness::Acceleration => {
            for i in 0..q.len().saturating_sub(2) {
                let d = q[i + 2] - q[i + 1] * 2.0 + q[i];
                cost += d.norm_squared();
                let g = d * (2.0 * w);
                grad[i] += g;
                grad[i + 1] -= g * 2.0;
                grad[i + 2] += g;
            }
        }
    }
    w * cost
}

/// Obstacle hinge over the control points in `range`; also lowers `min_distance_m` to the
/// smallest distance seen.
pub fn obstacle<D: DistanceField + ?Sized>(
    q: &[Vec3],
    range: Range<usize>,
    field: &D,
    d_threshold_m: f64,
    w: f64,
    grad: &mut [Vec3],
    min_distance_m: &mut f64,
) -> f64 {
    let mut cost = 0.0;
    for i in range {
        let (d, gd) = field.distance_and_gradient(&q[i]);
        if d < *min_distance_m {
            *min_distance_m = d;
        }
        let e = d_threshold_m - d;
        if e > 0.0 {
            cost += e * e;
            grad[i] -= gd * (2.0 * w * e);
        }
    }
    w * cost
}

/// Lipschitz constant assumed of a [`DistanceField`] by [`obstacle_cached`]: an exact distance is
/// 1-Lipschitz; trilinear interpolation of a 1-Lipschitz grid is 1-Lipschitz along each axis, so
/// at most sqrt(3) in norm.
pub const FIELD_LIPSCHITZ: f64 = 1.732_050_808_0;

/// [`obstacle`] with a per-point cache of the last queried position and distance: a point that
/// moved less than `(d_cached - d_threshold) / FIELD_LIPSCHITZ` since its last query is provably
/// outside the hinge (zero cost, zero gradient), and the field is not queried. Exact, not an
/// approximation. `cache[i]` starts as `(anything, f64::NEG_INFINITY)` to force a query.
#[allow(clippy::too_many_arguments)]
pub fn obstacle_cached<D: DistanceField + ?Sized>(
    q: &[Vec3],
    range: Range<usize>,
    field: &D,
    d_threshold_m: f64,
    w: f64,
    grad: &mut [Vec3],
    cache: &mut [(Vec3, f64)],
) -> f64 {
    let mut cost = 0.0;
    for i in range {
        let (p_c, d_c) = cache[i];
        let slack = d_c - d_threshold_m;
        if slack > 0.0 && FIELD_LIPSCHITZ * (q[i] - p_c).norm() < slack {
            continue;
        }
        let (d, gd) = field.distance_and_gradient(&q[i]);
        cache[i] = (q[i], d);
        let e = d_threshold_m - d;
        if e > 0.0 {
            cost += e * e;
            grad[i] -= gd * (2.0 * w * e);
        }
    }
    w * cost
}

/// Feasibility hinge on velocity and acceleration control points (norm limits).
pub fn feasibility(
    q: &[Vec3],
    dt_s: f64,
    v_limit_mps: f64,
    a_limit_mps2: f64,
    w: f64,
    grad: &mut [Vec3],
) -> f64 {
    let mut cost = 0.0;
    let inv_dt = 1.0 / dt_s;
    let inv_v2 = 1.0 / (v_limit_mps * v_limit_mps);
    for i in 0..q.len().saturating_sub(1) {
        let v = (q[i + 1] - q[i]) * inv_dt;
        let h = v.norm_squared() * inv_v2 - 1.0;
        if h > 0.0 {
            cost += h * h;
            // d(h^2)/dv = 2 h * 2 v / v_lim^2; dv/dQ_{i+1} = 1/dt, dv/dQ_i = -1/dt.
            let g = v * (4.0 * h * inv_v2 * inv_dt * w);
            grad[i + 1] += g;
            grad[i] -= g;
        }
    }
    let inv_dt2 = inv_dt * inv_dt;
    let inv_a2 = 1.0 / (a_limit_mps2 * a_limit_mps2);
    for i in 0..q.len().saturating_sub(2) {
        let a = (q[i + 2] - q[i + 1] * 2.0 + q[i]) * inv_dt2;
        let h = a.norm_squared() * inv_a2 - 1.0;
        if h > 0.0 {
            cost += h * h;
            let g = a * (4.0 * h * inv_a2 * inv_dt2 * w);
            grad[i] += g;
            grad[i + 1] -= g * 2.0;
            grad[i + 2] += g;
        }
    }
    w * cost
}

/// Closest point to `p` on segment `a`-`b` and the squared distance to it.
#[inline]
pub fn project_on_segment(p: &Vec3, a: &Vec3, b: &Vec3) -> (Vec3, f64) {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let c = a + ab * t;
    (c, (p - c).norm_squared())
}

/// Projection of `p` onto the polyline `pts` (>= 2 points) by a local descent over segments
/// starting at `*hint` (updated to the segment found). Cheap and stable between L-BFGS
/// evaluations, where each control point moves little.
pub fn project_local(p: &Vec3, pts: &[Vec3], hint: &mut usize) -> (Vec3, f64) {
    let nseg = pts.len().saturating_sub(1);
    if nseg == 0 {
        let c = pts.first().copied().unwrap_or(*p);
        return (c, (p - c).norm_squared());
    }
    let mut k = (*hint).min(nseg - 1);
    let mut best = project_on_segment(p, &pts[k], &pts[k + 1]);
    // Walk forward while it improves, then backward.
    while k + 1 < nseg {
        let cand = project_on_segment(p, &pts[k + 1], &pts[k + 2]);
        if cand.1 < best.1 {
            best = cand;
            k += 1;
        } else {
            break;
        }
    }
    while k > 0 {
        let cand = project_on_segment(p, &pts[k - 1], &pts[k]);
        if cand.1 < best.1 {
            best = cand;
            k -= 1;
        } else {
            break;
        }
    }
    *hint = k;
    best
}

/// Reference term over the control points in `range`: squared distance to the polyline `pts`.
/// `hints[i]` is the segment hint of control point `i` (`hints.len() >= q.len()`).
pub fn reference(
    q: &[Vec3],
    range: Range<usize>,
    pts: &[Vec3],
    hints: &mut [usize],
    w: f64,
    grad: &mut [Vec3],
) -> f64 {
    let mut cost = 0.0;
    for i in range {
        let (c, d2) = project_local(&q[i], pts, &mut hints[i]);
        cost += d2;
        grad[i] += (q[i] - c) * (2.0 * w);
    }
    w * cost
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Analytic field: one infinite vertical cylinder.
    struct Cyl {
        c: Vec3,
        r: f64,
    }
    impl DistanceField for Cyl {
        fn distance(&self, p: &Vec3) -> f64 {
            self.distance_and_gradient(p).0
        }
        fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
            let d = Vec3::new(p.x - self.c.x, p.y - self.c.y, 0.0);
            let n = d.norm();
            (n - self.r, d / n)
        }
    }

    fn cps() -> Vec<Vec3> {
        (0..12)
            .map(|i| {
                let x = i as f64 * 0.45;
                Vec3::new(x, 0.3 * (1.3 * x).sin() + 0.05, 1.0 + 0.2 * (0.7 * x).cos())
            })
            .collect()
    }

    /// Central finite differences of `f` against the analytic gradient `g`.
    fn check(f: &mut dyn FnMut(&[Vec3], &mut [Vec3]) -> f64, q: &[Vec3], rel_tol: f64) -> usize {
        let mut g = vec![Vec3::zeros(); q.len()];
        let c0 = f(q, &mut g);
        assert!(
            c0 > 0.0,
            "term must be active for the check to mean anything"
        );
        let h = 1e-6;
        let mut scratch = vec![Vec3::zeros(); q.len()];
        let mut checked = 0;
        for i in 0..q.len() {
            for ax in 0..3 {
                let mut qp = q.to_vec();
                let mut qm = q.to_vec();
                qp[i][ax] += h;
                qm[i][ax] -= h;
                let fp = f(&qp, &mut scratch);
                let fm = f(&qm, &mut scratch);
                let fd = (fp - fm) / (2.0 * h);
                let an = g[i][ax];
                let scale = fd.abs().max(an.abs()).max(1e-3);
                assert!(
                    (fd - an).abs() / scale < rel_tol,
                    "point {i} axis {ax}: fd {fd} analytic {an}"
                );
                checked += 1;
            }
        }
        checked
    }

    #[test]
    fn smoothness_gradients() {
        let q = cps();
        for form in [Smoothness::Jerk, Smoothness::Acceleration] {
            let n = check(&mut |q, g| smoothness(q, form, 1.7, g), &q, 1e-5);
            assert_eq!(n, q.len() * 3);
        }
    }

    #[test]
    fn obstacle_gradient() {
        let q = cps();
        let field = Cyl {
            c: Vec3::new(2.4, 0.9, 0.0),
            r: 0.4,
        };
        let n = q.len();
        check(
            &mut |q, g| {
                let mut md = f64::INFINITY;
                obstacle(q, 1..n - 1, &field, 1.2, 3.0, g, &mut md)
            },
            &q,
            1e-5,
        );
    }

    #[test]
    fn cached_obstacle_term_equals_the_plain_one() {
        let field = Cyl {
            c: Vec3::new(2.4, 0.9, 0.0),
            r: 0.4,
        };
        let mut q = cps();
        let n = q.len();
        let mut cache = vec![(Vec3::zeros(), f64::NEG_INFINITY); n];
        let mut skipped_some = false;
        for step in 0..50 {
            // Drift the points a little each step, as L-BFGS iterates do.
            for (i, p) in q.iter_mut().enumerate() {
                p.y += 0.01 * ((i + step) as f64).sin();
            }
            let mut g1 = vec![Vec3::zeros(); n];
            let mut g2 = vec![Vec3::zeros(); n];
            let mut md = f64::INFINITY;
            let c1 = obstacle(&q, 1..n - 1, &field, 1.2, 3.0, &mut g1, &mut md);
            let before: Vec<_> = cache.iter().map(|c| c.0).collect();
            let c2 = obstacle_cached(&q, 1..n - 1, &field, 1.2, 3.0, &mut g2, &mut cache);
            skipped_some |= cache
                .iter()
                .zip(&before)
                .any(|(c, b)| c.0 == *b && c.1.is_finite());
            assert!((c1 - c2).abs() < 1e-12, "step {step}: {c1} vs {c2}");
            for (a, b) in g1.iter().zip(&g2) {
                assert!((a - b).norm() < 1e-12);
            }
        }
        assert!(skipped_some, "the cache never saved a query");
    }

    #[test]
    fn feasibility_gradient() {
        let q = cps();
        // Limits low enough that both hinges are active somewhere.
        check(&mut |q, g| feasibility(q, 0.3, 1.0, 1.5, 2.0, g), &q, 1e-5);
        let mut g = vec![Vec3::zeros(); q.len()];
        assert!(feasibility(&q, 0.3, 100.0, 100.0, 2.0, &mut g) == 0.0);
        assert!(g.iter().all(|x| x.norm() == 0.0));
    }

    #[test]
    fn reference_gradient() {
        let q = cps();
        let pts = [
            Vec3::new(-0.5, 0.0, 1.0),
            Vec3::new(1.0, 0.2, 1.1),
            Vec3::new(2.2, -0.3, 0.9),
            Vec3::new(3.5, 0.1, 1.0),
            Vec3::new(6.0, 0.0, 1.2),
        ];
        let n = q.len();
        check(
            &mut |q, g| {
                let mut hints = [0usize; 16];
                reference(q, 0..n, &pts, &mut hints, 0.8, g)
            },
            &q,
            1e-5,
        );
    }

    #[test]
    fn local_projection_matches_brute_force() {
        let pts: Vec<Vec3> = (0..20)
            .map(|i| {
                let a = i as f64 * 0.3;
                Vec3::new(a.cos() * (1.0 + 0.1 * a), a.sin() * (1.0 + 0.1 * a), 0.0)
            })
            .collect();
        let mut hint = 0;
        // A point sliding along the polyline: the local search tracks it.
        for k in 0..100 {
            let a = k as f64 * 0.055;
            let p = Vec3::new(a.cos() * 1.3, a.sin() * 1.3, 0.1);
            let (_, d_local) = project_local(&p, &pts, &mut hint);
            let d_brute = pts
                .windows(2)
                .map(|w| project_on_segment(&p, &w[0], &w[1]).1)
                .fold(f64::INFINITY, f64::min);
            assert!((d_local - d_brute).abs() < 1e-12, "step {k}");
        }
    }
}
