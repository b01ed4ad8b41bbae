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
//!   plus the same hinge on the vertical component alone, against a climb limit where
//!   `V_i.z > 0` and a descent limit where `V_i.z < 0`:
//!   `sum max(0, V_iz^2 / v_z^2 - 1)^2` with `v_z = v_up` or `v_down` (PX4 limits them
//!   separately: `MPC_Z_VEL_MAX_UP` 3 m/s, `MPC_Z_VEL_MAX_DN` 1.5 m/s by default). The hinge is
//!   zero around `V_iz = 0`, so the switch of limit there leaves it C1;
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

/// The bound on how fast a [`DistanceField`] can change that the planner's query-saving shortcuts
/// rely on: `|d(p) - d(p')| <= |p - p'|_1` (the L1 norm of the displacement). It holds for any
/// 1-Lipschitz field (an exact distance: `|.|_2 <= |.|_1`) and for the trilinear ESDF of
/// [`crate::map::LocalMap`], which is 1-Lipschitz along each axis (neighbouring cell centres of
/// an exact EDT differ by at most one cell, across the obstacle boundary too, and trilinear
/// interpolation keeps each axis' slope within its cell edges' slopes), though in the Euclidean
/// norm only sqrt(3)-Lipschitz (at an obstacle's corner). Tighter than `sqrt(3) |.|_2` for
/// every direction but the diagonal.
#[inline]
pub fn field_change_bound(dp: &Vec3) -> f64 {
    dp.x.abs() + dp.y.abs() + dp.z.abs()
}

/// [`obstacle`] with a per-point cache of the last queried position and distance: a point that
/// moved less than `d_cached - d_threshold` (by [`field_change_bound`]) since its last query is provably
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
        if slack > 0.0 && field_change_bound(&(q[i] - p_c)) < slack {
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

/// The limits the feasibility hinge aims at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Speed (norm of the velocity), m/s.
    pub v_mps: f64,
    /// Climb speed (ENU +z), m/s.
    pub v_up_mps: f64,
    /// Descent speed (ENU -z), m/s.
    pub v_down_mps: f64,
    /// Acceleration (norm), m/s^2.
    pub a_mps2: f64,
}

/// `1 / v_up^2` and `1 / v_down^2`: the factors of the vertical hinge.
#[inline(always)]
fn vertical_inverses(l: &Limits) -> (f64, f64) {
    (
        1.0 / (l.v_up_mps * l.v_up_mps),
        1.0 / (l.v_down_mps * l.v_down_mps),
    )
}

/// The vertical hinge of one velocity `vz` (m/s): `(h, vz / v_z^2)` with
/// `h = vz^2 / v_z^2 - 1`, the climb limit for `vz > 0` and the descent limit otherwise; the
/// term is `h^2` where `h > 0` and its derivative `4 h vz / v_z^2`.
#[inline(always)]
fn vertical_hinge(vz: f64, inv_up2: f64, inv_down2: f64) -> (f64, f64) {
    let inv = if vz > 0.0 { inv_up2 } else { inv_down2 };
    (vz * vz * inv - 1.0, vz * inv)
}

