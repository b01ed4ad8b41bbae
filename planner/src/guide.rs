//! Detours for the initial fit: pushes runs of control points that start inside an obstacle's
//! clearance sideways (or up/down) until they are clear, before the optimiser sees them.
//!
//! ## Why
//! The obstacle term follows the distance field's gradient, which inside a thin obstacle (a wall
//! crossed head-on) points *along* the path: control points are pushed apart lengthwise and the
//! curve goes through between them. EGO-Planner answers with a guiding A* path; this is the cheap
//! version: for each run of colliding control points try a smooth lateral bump of growing
//! amplitude on either side (then vertically), and keep the smallest one that is clear at every
//! control point and every midpoint. It also hands L-BFGS a start in the right homotopy class, so
//! it converges in fewer iterations.

use crate::{DistanceField, Vec3};

/// Bump amplitude step, m.
const STEP_M: f64 = 0.2;
/// Largest bump tried, in steps of [`STEP_M`] (3 m).
const MAX_STEPS: usize = 15;
/// Control points of ramp on each side of a colliding run.
const RAMP: usize = 2;

fn clear<D: DistanceField + ?Sized>(field: &D, p: &Vec3, d_thr: f64) -> bool {
    field.contains(p) && field.distance(p) >= d_thr
}

/// Profile weight of control point `i` for the run `[a, b]` extended by the ramp.
fn weight(i: usize, a: usize, b: usize) -> f64 {
    let k = if i < a { a - i } else { i.saturating_sub(b) };
    // cos^2(pi/2 * k / (RAMP + 1)) for k = 0, 1, 2 (RAMP = 2), tabulated.
    const W: [f64; RAMP + 1] = [1.0, 0.75, 0.25];
    W.get(k).copied().unwrap_or(0.0)
}

/// Most points (control points and midpoints) one run's search remembers distances of.
const CACHE: usize = 64;

/// The smallest bump amplitude along `dir` (searched upwards from [`STEP_M`], below `cap`) that
/// clears every point of `q[ea..=eb]` and every midpoint up to `q[eb + 1]`. A failing point at
/// distance `d` with weight `w` needs at least `(d_thr - d) / w` more amplitude (the field is
/// 1-Lipschitz), so the search jumps by that much.
///
/// Each point's distance at the amplitude it was last queried at is remembered: a point of
/// weight `w` queried clear at distance `d` and amplitude `amp0` is still clear at `amp` when
/// `d - w (amp - amp0) |dir|_1 >= d_thr` ([`crate::cost::field_change_bound`]), and is not
/// queried again. The decisions, and so the result, are the ones
/// of querying every point every time.
#[allow(clippy::too_many_arguments)]
fn smallest_amplitude<D: DistanceField + ?Sized>(
    q: &[Vec3],
    ea: usize,
    eb: usize,
    a: usize,
    b: usize,
    dir: Vec3,
    field: &D,
    d_thr: f64,
    cap: f64,
) -> Option<f64> {
    let max_amp = MAX_STEPS as f64 * STEP_M;
    let mut amp = STEP_M;
    // (amplitude, distance) of each point's last query; NaN amplitude = never queried.
    let mut seen = [(f64::NAN, 0.0f64); CACHE];
    let dir_l1 = crate::cost::field_change_bound(&dir);
    'grow: while amp <= max_amp && amp < cap {
        let shifted = |j: usize| q[j] + dir * (amp * weight(j, a, b));
        let mut prev = q[ea - 1];
        #[allow(clippy::needless_range_loop)] // j indexes q and the profile weight together
        for j in ea..=eb + 1 {
            let (p, w) = if j <= eb {
                (shifted(j), weight(j, a, b))
            } else {
                (q[j], 0.0)
            };
            let mid = (p + prev) * 0.5;
            let w_mid = 0.5 * (w + if j > ea { weight(j - 1, a, b) } else { 0.0 });
            for (slot, (pt, wt)) in [(p, w), (mid, w_mid)].into_iter().enumerate() {
                if j > eb && wt == 0.0 && pt == p {
                    continue; // the fixed neighbour itself is not ours to clear
                }
                let c = 2 * (j - ea) + slot;
                if let Some(&(amp0, d0)) = seen.get(c) {
                    if amp0.is_finite() && d0 - dir_l1 * wt * (amp - amp0) >= d_thr {
                        continue; // provably still clear (and it was inside the map)
                    }
                }
                if !field.contains(&pt) {
                    return None;
                }
                let d = field.distance(&pt);
                if let Some(e) = seen.get_mut(c) {
                    *e = (amp, d);
                }
                if d < d_thr {
                    if wt <= 1e-6 {
                        return None;
                    }
                    amp += ((d_thr - d) / wt).max(0.02);
                    continue 'grow;
                }
            }
            prev = p;
        }
        return Some(amp);
    }
    None
}

