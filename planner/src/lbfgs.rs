//! Limited-memory BFGS with a strong-Wolfe line search, a fixed memory chosen at construction
//! and the caller's [`Deadline`] checked every iteration.
//!
//! ## Choices
//! - Memory `m` and the largest dimension are fixed by [`Lbfgs::new`]; `minimize` allocates
//!   nothing (all vectors are preallocated flat buffers, the correction pairs a ring buffer).
//! - Line search: bracketing phase then zoom (Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
//!   algorithms 3.5 and 3.6) with safeguarded cubic interpolation, accepting a step only when the
//!   strong Wolfe conditions hold (`c1 = 1e-4`, `c2 = 0.9`). Strong Wolfe guarantees `s.y > 0`, so
//!   the inverse-Hessian approximation stays positive definite; pairs with tiny curvature are
//!   skipped anyway.
//! - Stop on gradient norm, on a small relative cost decrease, on the iteration cap, on a failed
//!   line search (the current iterate is kept), or when the deadline expires — always with the
//!   best iterate in `x` and a status saying which.

use crate::Deadline;

/// The function being minimised: writes the gradient into `g` and returns the cost.
pub trait Objective {
    /// Cost at `x`, gradient into `g` (same length as `x`).
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> f64;
}

impl<F: FnMut(&[f64], &mut [f64]) -> f64> Objective for F {
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
        self(x, g)
    }
}

/// Stopping rules of one minimisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfgsSettings {
    /// Iteration cap.
    pub max_iterations: u32,
    /// Stop when `f_prev - f <= cost_tolerance * max(|f_prev|, 1e-12)`.
    pub cost_tolerance: f64,
    /// Stop when the Euclidean gradient norm is at most this.
    pub gradient_tolerance: f64,
    /// Function evaluations allowed per line search.
    pub max_line_search_evaluations: u32,
    /// Length (Euclidean, in the variables' units) of the first trial step, taken along the
    /// steepest descent before any curvature is known (later steps start at the quasi-Newton
    /// step, length 1 in its own scale).
    pub first_step_length: f64,
}

impl Default for LbfgsSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            cost_tolerance: 1e-6,
            gradient_tolerance: 1e-6,
            max_line_search_evaluations: 20,
            first_step_length: 1.0,
        }
    }
}

/// Why a minimisation stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LbfgsStatus {
    /// Gradient norm below tolerance.
    GradientConverged,
    /// Relative cost decrease below tolerance.
    CostConverged,
    /// Iteration cap reached.
    MaxIterations,
    /// The caller's deadline expired; `x` is the best iterate so far.
    DeadlineExpired,
    /// No step satisfying the Wolfe conditions was found; `x` is the last accepted iterate.
    LineSearchFailed,
    /// The cost or gradient at the start point is not finite.
    NotFinite,
    /// The problem is larger than the capacity given to [`Lbfgs::new`].
    TooLarge,
}

/// Outcome of [`Lbfgs::minimize`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfgsReport {
    /// Why it stopped.
    pub status: LbfgsStatus,
    /// Accepted iterations.
    pub iterations: u32,
    /// Objective evaluations.
    pub evaluations: u32,
    /// Cost at the returned `x`.
    pub cost: f64,
}

/// L-BFGS workspace: all buffers allocated here, none in [`Lbfgs::minimize`].
#[derive(Debug, Clone)]
pub struct Lbfgs {
    n_max: usize,
    m: usize,
    s: Vec<f64>,
    y: Vec<f64>,
    rho: Vec<f64>,
    alpha: Vec<f64>,
    g: Vec<f64>,
    d: Vec<f64>,
    x_trial: Vec<f64>,
    g_trial: Vec<f64>,
}

const C1: f64 = 1e-4;
const C2: f64 = 0.9;

/// Dot product with four independent partial sums: a single running sum is one long chain of
/// dependent additions (not vectorised, since floating-point addition is not associative), and
/// the two-loop recursion and line search spend most of their time here.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// `d += a x`.
#[inline]
fn axpy(d: &mut [f64], a: f64, x: &[f64]) {
    for (di, xi) in d.iter_mut().zip(x) {
        *di += a * xi;
    }
}

