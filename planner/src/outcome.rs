//! What one replan returns: the outcome enum, its statistics and the bad-input reasons.

use crate::lbfgs::LbfgsStatus;
use core::fmt;

/// Why an input was rejected. `Copy`, no heap: formatting it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum BadInputReason {
    /// The reference polyline has no points.
    EmptyReference,
    /// The reference polyline has one point.
    SinglePointReference,
    /// After dropping consecutive duplicates fewer than two distinct points are left.
    DuplicateReferencePoints,
    /// Reference point `index` has a NaN or infinite coordinate.
    NonFiniteReference {
        /// Index into the polyline given.
        index: usize,
    },
    /// More reference points than the fixed capacity.
    TooManyReferencePoints {
        /// Points given.
        len: usize,
        /// Capacity ([`crate::reference::MAX_REFERENCE_POINTS`]).
        capacity: usize,
    },
    /// The start state has a NaN or infinite component.
    NonFiniteStart,
    /// The start position is outside the distance field's map.
    StartOutsideMap,
    /// The deadline had already expired before the first iteration.
    ZeroBudget,
}

impl fmt::Display for BadInputReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyReference => write!(f, "reference polyline is empty"),
            Self::SinglePointReference => write!(f, "reference polyline has a single point"),
            Self::DuplicateReferencePoints => write!(
                f,
                "reference polyline has fewer than two distinct points after dropping duplicates"
            ),
            Self::NonFiniteReference { index } => {
                write!(f, "reference point {index} is not finite")
            }
            Self::TooManyReferencePoints { len, capacity } => {
                write!(f, "reference has {len} points, capacity is {capacity}")
            }
            Self::NonFiniteStart => write!(f, "start state is not finite"),
            Self::StartOutsideMap => write!(f, "start position is outside the map"),
            Self::ZeroBudget => write!(f, "deadline expired before the first iteration"),
        }
    }
}

/// Figures of one replan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanStats {
    /// L-BFGS iterations, all rounds.
    pub iterations: u32,
    /// Cost/gradient evaluations, all rounds.
    pub evaluations: u32,
    /// Final cost.
    pub final_cost: f64,
    /// Smallest clearance along the trajectory at fine sampling, m.
    pub min_clearance_m: f64,
    /// Largest |v| along the trajectory (16 samples per knot span), m/s.
    pub max_speed_mps: f64,
    /// Largest climb speed (ENU +z, >= 0) along the trajectory (exact), m/s.
    pub max_climb_mps: f64,
    /// Largest descent speed (ENU -z, >= 0) along the trajectory (exact), m/s.
    pub max_descent_mps: f64,
    /// Largest |a| along the trajectory (exact: at the knots), m/s^2.
    pub max_accel_mps2: f64,
    /// Time re-allocations applied (knot span scalings).
    pub reallocations: u32,
    /// Control points of the result.
    pub control_points: u32,
    /// Whether the result is within v_max (norm), the climb and descent limits and a_max.
    pub feasible: bool,
    /// Whether the result keeps d_min (minus the tolerance) everywhere.
    pub collision_free: bool,
    /// How the last L-BFGS round stopped (`None` if no round ran).
    pub lbfgs_status: Option<LbfgsStatus>,
}

/// Result of [`crate::Planner::replan`]. The trajectory itself is
/// [`crate::Planner::trajectory`]: on every outcome but `BadInput` it is this replan's result
/// (on `BudgetExhausted` the best iterate so far, validated; see the stats' `feasible` and
/// `collision_free`). On `BadInput` the previous trajectory is kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlanOutcome {
    /// Converged, feasible and collision-free.
    Ok(PlanStats),
    /// Collision-free but not within v_max/a_max (or the climb/descent limits) after the allowed re-allocations.
    Infeasible(PlanStats),
    /// The result violates the clearance d_min somewhere.
    Collision(PlanStats),
    /// The deadline expired mid-optimisation: the best iterate so far.
    BudgetExhausted(PlanStats),
    /// The input was rejected before any optimisation.
    BadInput(BadInputReason),
}

impl PlanOutcome {
    /// The stats, where the replan got as far as producing a trajectory.
    pub fn stats(&self) -> Option<&PlanStats> {
        match self {
            Self::Ok(s) | Self::Infeasible(s) | Self::Collision(s) | Self::BudgetExhausted(s) => {
                Some(s)
            }
            Self::BadInput(_) => None,
        }
    }

    /// `true` for [`PlanOutcome::Ok`].
    pub fn is_ok(&self) -> bool {
        matches!(self, Self::Ok(_))
    }
}