/// Feasibility hinge on velocity and acceleration control points (norm limits, and the
/// vertical climb/descent limits on the velocity's z).
pub fn feasibility(q: &[Vec3], dt_s: f64, limits: &Limits, w: f64, grad: &mut [Vec3]) -> f64 {
    let mut cost = 0.0;
    let inv_dt = 1.0 / dt_s;
    let inv_v2 = 1.0 / (limits.v_mps * limits.v_mps);
    let (inv_up2, inv_down2) = vertical_inverses(limits);
    for i in 0..q.len().saturating_sub(1) {
        let v = (q[i + 1] - q[i]) * inv_dt;
        let h = v.norm_squared() * inv_v2 - 1.0;
        let mut g = Vec3::zeros();
        if h > 0.0 {
            cost += h * h;
            // d(h^2)/dv = 2 h * 2 v / v_lim^2; dv/dQ_{i+1} = 1/dt, dv/dQ_i = -1/dt.
            g = v * (4.0 * h * inv_v2 * inv_dt * w);
        }
        let (hz, dz) = vertical_hinge(v.z, inv_up2, inv_down2);
        if hz > 0.0 {
            cost += hz * hz;
            g.z += 4.0 * hz * dz * inv_dt * w;
        }
        grad[i + 1] += g;
        grad[i] -= g;
    }
    let inv_dt2 = inv_dt * inv_dt;
    let inv_a2 = 1.0 / (limits.a_mps2 * limits.a_mps2);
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

/// Adds the adjoint of forward differencing: `grad[j] += g[j - 1] - g[j]` for
/// `j in 0..=g.len()` (out-of-range terms are zero), i.e. the gradient with respect to `x` of a
/// function of `d[i] = x[i + 1] - x[i]` whose gradient with respect to `d` is `g`.
#[inline(always)]
fn add_difference_adjoint(g: &[Vec3], grad: &mut [Vec3]) {
    let m = g.len();
    if m == 0 {
        return;
    }
    grad[0] -= g[0];
    for j in 1..m {
        grad[j] += g[j - 1] - g[j];
    }
    grad[m] += g[m - 1];
}

/// [`smoothness`] plus [`feasibility`] in one sweep over the differences of `q`, the same cost
/// and (to rounding) the same gradient: velocities, accelerations and jerks are the first,
/// second and third differences of the control points, so each term's gradient is taken with
/// respect to its difference and carried back through the differencing once
/// (`add_difference_adjoint`) instead of being scattered to 2-4 control points per term.
/// `scratch` needs `3 * q.len()` entries (otherwise the two terms are evaluated separately).
#[allow(clippy::too_many_arguments)]
pub fn smoothness_and_feasibility(
    q: &[Vec3],
    form: Smoothness,
    w_smooth: f64,
    dt_s: f64,
    limits: &Limits,
    w_feasibility: f64,
    grad: &mut [Vec3],
    scratch: &mut [Vec3],
) -> f64 {
    let n = q.len();
    if n < 2 || scratch.len() < 3 * n {
        return smoothness(q, form, w_smooth, grad)
            + feasibility(q, dt_s, limits, w_feasibility, grad);
    }
    let (g1, rest) = scratch.split_at_mut(n);
    let (g2, g3) = rest.split_at_mut(n);
    let (m1, m2, m3) = (n - 1, n.saturating_sub(2), n.saturating_sub(3));
    let inv_dt = 1.0 / dt_s;
    let inv_dt2 = inv_dt * inv_dt;
    let inv_v2 = 1.0 / (limits.v_mps * limits.v_mps);
    let inv_a2 = 1.0 / (limits.a_mps2 * limits.a_mps2);
    let (inv_up2, inv_down2) = vertical_inverses(limits);
    let kz = 4.0 * inv_dt * w_feasibility;
    let (kv, ka) = (
        4.0 * inv_v2 * inv_dt * w_feasibility,
        4.0 * inv_a2 * inv_dt2 * w_feasibility,
    );
    let (mut c_smooth, mut c_feas) = (0.0, 0.0);
    let jerk = form == Smoothness::Jerk;
    let mut d1_prev = Vec3::zeros();
    let mut d2_prev = Vec3::zeros();
    for i in 0..m1 {
        let d1 = q[i + 1] - q[i];
        let v = d1 * inv_dt;
        let h = v.norm_squared() * inv_v2 - 1.0;
        g1[i] = if h > 0.0 {
            c_feas += h * h;
            v * (kv * h)
        } else {
            Vec3::zeros()
        };
        let (hz, dz) = vertical_hinge(v.z, inv_up2, inv_down2);
        if hz > 0.0 {
            c_feas += hz * hz;
            g1[i].z += kz * hz * dz;
        }
        if i >= 1 {
            let j = i - 1;
            let d2 = d1 - d1_prev;
            let a = d2 * inv_dt2;
            let h = a.norm_squared() * inv_a2 - 1.0;
            let mut g = if h > 0.0 {
                c_feas += h * h;
                a * (ka * h)
            } else {
                Vec3::zeros()
            };
            if !jerk {
                c_smooth += d2.norm_squared();
                g += d2 * (2.0 * w_smooth);
            }
            g2[j] = g;
            if i >= 2 && jerk {
                let d3 = d2 - d2_prev;
                c_smooth += d3.norm_squared();
                g3[j - 1] = d3 * (2.0 * w_smooth);
            }
            d2_prev = d2;
        }
        d1_prev = d1;
    }
    if jerk && m3 > 0 {
        // g2 += adjoint(g3), then on down.
        let (g2s, g3s) = (&mut g2[..m2], &g3[..m3]);
        add_difference_adjoint(g3s, g2s);
    }
    if m2 > 0 {
        add_difference_adjoint(&g2[..m2], &mut g1[..m1]);
    }
    add_difference_adjoint(&g1[..m1], grad);
    w_smooth * c_smooth + w_feasibility * c_feas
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

/// Closest point to `p` on the segment from `a` along `ab` (`inv_l2 = 1 / |ab|^2`, 0 for a
/// degenerate segment) and the squared distance to it: [`project_on_segment`] without the
/// division, for segments whose lengths are known in advance.
#[inline(always)]
fn project_on_segment_pre(p: &Vec3, a: &Vec3, ab: &Vec3, inv_l2: f64) -> (Vec3, f64) {
    let t = ((p - a).dot(ab) * inv_l2).clamp(0.0, 1.0);
    let c = a + ab * t;
    (c, (p - c).norm_squared())
}

/// `seg[k] = (pts[k + 1] - pts[k], 1 / |pts[k + 1] - pts[k]|^2)` (0 for a zero-length
/// segment) for every segment of `pts`; returns the count written
/// (`min(pts.len() - 1, seg.len())`).
pub fn segment_table(pts: &[Vec3], seg: &mut [(Vec3, f64)]) -> usize {
    let m = pts.len().saturating_sub(1).min(seg.len());
    for k in 0..m {
        let ab = pts[k + 1] - pts[k];
        let l2 = ab.norm_squared();
        seg[k] = (ab, if l2 > 0.0 { 1.0 / l2 } else { 0.0 });
    }
    m
}

/// Projection of `p` onto the polyline `pts` (>= 2 points) by a local descent over segments
/// starting at `*hint` (updated to the segment found). Cheap and stable between L-BFGS
/// evaluations, where each control point moves little. `seg` is [`segment_table`] of `pts`.
#[inline]
pub fn project_local(p: &Vec3, pts: &[Vec3], seg: &[(Vec3, f64)], hint: &mut usize) -> (Vec3, f64) {
    let nseg = pts.len().saturating_sub(1).min(seg.len());
    if nseg == 0 {
        let c = pts.first().copied().unwrap_or(*p);
        return (c, (p - c).norm_squared());
    }
    // Walk forward while the distance improves, otherwise backward. Each neighbour is first
    // tested for whether it can be closer at all (a dot product) before it is projected on.
    let mut k = (*hint).min(nseg - 1);
    let mut best = project_on_segment_pre(p, &pts[k], &seg[k].0, seg[k].1);
    let mut moved = false;
    while k + 1 < nseg {
        // Segment k + 1 starts at pts[k + 1], a point of segment k: it can only be closer if p
        // lies ahead of that vertex along it.
        let (ab, inv_l2) = seg[k + 1];
        if (p - pts[k + 1]).dot(&ab) <= 0.0 {
            break;
        }
        let cand = project_on_segment_pre(p, &pts[k + 1], &ab, inv_l2);
        if cand.1 < best.1 {
            best = cand;
            k += 1;
            moved = true;
        } else {
            break;
        }
    }
    while !moved && k > 0 {
        // Likewise segment k - 1 ends at pts[k].
        let (ab, inv_l2) = seg[k - 1];
        if (p - pts[k]).dot(&ab) >= 0.0 {
            break;
        }
        let cand = project_on_segment_pre(p, &pts[k - 1], &ab, inv_l2);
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

/// Reference term over the control points in `range`: squared distance to the polyline `pts`
/// (`seg` its [`segment_table`]). `hints[i]` is the segment hint of control point `i`
/// (`hints.len() >= q.len()`).
pub fn reference(
    q: &[Vec3],
    range: Range<usize>,
    pts: &[Vec3],
    seg: &[(Vec3, f64)],
    hints: &mut [usize],
    w: f64,
    grad: &mut [Vec3],
) -> f64 {
    let mut cost = 0.0;
    for i in range {
        let (c, d2) = project_local(&q[i], pts, seg, &mut hints[i]);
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

    fn limits(v_mps: f64, v_up_mps: f64, v_down_mps: f64, a_mps2: f64) -> Limits {
        Limits {
            v_mps,
            v_up_mps,
            v_down_mps,
            a_mps2,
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
    fn fused_smoothness_and_feasibility_equal_the_two_terms() {
        let q = cps();
        let n = q.len();
        for form in [Smoothness::Jerk, Smoothness::Acceleration] {
            // Tight limits (hinges active, the vertical ones too) and loose ones (inactive).
            for l in [
                limits(1.0, 0.1, 0.12, 1.5),
                limits(100.0, 100.0, 100.0, 100.0),
            ] {
                let mut g_sep = vec![Vec3::zeros(); n];
                let c_sep = smoothness(&q, form, 1.7, &mut g_sep)
                    + feasibility(&q, 0.3, &l, 2.0, &mut g_sep);
                let mut g_fused = vec![Vec3::zeros(); n];
                let mut scratch = vec![Vec3::new(9.0, 9.0, 9.0); 3 * n];
                let c_fused = smoothness_and_feasibility(
                    &q,
                    form,
                    1.7,
                    0.3,
                    &l,
                    2.0,
                    &mut g_fused,
                    &mut scratch,
                );
                assert!((c_sep - c_fused).abs() <= 1e-12 * c_sep.abs(), "{form:?}");
                for (a, b) in g_sep.iter().zip(&g_fused) {
                    assert!(
                        (a - b).norm() <= 1e-12 * a.norm().max(1.0),
                        "{form:?} {a} {b}"
                    );
                }
            }
        }
        // Also for its own finite differences (the dt and weights as in the planner).
        let mut scratch = vec![Vec3::zeros(); 3 * n];
        check(
            &mut |q, g| {
                smoothness_and_feasibility(
                    q,
                    Smoothness::Jerk,
                    1.0,
                    0.3,
                    &limits(1.0, 0.1, 0.12, 1.5),
                    2.0,
                    g,
                    &mut scratch,
                )
            },
            &q,
            1e-5,
        );
    }

    #[test]
    fn feasibility_gradient() {
        let q = cps();
        // Limits low enough that both hinges are active somewhere.
        let l = limits(1.0, 100.0, 100.0, 1.5);
        check(&mut |q, g| feasibility(q, 0.3, &l, 2.0, g), &q, 1e-5);
        let mut g = vec![Vec3::zeros(); q.len()];
        let loose = limits(100.0, 100.0, 100.0, 100.0);
        assert!(feasibility(&q, 0.3, &loose, 2.0, &mut g) == 0.0);
        assert!(g.iter().all(|x| x.norm() == 0.0));
    }

    #[test]
    fn vertical_hinge_takes_the_climb_and_descent_limits_apart() {
        // A steep descent, 0.5 m down per 0.3 s knot span (1.67 m/s), 0.3 m east.
        let down: Vec<Vec3> = (0..12)
            .map(|i| {
                let x = i as f64 * 0.3;
                Vec3::new(x, 0.05 * (2.0 * x).sin(), 6.0 - 0.5 * i as f64)
            })
            .collect();
        let up: Vec<Vec3> = down.iter().map(|p| Vec3::new(p.x, p.y, -p.z)).collect();
        // Only the descent limit (1.5 m/s) is below the vertical speed: active on the way
        // down, zero on the mirrored way up (climb limit 3 m/s).
        let l = limits(100.0, 3.0, 1.5, 100.0);
        let mut g = vec![Vec3::zeros(); down.len()];
        assert_eq!(feasibility(&up, 0.3, &l, 2.0, &mut g), 0.0);
        assert!(g.iter().all(|x| x.norm() == 0.0));
        let n = check(&mut |q, g| feasibility(q, 0.3, &l, 2.0, g), &down, 1e-5);
        assert_eq!(n, down.len() * 3);
        // A step against its gradient slows the descent: an earlier point down, a later one up.
        let mut g = vec![Vec3::zeros(); down.len()];
        assert!(feasibility(&down, 0.3, &l, 2.0, &mut g) > 0.0);
        assert!(g[0].z > 0.0 && g[down.len() - 1].z < 0.0, "{g:?}");
        // The climb limit binds the mirrored path the same way.
        let tight_up = limits(100.0, 1.5, 3.0, 100.0);
        check(
            &mut |q, g| feasibility(q, 0.3, &tight_up, 2.0, g),
            &up,
            1e-5,
        );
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
                let mut seg = [(Vec3::zeros(), 0.0); 4];
                segment_table(&pts, &mut seg);
                reference(q, 0..n, &pts, &seg, &mut hints, 0.8, g)
            },
            &q,
            1e-5,
        );
    }

    #[test]
    fn neighbour_pretests_do_not_change_the_descent() {
        // A zigzag with sharp (> 90 degree) turns, where a neighbour can be closer than an
        // interior projection: the walk with pretests must end where a plain descent ends.
        let pts: Vec<Vec3> = (0..12)
            .map(|i| Vec3::new(i as f64 * 0.3, if i % 2 == 0 { 0.0 } else { 1.0 }, 0.0))
            .collect();
        let mut seg = vec![(Vec3::zeros(), 0.0); pts.len() - 1];
        segment_table(&pts, &mut seg);
        let plain = |p: &Vec3, hint: usize| {
            let d = |k: usize| project_on_segment(p, &pts[k], &pts[k + 1]).1;
            let mut k = hint;
            while k + 1 < seg.len() && d(k + 1) < d(k) {
                k += 1;
            }
            while k > 0 && d(k - 1) < d(k) {
                k -= 1;
            }
            (k, d(k))
        };
        for i in 0..400 {
            let f = i as f64;
            let p = Vec3::new(
                (f * 0.37).sin() * 2.0 + 1.6,
                (f * 0.71).cos() * 1.2 + 0.5,
                0.0,
            );
            let h0 = i % seg.len();
            let mut h = h0;
            let (_, d) = project_local(&p, &pts, &seg, &mut h);
            let (k_plain, d_plain) = plain(&p, h0);
            assert_eq!(h, k_plain, "point {i}");
            assert!((d - d_plain).abs() < 1e-12, "point {i}");
        }
    }

    #[test]
    fn local_projection_matches_brute_force() {
        let pts: Vec<Vec3> = (0..20)
            .map(|i| {
                let a = i as f64 * 0.3;
                Vec3::new(a.cos() * (1.0 + 0.1 * a), a.sin() * (1.0 + 0.1 * a), 0.0)
            })
            .collect();
        let mut seg = vec![(Vec3::zeros(), 0.0); pts.len() - 1];
        segment_table(&pts, &mut seg);
        let mut hint = 0;
        // A point sliding along the polyline: the local search tracks it.
        for k in 0..100 {
            let a = k as f64 * 0.055;
            let p = Vec3::new(a.cos() * 1.3, a.sin() * 1.3, 0.1);
            let (_, d_local) = project_local(&p, &pts, &seg, &mut hint);
            let d_brute = pts
                .windows(2)
                .map(|w| project_on_segment(&p, &w[0], &w[1]).1)
                .fold(f64::INFINITY, f64::min);
            assert!((d_local - d_brute).abs() < 1e-12, "step {k}");
        }
    }
}
