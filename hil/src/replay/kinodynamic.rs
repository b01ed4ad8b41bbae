//! The kinodynamic B-spline planner (`planner::Planner`) behind [`ReplayPlanner`], in free space,
//! with a deterministic deadline (a fixed number of checks per replan).

use nalgebra::Vector3;
use planner::{
    BadInputReason, CountdownDeadline, DistanceField, PlanOutcome, Planner, PlannerParams,
    StartState,
};

use super::{ReplanResult, ReplayPlanner, ReplaySetpoint, ReplayStart};

/// Free space: every point is this far from the nearest obstacle (m), with no gradient. The logs
/// carry no map, so the replay exercises the smoothness, feasibility and reference terms.
#[derive(Debug, Clone, Copy, Default)]
pub struct FreeSpace;

/// Clearance [`FreeSpace`] reports everywhere, m.
const FREE_SPACE_DISTANCE_M: f64 = 100.0;

impl DistanceField for FreeSpace {
    fn distance(&self, _p_enu_m: &Vector3<f64>) -> f64 {
        FREE_SPACE_DISTANCE_M
    }
    fn distance_and_gradient(&self, _p_enu_m: &Vector3<f64>) -> (f64, Vector3<f64>) {
        (FREE_SPACE_DISTANCE_M, Vector3::zeros())
    }
}

/// `planner::Planner` for replay.
#[derive(Debug, Clone)]
pub struct KinodynamicPlanner {
    planner: Planner,
    budget_checks: u32,
    has_trajectory: bool,
}

impl KinodynamicPlanner {
    /// A planner with `params`, asking a deadline of `budget_checks` checks per replan.
    ///
    /// # Errors
    /// The planner's parameter error.
    pub fn new(params: PlannerParams, budget_checks: u32) -> Result<Self, planner::PlannerError> {
        Ok(Self {
            planner: Planner::new(params)?,
            budget_checks,
            has_trajectory: false,
        })
    }
}

fn bad_input_name(r: BadInputReason) -> &'static str {
    match r {
        BadInputReason::EmptyReference => "bad_input:empty_reference",
        BadInputReason::SinglePointReference => "bad_input:single_point_reference",
        BadInputReason::DuplicateReferencePoints => "bad_input:duplicate_reference_points",
        BadInputReason::NonFiniteReference { .. } => "bad_input:non_finite_reference",
        BadInputReason::TooManyReferencePoints { .. } => "bad_input:too_many_reference_points",
        BadInputReason::NonFiniteStart => "bad_input:non_finite_start",
        BadInputReason::StartOutsideMap => "bad_input:start_outside_map",
        BadInputReason::ZeroBudget => "bad_input:zero_budget",
        _ => "bad_input:other",
    }
}

impl ReplayPlanner for KinodynamicPlanner {
    fn name(&self) -> &'static str {
        "kinodynamic"
    }

    fn replan(&mut self, start: &ReplayStart, reference: &[Vector3<f64>]) -> ReplanResult {
        let s = StartState {
            p_enu_m: start.p_enu_m,
            v_enu_mps: start.v_enu_mps,
            a_enu_mps2: start.a_enu_mps2,
        };
        let mut deadline = CountdownDeadline {
            remaining_checks: self.budget_checks,
        };
        let outcome = self
            .planner
            .replan(&s, reference, &FreeSpace, &mut deadline);
        let kind = match outcome {
            PlanOutcome::Ok(_) => "ok",
            PlanOutcome::Infeasible(_) => "infeasible",
            PlanOutcome::Collision(_) => "collision",
            PlanOutcome::BudgetExhausted(_) => "budget_exhausted",
            PlanOutcome::BadInput(r) => bad_input_name(r),
        };
        let stats = outcome.stats().copied();
        if stats.is_some() {
            self.has_trajectory = true;
        }
        ReplanResult {
            kind: kind.to_string(),
            optimised: stats.is_some(),
            iterations: stats.map_or(0, |s| s.iterations),
            max_speed_mps: stats.map_or(0.0, |s| s.max_speed_mps),
        }
    }

    fn setpoint(&self, t_s: f64, fallback_yaw_rad: f64) -> Option<ReplaySetpoint> {
        if !self.has_trajectory {
            return None;
        }
        let traj = self.planner.trajectory();
        let s = traj.sample(t_s);
        Some(ReplaySetpoint {
            p_enu_m: s.p_enu_m,
            v_enu_mps: s.v_enu_mps,
            a_enu_mps2: s.a_enu_mps2,
            yaw_rad: traj.yaw_along(t_s, fallback_yaw_rad),
        })
    }
}
