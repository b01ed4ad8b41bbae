//! The replanner: reference window -> initial B-spline fit -> L-BFGS over the free control points
//! -> time re-allocation -> validation.
//!
//! ## Overview
//! The first three control points are fixed by the start state (p, v, a) and the last three by
//! the local goal at rest, so every plan starts where the vehicle is and ends stopped at a point of
//! the reference (a safe end should the next replan never come). The free control points minimise
//! the cost of [`crate::cost`]. When the result exceeds v_max/a_max, or the climb or descent
//! limit (PX4 clamps vertical speed separately), the knot span is scaled by the violation ratio (Fast-Planner's time re-allocation: the shape is kept, the time is stretched),
//! the start points are refitted to the new span and the optimisation resumes warm. When the
//! result violates d_min the obstacle weight is raised and the optimisation resumes.
//!
//! ## Allocation
//! [`Planner::new`] allocates every buffer; [`Planner::replan`] allocates nothing (proven by the
//! counting-allocator test `tests/replan_alloc.rs`).

use crate::bspline;
use crate::cost;
use crate::guide;
use crate::lbfgs::{Lbfgs, LbfgsSettings, LbfgsStatus, Objective};
use crate::outcome::{BadInputReason, PlanOutcome, PlanStats};
use crate::params::{ParamError, PlannerParams};
use crate::profile::Trapezoid;
use crate::reference::{Reference, MAX_REFERENCE_POINTS};
use crate::trajectory::Trajectory;
use crate::validate;
use crate::{Deadline, DistanceField, Vec3};
use thiserror::Error;

/// The vehicle state a replan starts from (ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    /// Position, m.
    pub p_enu_m: Vec3,
    /// Velocity, m/s.
    pub v_enu_mps: Vec3,
    /// Acceleration, m/s^2.
    pub a_enu_mps2: Vec3,
}

impl StartState {
    /// At rest at `p_enu_m`.
    pub fn at_rest(p_enu_m: Vec3) -> Self {
        Self {
            p_enu_m,
            v_enu_mps: Vec3::zeros(),
            a_enu_mps2: Vec3::zeros(),
        }
    }

    /// The state of a trajectory sample (receding horizon: the next replan starts where the
    /// vehicle is on the last plan).
    pub fn from_sample(s: &crate::TrajectorySample) -> Self {
        Self {
            p_enu_m: s.p_enu_m,
            v_enu_mps: s.v_enu_mps,
            a_enu_mps2: s.a_enu_mps2,
        }
    }

    fn is_finite(&self) -> bool {
        [self.p_enu_m, self.v_enu_mps, self.a_enu_mps2]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
    }
}

/// Construction errors.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlannerError {
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
}

/// The hinge aims this fraction inside the limits, so the converged spline (where the hinge
/// balances the other terms) lands within them and re-allocation is the exception.
const FEASIBILITY_MARGIN: f64 = 0.95;
/// The first L-BFGS step (steepest descent, before any curvature is known) moves the free
/// control points by this fraction of their spacing in all (Euclidean norm over all of them).
/// A full spacing overshoots on the forest and the line search needs three more evaluations to
/// come back; a quarter is accepted at once or after one.
const FIRST_STEP_FRACTION: f64 = 0.25;
/// Re-allocation stretches time to this fraction of the limits.
const REALLOCATION_TARGET: f64 = 0.97;
/// Times the obstacle weight is raised (and the reference weight lowered) when validation finds
/// a violation.
const COLLISION_RETRIES: u32 = 2;
/// Fraction of a_max the initial speed profile accelerates and brakes at.
const PROFILE_ACCEL_FRACTION: f64 = 0.5;
/// Fewest knot spans of a plan: near the end of the reference a short window still gets
/// enough free control points (MIN_SEGMENTS - 3) to brake to rest within the limits.
const MIN_SEGMENTS: usize = 8;
/// Smallest knot span of an initial fit, s.
const MIN_DT_S: f64 = 0.02;
/// Clearance is sampled exactly below d_min + this, m (see [`validate::min_clearance`]).
const EXACT_CLEARANCE_BAND_M: f64 = 0.3;
/// Step of the walk back from a local goal inside the clearance, m.
const GOAL_BACKOFF_STEP_M: f64 = 0.1;
/// How far behind the previous projection the next one may land, m.
/// On a fresh reference, a vehicle this close to its first horizon projects there (m).
const FRESH_START_RADIUS_M: f64 = 1.0;
const PROJECTION_BACKTRACK_M: f64 = 1.0;