/// Applies detours to `q[lo..hi]` (the free control points; `q[lo-1]` and `q[hi]` exist and stay
/// put). Returns the number of runs moved.
pub fn detour<D: DistanceField + ?Sized>(
    q: &mut [Vec3],
    lo: usize,
    hi: usize,
    field: &D,
    d_thr_m: f64,
) -> usize {
    let mut moved = 0;
    let mut i = lo;
    while i < hi {
        if clear(field, &q[i], d_thr_m) {
            i += 1;
            continue;
        }
        let a = i;
        let mut b = i;
        while b + 1 < hi && !clear(field, &q[b + 1], d_thr_m) {
            b += 1;
        }
        let ea = a.saturating_sub(RAMP).max(lo);
        let eb = (b + RAMP).min(hi - 1);
        // Lateral direction: horizontal normal to the run's chord.
        let t = q[(b + 1).min(q.len() - 1)] - q[a.saturating_sub(1)];
        let lat = Vec3::new(-t.y, t.x, 0.0);
        let lat = if lat.norm() > 1e-9 {
            lat.normalize()
        } else {
            Vec3::y()
        };
        let mut best: Option<(f64, Vec3)> = None;
        for (pass, dirs) in [[lat, -lat], [Vec3::z(), -Vec3::z()]].iter().enumerate() {
            for &dir in dirs {
                // Only a smaller amplitude than the best so far would be kept.
                let cap = best.map_or(f64::INFINITY, |(b_amp, _)| b_amp);
                if let Some(amp) = smallest_amplitude(q, ea, eb, a, b, dir, field, d_thr_m, cap) {
                    if best.is_none_or(|(b_amp, _)| amp < b_amp) {
                        best = Some((amp, dir));
                    }
                }
            }
            if best.is_some() || pass == 1 {
                break;
            }
        }
        if let Some((amp, dir)) = best {
            for (j, qj) in q.iter_mut().enumerate().take(eb + 1).skip(ea) {
                *qj += dir * (amp * weight(j, a, b));
            }
            moved += 1;
        }
        i = b + 1;
    }
    moved
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cylinder of radius 0.5 at the origin.
    struct Cyl;
    impl DistanceField for Cyl {
        fn distance(&self, p: &Vec3) -> f64 {
            p.x.hypot(p.y) - 0.5
        }
        fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
            let n = p.x.hypot(p.y);
            (n - 0.5, Vec3::new(p.x / n, p.y / n, 0.0))
        }
    }

    #[test]
    fn run_through_a_cylinder_is_pushed_clear() {
        let mut q: Vec<Vec3> = (0..21)
            .map(|i| Vec3::new(-4.0 + 0.4 * i as f64, 0.0, 1.0))
            .collect();
        let moved = detour(&mut q, 3, 18, &Cyl, 0.6);
        assert_eq!(moved, 1);
        for p in &q[3..18] {
            assert!(Cyl.distance(p) >= 0.6 - 1e-12, "{p}");
        }
        // Points far from the obstacle did not move.
        assert!((q[3] - Vec3::new(-2.8, 0.0, 1.0)).norm() < 1e-12);
        assert!((q[17] - Vec3::new(2.8, 0.0, 1.0)).norm() < 1e-12);
    }
}