/// `d += a x`, then returns `dot(z, d)` of the updated `d`, in one pass (partial sums as in
/// [`dot`]).
#[inline]
fn axpy_dot(d: &mut [f64], a: f64, x: &[f64], z: &[f64]) -> f64 {
    let n = d.len().min(x.len()).min(z.len());
    let (d, x, z) = (&mut d[..n], &x[..n], &z[..n]);
    let mut acc = [0.0f64; 4];
    let mut cd = d.chunks_exact_mut(4);
    let mut cx = x.chunks_exact(4);
    let mut cz = z.chunks_exact(4);
    for ((dd, xx), zz) in (&mut cd).zip(&mut cx).zip(&mut cz) {
        for k in 0..4 {
            dd[k] += a * xx[k];
            acc[k] += zz[k] * dd[k];
        }
    }
    let mut tail = 0.0;
    for ((di, xi), zi) in cd
        .into_remainder()
        .iter_mut()
        .zip(cx.remainder())
        .zip(cz.remainder())
    {
        *di += a * xi;
        tail += zi * *di;
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// The ring slot `back` places behind `head` (`1 <= back <= m`), without an integer division.
#[inline]
fn ring_back(head: usize, back: usize, m: usize) -> usize {
    if head >= back {
        head - back
    } else {
        head + m - back
    }
}

/// Safeguarded cubic-interpolation minimiser between `a` (f_a, g_a) and `b` (f_b, g_b), kept in
/// the inner 80 % of the interval.
fn cubic_step(a: f64, fa: f64, ga: f64, b: f64, fb: f64, gb: f64) -> f64 {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let guard = 0.1 * (hi - lo);
    let d1 = ga + gb - 3.0 * (fa - fb) / (a - b);
    let disc = d1 * d1 - ga * gb;
    let mut t = 0.5 * (a + b);
    if disc >= 0.0 {
        let d2 = (b - a).signum() * disc.sqrt();
        let denom = gb - ga + 2.0 * d2;
        if denom.abs() > 1e-300 {
            t = b - (b - a) * (gb + d2 - d1) / denom;
        }
    }
    if !t.is_finite() {
        t = 0.5 * (a + b);
    }
    t.clamp(lo + guard, hi - guard)
}

impl Lbfgs {
    /// A workspace for problems of up to `n_max` variables with memory `memory` (>= 1).
    pub fn new(n_max: usize, memory: usize) -> Self {
        let m = memory.max(1);
        Self {
            n_max,
            m,
            s: vec![0.0; m * n_max],
            y: vec![0.0; m * n_max],
            rho: vec![0.0; m],
            alpha: vec![0.0; m],
            g: vec![0.0; n_max],
            d: vec![0.0; n_max],
            x_trial: vec![0.0; n_max],
            g_trial: vec![0.0; n_max],
        }
    }

    /// Largest problem size.
    pub fn capacity(&self) -> usize {
        self.n_max
    }

    /// Minimises `f` from `x` (updated in place to the best iterate).
    pub fn minimize<O: Objective + ?Sized, L: Deadline + ?Sized>(
        &mut self,
        x: &mut [f64],
        f: &mut O,
        settings: &LbfgsSettings,
        deadline: &mut L,
    ) -> LbfgsReport {
        let n = x.len();
        let mut rep = LbfgsReport {
            status: LbfgsStatus::TooLarge,
            iterations: 0,
            evaluations: 0,
            cost: f64::NAN,
        };
        if n > self.n_max {
            return rep;
        }
        let m = self.m;
        let mut fx = f.evaluate(x, &mut self.g[..n]);
        rep.evaluations = 1;
        rep.cost = fx;
        if !fx.is_finite() || !self.g[..n].iter().all(|v| v.is_finite()) {
            rep.status = LbfgsStatus::NotFinite;
            return rep;
        }
        let mut stored = 0usize; // pairs stored
        let mut head = 0usize; // next slot
        loop {
            let gnorm = dot(&self.g[..n], &self.g[..n]).sqrt();
            if gnorm <= settings.gradient_tolerance {
                rep.status = LbfgsStatus::GradientConverged;
                return rep;
            }
            if rep.iterations >= settings.max_iterations {
                rep.status = LbfgsStatus::MaxIterations;
                return rep;
            }
            if deadline.expired() {
                rep.status = LbfgsStatus::DeadlineExpired;
                return rep;
            }
            // Two-loop recursion: d = -H g. Each correction's update of d is fused with the dot
            // product the next correction needs (one pass over d instead of two).
            self.d[..n].copy_from_slice(&self.g[..n]);
            let nm = self.n_max;
            let mut next_dot = if stored > 0 {
                let j = ring_back(head, 1, m);
                dot(&self.s[j * nm..j * nm + n], &self.d[..n])
            } else {
                0.0
            };
            for k in 0..stored {
                let j = ring_back(head, k + 1, m);
                let a = self.rho[j] * next_dot;
                self.alpha[j] = a;
                let yj = &self.y[j * nm..j * nm + n];
                next_dot = if k + 1 < stored {
                    let jn = ring_back(head, k + 2, m);
                    axpy_dot(&mut self.d[..n], -a, yj, &self.s[jn * nm..jn * nm + n])
                } else {
                    axpy(&mut self.d[..n], -a, yj);
                    0.0
                };
            }
            let mut step0 = 1.0;
            if stored > 0 {
                let j = ring_back(head, 1, m);
                let yj = &self.y[j * nm..j * nm + n];
                let gamma = 1.0 / (self.rho[j] * dot(yj, yj));
                for di in self.d[..n].iter_mut() {
                    *di *= gamma;
                }
            } else {
                step0 = settings.first_step_length / gnorm.max(1e-12);
            }
            if stored > 0 {
                let j = ring_back(head, stored, m);
                next_dot = dot(&self.y[j * nm..j * nm + n], &self.d[..n]);
            }
            for k in (0..stored).rev() {
                let j = ring_back(head, k + 1, m);
                let b = self.rho[j] * next_dot;
                let sj = &self.s[j * nm..j * nm + n];
                let a = self.alpha[j];
                next_dot = if k > 0 {
                    let jn = ring_back(head, k, m);
                    axpy_dot(&mut self.d[..n], a - b, sj, &self.y[jn * nm..jn * nm + n])
                } else {
                    axpy(&mut self.d[..n], a - b, sj);
                    0.0
                };
            }
            for di in self.d[..n].iter_mut() {
                *di = -*di;
            }
            let mut dg0 = dot(&self.d[..n], &self.g[..n]);
            if dg0.is_nan() || dg0 >= 0.0 {
                // Not a descent direction: reset to steepest descent.
                stored = 0;
                for (di, gi) in self.d[..n].iter_mut().zip(&self.g[..n]) {
                    *di = -gi;
                }
                dg0 = -gnorm * gnorm;
                step0 = settings.first_step_length / gnorm.max(1e-12);
            }
            let f_prev = fx;
            match self.line_search(x, f, fx, dg0, step0, settings, &mut rep.evaluations) {
                Some((alpha, f_new)) => {
                    // s = alpha d, y = g_new - g; then x, g <- trial.
                    let j = head;
                    let base = j * self.n_max;
                    let (sj, yj) = (&mut self.s[base..base + n], &mut self.y[base..base + n]);
                    for (si, di) in sj.iter_mut().zip(&self.d[..n]) {
                        *si = alpha * di;
                    }
                    for ((yi, gt), g) in yj.iter_mut().zip(&self.g_trial[..n]).zip(&self.g[..n]) {
                        *yi = gt - g;
                    }
                    let sy = dot(sj, yj);
                    if sy > 1e-16 {
                        self.rho[j] = 1.0 / sy;
                        head = if head + 1 == m { 0 } else { head + 1 };
                        stored = (stored + 1).min(m);
                    }
                    x.copy_from_slice(&self.x_trial[..n]);
                    std::mem::swap(&mut self.g, &mut self.g_trial);
                    fx = f_new;
                    rep.cost = fx;
                    rep.iterations += 1;
                    if f_prev - fx <= settings.cost_tolerance * f_prev.abs().max(1e-12) {
                        rep.status = LbfgsStatus::CostConverged;
                        return rep;
                    }
                }
                None => {
                    rep.status = LbfgsStatus::LineSearchFailed;
                    return rep;
                }
            }
        }
    }

    /// Evaluates phi(alpha) = f(x + alpha d) into x_trial/g_trial; returns (phi, phi').
    fn phi<O: Objective + ?Sized>(
        &mut self,
        x: &[f64],
        f: &mut O,
        alpha: f64,
        evals: &mut u32,
    ) -> (f64, f64) {
        let n = x.len();
        for ((xt, xi), di) in self.x_trial[..n].iter_mut().zip(x).zip(&self.d[..n]) {
            *xt = xi + alpha * di;
        }
        let v = f.evaluate(&self.x_trial[..n], &mut self.g_trial[..n]);
        *evals += 1;
        let dv = dot(&self.g_trial[..n], &self.d[..n]);
        if v.is_finite() && dv.is_finite() {
            (v, dv)
        } else {
            (f64::INFINITY, f64::NAN)
        }
    }

    /// Strong-Wolfe line search; on success x_trial/g_trial hold the accepted point.
    #[allow(clippy::too_many_arguments)]
    fn line_search<O: Objective + ?Sized>(
        &mut self,
        x: &[f64],
        f: &mut O,
        f0: f64,
        dg0: f64,
        step0: f64,
        settings: &LbfgsSettings,
        evals: &mut u32,
    ) -> Option<(f64, f64)> {
        let budget = settings.max_line_search_evaluations.max(2);
        let mut used = 0u32;
        let (mut a_prev, mut f_prev, mut g_prev) = (0.0, f0, dg0);
        let mut a = step0;
        let wolfe_curv = -C2 * dg0;
        // Bracketing phase.
        let (mut lo, mut flo, mut glo, mut hi, mut fhi, mut ghi);
        loop {
            let (fa, ga) = self.phi(x, f, a, evals);
            used += 1;
            if fa > f0 + C1 * a * dg0 || (used > 1 && fa >= f_prev) || !ga.is_finite() {
                (lo, flo, glo, hi, fhi, ghi) = (a_prev, f_prev, g_prev, a, fa, ga);
                break;
            }
            if ga.abs() <= wolfe_curv {
                return Some((a, fa));
            }
            if ga >= 0.0 {
                (lo, flo, glo, hi, fhi, ghi) = (a, fa, ga, a_prev, f_prev, g_prev);
                break;
            }
            if used >= budget {
                return None;
            }
            (a_prev, f_prev, g_prev) = (a, fa, ga);
            a *= 2.0;
        }
        // Zoom phase.
        while used < budget {
            let aj = if ghi.is_finite() && fhi.is_finite() {
                cubic_step(lo, flo, glo, hi, fhi, ghi)
            } else {
                0.5 * (lo + hi)
            };
            if (hi - lo).abs() < 1e-14 * lo.abs().max(1e-10) {
                break;
            }
            let (fa, ga) = self.phi(x, f, aj, evals);
            used += 1;
            if fa > f0 + C1 * aj * dg0 || fa >= flo || !ga.is_finite() {
                (hi, fhi, ghi) = (aj, fa, ga);
            } else {
                if ga.abs() <= wolfe_curv {
                    return Some((aj, fa));
                }
                if ga * (hi - lo) >= 0.0 {
                    (hi, fhi, ghi) = (lo, flo, glo);
                }
                (lo, flo, glo) = (aj, fa, ga);
            }
        }
        // Budget spent: accept the best sufficient-decrease point if there is one.
        if lo > 0.0 && flo < f0 {
            let (fa, _) = self.phi(x, f, lo, evals);
            return Some((lo, fa));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CountdownDeadline, NoDeadline};

    fn rosenbrock(x: &[f64], g: &mut [f64]) -> f64 {
        let mut f = 0.0;
        g.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..x.len() - 1 {
            let a = x[i + 1] - x[i] * x[i];
            let b = 1.0 - x[i];
            f += 100.0 * a * a + b * b;
            g[i] += -400.0 * a * x[i] - 2.0 * b;
            g[i + 1] += 200.0 * a;
        }
        f
    }

    #[test]
    fn minimises_rosenbrock() {
        let mut opt = Lbfgs::new(10, 6);
        let mut x = [-1.2, 1.0, -1.2, 1.0, -1.2, 1.0];
        let s = LbfgsSettings {
            max_iterations: 500,
            cost_tolerance: 0.0,
            gradient_tolerance: 1e-8,
            max_line_search_evaluations: 30,
            first_step_length: 1.0,
        };
        let mut f = rosenbrock;
        let r = opt.minimize(&mut x, &mut f, &s, &mut NoDeadline);
        assert_eq!(r.status, LbfgsStatus::GradientConverged, "{r:?}");
        assert!(x.iter().all(|v| (v - 1.0).abs() < 1e-6), "{x:?}");
        assert!(r.cost < 1e-12);
    }

    #[test]
    fn quadratic_converges_fast() {
        let mut opt = Lbfgs::new(4, 4);
        let mut x = [3.0, -2.0, 1.0, 5.0];
        let diag = [1.0, 10.0, 100.0, 3.0];
        let mut f = |x: &[f64], g: &mut [f64]| {
            let mut c = 0.0;
            for i in 0..4 {
                c += 0.5 * diag[i] * x[i] * x[i];
                g[i] = diag[i] * x[i];
            }
            c
        };
        let s = LbfgsSettings {
            gradient_tolerance: 1e-10,
            cost_tolerance: 0.0,
            ..LbfgsSettings::default()
        };
        let r = opt.minimize(&mut x, &mut f, &s, &mut NoDeadline);
        assert_eq!(r.status, LbfgsStatus::GradientConverged);
        // Matches an independent numpy L-BFGS (unit steps accepted): ~55 iterations to 1e-10.
        assert!(r.iterations < 80, "{r:?}");
        assert!(x.iter().all(|v| v.abs() < 1e-9));
    }

    #[test]
    fn deadline_returns_best_so_far() {
        let mut opt = Lbfgs::new(6, 6);
        let x0 = [-1.2, 1.0, -1.2, 1.0, -1.2, 1.0];
        let mut x = x0;
        let mut g = [0.0; 6];
        let f0 = rosenbrock(&x0, &mut g);
        let mut f = rosenbrock;
        let mut dl = CountdownDeadline {
            remaining_checks: 3,
        };
        let r = opt.minimize(&mut x, &mut f, &LbfgsSettings::default(), &mut dl);
        assert_eq!(r.status, LbfgsStatus::DeadlineExpired);
        assert_eq!(r.iterations, 3);
        assert!(r.cost < f0);
        assert!((rosenbrock(&x, &mut g) - r.cost).abs() < 1e-12);
    }

    #[test]
    fn too_large_and_not_finite() {
        let mut opt = Lbfgs::new(2, 3);
        let mut x = [0.0; 3];
        let mut f = |_: &[f64], _: &mut [f64]| 0.0;
        let r = opt.minimize(&mut x, &mut f, &LbfgsSettings::default(), &mut NoDeadline);
        assert_eq!(r.status, LbfgsStatus::TooLarge);
        let mut x = [0.0; 2];
        let mut f = |_: &[f64], _: &mut [f64]| f64::NAN;
        let r = opt.minimize(&mut x, &mut f, &LbfgsSettings::default(), &mut NoDeadline);
        assert_eq!(r.status, LbfgsStatus::NotFinite);
    }
}
