//! # planner — kinodynamic B-spline trajectory optimisation (Fast-Planner style)
//!
//! ## Overview
//! Turns a reference polyline (the imagined path) plus the vehicle state and a local map into a
//! smooth, collision-free, dynamically feasible uniform cubic B-spline trajectory.
//!
//! ## What this crate must never do
//! It is a pure library: **no I/O, no clock, no threads, and no heap allocation after
//! construction**. Its time budget is a deadline check handed in by the caller ([`Deadline`]), so
//! tests and replays can exhaust a budget deterministically.
//!
//! ## Frames and units
//! World frame ENU, metres, seconds, SI throughout.
#![warn(missing_docs)]

pub use nalgebra::Vector3;

/// A 3-D vector in the world ENU frame, metres (or m/s, m/s^2 as named).
pub type Vec3 = Vector3<f64>;

/// A distance field the optimiser and the validator query: signed distance to the nearest
/// obstacle (m, negative inside) and its gradient. Implemented by the ESDF of [`map`] and by
/// analytic worlds in tests.
pub trait DistanceField {
    /// Signed distance (m) at `p_enu_m`; points outside the known map report a distance
    /// that does not attract the optimiser (treated as free up to the map's edge policy).
    fn distance(&self, p_enu_m: &Vec3) -> f64;
    /// Signed distance (m) and its gradient (unit-less, points away from obstacles).
    fn distance_and_gradient(&self, p_enu_m: &Vec3) -> (f64, Vec3);
    /// `true` where `p_enu_m` lies inside the region the field knows about. The planner rejects a
    /// start outside it as bad input. Unbounded (analytic) fields keep the default: everywhere.
    fn contains(&self, p_enu_m: &Vec3) -> bool {
        let _ = p_enu_m;
        true
    }
}

/// The caller's deadline check: the planner asks it between iterations and stops with the best
/// iterate when it says the budget is spent. The planner never reads a clock itself.
pub trait Deadline {
    /// `true` once the time budget is exhausted.
    fn expired(&mut self) -> bool;
}

/// A deadline that never expires (offline use, tests).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDeadline;

impl Deadline for NoDeadline {
    fn expired(&mut self) -> bool {
        false
    }
}

/// A deadline that expires after a fixed number of checks: deterministic budgets in tests and
/// replays.
#[derive(Debug, Clone, Copy)]
pub struct CountdownDeadline {
    /// Checks left before it expires.
    pub remaining_checks: u32,
}

impl Deadline for CountdownDeadline {
    fn expired(&mut self) -> bool {
        if self.remaining_checks == 0 {
            true
        } else {
            self.remaining_checks -= 1;
            false
        }
    }
}

impl<F: FnMut() -> bool> Deadline for F {
    fn expired(&mut self) -> bool {
        self()
    }
}

pub mod map;

pub mod bspline;
pub mod cost;
#[cfg(feature = "bench")]
pub mod forest_bench;
pub mod guide;
pub mod lbfgs;
pub mod optimizer;
pub mod outcome;
pub mod params;
pub mod profile;
pub mod reference;
pub mod trajectory;
pub mod validate;

pub use optimizer::{Planner, PlannerError, StartState};
pub use outcome::{BadInputReason, PlanOutcome, PlanStats};
pub use params::{PlannerParams, Smoothness};
pub use trajectory::{Trajectory, TrajectorySample};