/// The B-spline replanner. All memory is allocated in [`Planner::new`].
#[derive(Debug, Clone)]
pub struct Planner {
    params: PlannerParams,
    lbfgs: Lbfgs,
    reference: Box<Reference>,
    window: Vec<Vec3>,
    window_segments: Vec<(Vec3, f64)>,
    q: Vec<Vec3>,
    grad: Vec<Vec3>,
    /// The gradients with respect to the first, second and third differences (fused cost).
    diff_scratch: Vec<Vec3>,
    hints: Vec<usize>,
    obstacle_cache: Vec<(Vec3, f64)>,
    x: Vec<f64>,
    trajectory: Trajectory,
    s_star_m: Option<f64>,
}

/// The cost over the free control points of one replan.
struct Problem<'a, D: ?Sized> {
    q: &'a mut [Vec3],
    grad: &'a mut [Vec3],
    diff_scratch: &'a mut [Vec3],
    hints: &'a mut [usize],
    obstacle_cache: &'a mut [(Vec3, f64)],
    window: &'a [Vec3],
    window_segments: &'a [(Vec3, f64)],
    field: &'a D,
    params: &'a PlannerParams,
    dt_s: f64,
    w_obstacle: f64,
    w_reference: f64,
}

impl<D: DistanceField + ?Sized> Objective for Problem<'_, D> {
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> f64 {
        let n = self.q.len();
        let free = 3..n - 3;
        for (k, i) in free.clone().enumerate() {
            self.q[i] = Vec3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]);
        }
        self.grad.iter_mut().for_each(|v| *v = Vec3::zeros());
        let p = self.params;
        let mut c = cost::smoothness_and_feasibility(
            self.q,
            p.smoothness,
            p.w_smooth,
            self.dt_s,
            &cost::Limits {
                v_mps: p.v_max_mps * FEASIBILITY_MARGIN,
                v_up_mps: p.v_max_up_mps * FEASIBILITY_MARGIN,
                v_down_mps: p.v_max_down_mps * FEASIBILITY_MARGIN,
                a_mps2: p.a_max_mps2 * FEASIBILITY_MARGIN,
            },
            p.w_feasibility,
            self.grad,
            self.diff_scratch,
        );
        c += cost::obstacle_cached(
            self.q,
            free.clone(),
            self.field,
            p.d_min_m + p.obstacle_margin_m,
            self.w_obstacle,
            self.grad,
            self.obstacle_cache,
        );
        c += cost::reference(
            self.q,
            free.clone(),
            self.window,
            self.window_segments,
            self.hints,
            self.w_reference,
            self.grad,
        );
        for (k, i) in free.enumerate() {
            g[3 * k] = self.grad[i].x;
            g[3 * k + 1] = self.grad[i].y;
            g[3 * k + 2] = self.grad[i].z;
        }
        c
    }
}

impl Planner {
    /// A planner with every buffer sized for `params.max_control_points`.
    ///
    /// # Errors
    /// [`PlannerError::Param`] naming the first invalid field.
    pub fn new(params: PlannerParams) -> Result<Self, PlannerError> {
        params.validate()?;
        let n = params.max_control_points;
        Ok(Self {
            params,
            lbfgs: Lbfgs::new(3 * n, params.lbfgs_memory),
            reference: Box::new(Reference::new()),
            window: vec![Vec3::zeros(); MAX_REFERENCE_POINTS + 2],
            window_segments: vec![(Vec3::zeros(), 0.0); MAX_REFERENCE_POINTS + 1],
            q: vec![Vec3::zeros(); n],
            grad: vec![Vec3::zeros(); n],
            diff_scratch: vec![Vec3::zeros(); 3 * n],
            hints: vec![0; n],
            obstacle_cache: vec![(Vec3::zeros(), f64::NEG_INFINITY); n],
            x: vec![0.0; 3 * n],
            trajectory: Trajectory::hold(Vec3::zeros()),
            s_star_m: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &PlannerParams {
        &self.params
    }

    /// The last replan's trajectory (see [`PlanOutcome`] for what it holds on each outcome);
    /// a hold at the origin before the first replan.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The vehicle's arc-length position on the reference at the last replan, m.
    pub fn progress_m(&self) -> Option<f64> {
        self.s_star_m
    }

    /// Forget the progress along the reference (the next projection searches all of it).
    pub fn reset_progress(&mut self) {
        self.s_star_m = None;
    }

    /// Plans from `start` along `reference` through `field` within `deadline`.
    ///
    /// `deadline` is asked once before anything else (already expired = zero budget, `BadInput`)
    /// and then once per L-BFGS iteration.
    pub fn replan<D: DistanceField + ?Sized, L: Deadline + ?Sized>(
        &mut self,
        start: &StartState,
        reference: &[Vec3],
        field: &D,
        deadline: &mut L,
    ) -> PlanOutcome {
        if deadline.expired() {
            return PlanOutcome::BadInput(BadInputReason::ZeroBudget);
        }
        if !start.is_finite() {
            return PlanOutcome::BadInput(BadInputReason::NonFiniteStart);
        }
        if !field.contains(&start.p_enu_m) {
            return PlanOutcome::BadInput(BadInputReason::StartOutsideMap);
        }
        if !self.reference.is_same(reference) {
            if let Err(e) = self.reference.load(reference) {
                self.s_star_m = None;
                return PlanOutcome::BadInput(e);
            }
            self.s_star_m = None;
        }
        let p = self.params;
        let total_m = self.reference.length_m();
        let horizon_m = p
            .horizon_m
            .min((p.max_control_points - 3) as f64 * p.control_point_spacing_m);
        let s_star = match self.s_star_m {
            Some(prev) => self.reference.project(
                &start.p_enu_m,
                prev - PROJECTION_BACKTRACK_M,
                prev + horizon_m + PROJECTION_BACKTRACK_M,
            ),
            None => {
                // A fresh reference: prefer its beginning when the vehicle is there (a closed
                // loop ends where it starts; the global nearest point may be its end).
                let s_near = self
                    .reference
                    .project(&start.p_enu_m, 0.0, horizon_m.min(total_m));
                if (self.reference.point_at(s_near) - start.p_enu_m).norm() <= FRESH_START_RADIUS_M
                {
                    s_near
                } else {
                    self.reference.project(&start.p_enu_m, 0.0, total_m)
                }
            }
        };
        self.s_star_m = Some(s_star);

        // Local goal: s* + horizon, walked back while inside the clearance.
        let d_goal = p.d_min_m + p.obstacle_margin_m;
        let s_goal_nominal = (s_star + horizon_m).min(total_m);
        let mut s_goal = s_goal_nominal;
        while s_goal - GOAL_BACKOFF_STEP_M > s_star + p.control_point_spacing_m
            && field.distance(&self.reference.point_at(s_goal)) < d_goal
        {
            s_goal -= GOAL_BACKOFF_STEP_M;
        }
        if field.distance(&self.reference.point_at(s_goal)) < d_goal {
            s_goal = s_goal_nominal;
        }
        let nw = self.reference.window(s_star, s_goal, &mut self.window);
        cost::segment_table(&self.window[..nw], &mut self.window_segments);
        let nseg_w = nw.saturating_sub(1);

        // Initial fit.
        let len_m = (s_goal - s_star).max(0.0);
        let nseg = ((len_m / p.control_point_spacing_m).ceil() as usize)
            .clamp(MIN_SEGMENTS, p.max_control_points - 3);
        let n = nseg + 3;
        let p_star = self.reference.point_at(s_star);
        let tangent = self.reference.point_at(s_star + 0.1) - p_star;
        let v_along = if tangent.norm() > 1e-9 {
            start.v_enu_mps.dot(&tangent.normalize())
        } else {
            0.0
        };
        let profile = Trapezoid::new(
            len_m,
            v_along,
            p.nominal_speed_mps,
            p.a_max_mps2 * PROFILE_ACCEL_FRACTION,
        );
        let mut dt_s = (profile.duration_s() / nseg as f64).max(MIN_DT_S);
        let goal = self.reference.point_at(s_goal);
        let offset = start.p_enu_m - p_star;
        for i in 3..n - 3 {
            let s = profile.s_at((i - 1) as f64 * dt_s);
            let frac = if len_m > 0.0 { s / len_m } else { 1.0 };
            self.q[i] = self.reference.point_at(s_star + s) + offset * (1.0 - frac);
        }
        for i in n - 3..n {
            self.q[i] = goal;
        }
        self.set_start(start, dt_s, n);
        guide::detour(&mut self.q[..n], 3, n - 3, field, d_goal);
        let nfree = n - 6;
        // The field may differ from the last replan's: forget every cached distance.
        self.obstacle_cache[..n].fill((Vec3::zeros(), f64::NEG_INFINITY));
        for (k, i) in (3..n - 3).enumerate() {
            self.x[3 * k] = self.q[i].x;
            self.x[3 * k + 1] = self.q[i].y;
            self.x[3 * k + 2] = self.q[i].z;
            // Hint: the segment of the window nearest the initial point (window is monotone).
            self.hints[i] = 0;
        }
        for i in 3..n - 3 {
            let mut h = if i > 3 { self.hints[i - 1] } else { 0 };
            cost::project_local(
                &self.q[i],
                &self.window[..nw],
                &self.window_segments[..nseg_w],
                &mut h,
            );
            self.hints[i] = h;
        }

        let settings = LbfgsSettings {
            max_iterations: p.max_iterations,
            cost_tolerance: p.cost_tolerance,
            gradient_tolerance: p.gradient_tolerance,
            max_line_search_evaluations: 20,
            first_step_length: FIRST_STEP_FRACTION * p.control_point_spacing_m,
        };
        let mut stats = PlanStats::default();
        let mut w_obstacle = p.w_obstacle;
        let mut w_reference = p.w_reference;
        let mut collision_retries = 0;
        let mut expired = false;
        let mut last_clearance;
        // (max |v|, (max climb, max descent), max |a|) of the current control points, when
        // computed since they changed.
        let mut last_dynamics;
        let mut optimize = true;
        loop {
            last_clearance = None;
            last_dynamics = None;
            if optimize {
                let report = {
                    let (q, grad, hints) = (&mut self.q[..n], &mut self.grad[..n], &mut self.hints);
                    let mut problem = Problem {
                        q,
                        grad,
                        diff_scratch: &mut self.diff_scratch[..3 * n],
                        hints: &mut hints[..n],
                        obstacle_cache: &mut self.obstacle_cache[..n],
                        window: &self.window[..nw],
                        window_segments: &self.window_segments[..nseg_w],
                        field,
                        params: &self.params,
                        dt_s,
                        w_obstacle,
                        w_reference,
                    };
                    self.lbfgs
                        .minimize(&mut self.x[..3 * nfree], &mut problem, &settings, deadline)
                };
                stats.iterations += report.iterations;
                stats.evaluations += report.evaluations;
                stats.final_cost = report.cost;
                stats.lbfgs_status = Some(report.status);
                self.load_free(n);
                if report.status == LbfgsStatus::DeadlineExpired {
                    expired = true;
                    break;
                }
            }
            let (_, a_bound) = validate::dynamic_bounds(&self.q[..n], dt_s);
            let v_seen = validate::max_speed(&self.q[..n], dt_s);
            let (up, down) = validate::max_vertical_speeds(&self.q[..n], dt_s);
            last_dynamics = Some((v_seen, (up, down), a_bound));
            let ratio = (v_seen / p.v_max_mps)
                .max(up / p.v_max_up_mps)
                .max(down / p.v_max_down_mps)
                .max((a_bound / p.a_max_mps2).sqrt());
            if ratio > 1.0 && !optimize {
                // The stretched spline alone is still infeasible (the fixed start state
                // deforms its first segments): re-optimise at this knot span, then check again.
                optimize = true;
                continue;
            }
            if ratio > 1.0 && stats.reallocations < p.max_reallocations {
                // Time re-allocation: stretch the knot span, refit the start points, and check
                // the stretched spline as it is first (its shape is unchanged, so it is almost
                // always feasible now). Re-optimise only if the start constraint keeps it
                // infeasible.
                dt_s *= ratio / REALLOCATION_TARGET;
                self.set_start(start, dt_s, n);
                stats.reallocations += 1;
                optimize = false;
                continue;
            }
            if ratio > 1.0 {
                break; // infeasible after every re-allocation allowed
            }
            let (clear, _) = validate::min_clearance(
                &self.q[..n],
                dt_s,
                field,
                p.validation_step_s,
                p.d_min_m + EXACT_CLEARANCE_BAND_M,
            );
            last_clearance = Some(clear);
            if clear < p.d_min_m - p.clearance_tolerance_m && collision_retries < COLLISION_RETRIES
            {
                // Trade fidelity to the reference for clearance: the reference may run through
                // the obstacle, and its pull is what holds the control points in the clearance.
                w_obstacle *= 4.0;
                w_reference *= 0.25;
                collision_retries += 1;
                optimize = true;
                continue;
            }
            break;
        }

        // Final figures and outcome.
        let (v_seen, (up, down), a_bound) = last_dynamics.unwrap_or_else(|| {
            (
                validate::max_speed(&self.q[..n], dt_s),
                validate::max_vertical_speeds(&self.q[..n], dt_s),
                validate::dynamic_bounds(&self.q[..n], dt_s).1,
            )
        });
        let clear = match last_clearance {
            Some(c) => c,
            None => {
                validate::min_clearance(
                    &self.q[..n],
                    dt_s,
                    field,
                    p.validation_step_s,
                    p.d_min_m + EXACT_CLEARANCE_BAND_M,
                )
                .0
            }
        };
        stats.min_clearance_m = clear;
        stats.max_speed_mps = v_seen;
        stats.max_climb_mps = up;
        stats.max_descent_mps = down;
        stats.max_accel_mps2 = a_bound;
        stats.control_points = n as u32;
        let within = |seen: f64, limit: f64| seen <= limit * (1.0 + 1e-9);
        stats.feasible = within(v_seen, p.v_max_mps)
            && within(up, p.v_max_up_mps)
            && within(down, p.v_max_down_mps)
            && within(a_bound, p.a_max_mps2);
        stats.collision_free = clear >= p.d_min_m - p.clearance_tolerance_m;
        if let Some(t) = Trajectory::from_control_points(&self.q[..n], dt_s) {
            self.trajectory = t;
        } else {
            // Non-finite result (the field returned NaN?): fall back to a brake and say so.
            self.trajectory = Trajectory::brake(start, p.a_max_mps2);
            stats.feasible = false;
            stats.collision_free = false;
        }
        if expired {
            PlanOutcome::BudgetExhausted(stats)
        } else if !stats.collision_free {
            PlanOutcome::Collision(stats)
        } else if !stats.feasible {
            PlanOutcome::Infeasible(stats)
        } else {
            PlanOutcome::Ok(stats)
        }
    }

    /// Fixes the first three control points to the start state for knot span `dt_s`.
    fn set_start(&mut self, start: &StartState, dt_s: f64, n: usize) {
        let s = bspline::start_control_points(
            &start.p_enu_m,
            &start.v_enu_mps,
            &start.a_enu_mps2,
            dt_s,
        );
        self.q[..3].copy_from_slice(&s);
        debug_assert!(n >= 7);
    }

    /// Copies the optimiser's variables back into the control points.
    fn load_free(&mut self, n: usize) {
        for (k, i) in (3..n - 3).enumerate() {
            self.q[i] = Vec3::new(self.x[3 * k], self.x[3 * k + 1], self.x[3 * k + 2]);
        }
    }
}
