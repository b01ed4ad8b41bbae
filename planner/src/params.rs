//! Planner parameters: data with units, validated once at construction.
//!
//! ## Why
//! Every value the optimiser depends on lives here with its unit in its name, and
//! [`PlannerParams::validate`] names the offending field, its unit and its allowed range, so a
//! deployment file with a bad value fails at start-up, not in flight.

use thiserror::Error;

/// Hard upper bound on control points per trajectory: the capacity of every fixed buffer
/// ([`crate::trajectory::Trajectory`] included). `PlannerParams::max_control_points` may be lower.
pub const MAX_CONTROL_POINTS: usize = 128;

/// Which finite difference of the control points the smoothness term penalises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Smoothness {
    /// Third difference (jerk), as Fast-Planner and EGO-Planner do by default.
    #[default]
    Jerk,
    /// Second difference (acceleration), the form written in the ImagineUAV paper.
    Acceleration,
}

/// Parameters of one [`crate::Planner`]. `Default` is the standard forest problem
/// (`data/bench/forest.json`): v_max 2 m/s, a_max 3 m/s^2, spacing 0.4 m, horizon 7 m, d_min 0.5 m,
/// with PX4's default vertical limits (climb 3 m/s, descent 1.5 m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerParams {
    /// Speed limit (norm of the velocity), m/s.
    pub v_max_mps: f64,
    /// Climb speed limit (ENU +z), m/s: PX4's `MPC_Z_VEL_MAX_UP` (3 m/s by default). The norm
    /// limit `v_max_mps` holds as well, so a value above it only matters if `v_max_mps` is raised.
    pub v_max_up_mps: f64,
    /// Descent speed limit (ENU -z), m/s: PX4's `MPC_Z_VEL_MAX_DN` (1.5 m/s by default).
    pub v_max_down_mps: f64,
    /// Acceleration limit (norm), m/s^2.
    pub a_max_mps2: f64,
    /// Arc length between consecutive control points of the initial fit, m.
    pub control_point_spacing_m: f64,
    /// Look-ahead along the reference from the vehicle's projection to the local goal, m.
    pub horizon_m: f64,
    /// Required clearance to the nearest obstacle, m.
    pub d_min_m: f64,
    /// Extra clearance the obstacle term aims for beyond `d_min_m`, m (absorbs the curve's sag
    /// between control points, where the term is not evaluated).
    pub obstacle_margin_m: f64,
    /// Tolerance of the final collision check: a trajectory passes with clearance
    /// `>= d_min_m - clearance_tolerance_m` at every fine sample, m.
    pub clearance_tolerance_m: f64,
    /// L-BFGS iteration cap per optimisation round.
    pub max_iterations: u32,
    /// L-BFGS memory (number of correction pairs kept).
    pub lbfgs_memory: usize,
    /// Weight of the smoothness term.
    pub w_smooth: f64,
    /// Weight of the obstacle hinge.
    pub w_obstacle: f64,
    /// Weight of the feasibility hinge (velocity and acceleration).
    pub w_feasibility: f64,
    /// Weight of the reference (squared distance to the polyline) term.
    pub w_reference: f64,
    /// Which smoothness form to use.
    pub smoothness: Smoothness,
    /// Control-point capacity used by this planner (`<= MAX_CONTROL_POINTS`).
    pub max_control_points: usize,
    /// Speed used to allocate time to the initial fit (knot span = spacing / nominal speed), m/s.
    pub nominal_speed_mps: f64,
    /// Time re-allocations (knot span scaling) tried when the result is infeasible.
    pub max_reallocations: u32,
    /// Relative cost decrease below which L-BFGS stops (converged).
    pub cost_tolerance: f64,
    /// Gradient norm below which L-BFGS stops (converged).
    pub gradient_tolerance: f64,
    /// Step of the fine sampling used by validation, s.
    pub validation_step_s: f64,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            v_max_mps: 2.0,
            v_max_up_mps: 3.0,
            v_max_down_mps: 1.5,
            a_max_mps2: 3.0,
            control_point_spacing_m: 0.4,
            horizon_m: 7.0,
            d_min_m: 0.5,
            obstacle_margin_m: 0.1,
            clearance_tolerance_m: 0.02,
            max_iterations: 100,
            lbfgs_memory: 6,
            w_smooth: 1.0,
            w_obstacle: 100.0,
            w_feasibility: 1.0,
            w_reference: 0.5,
            smoothness: Smoothness::Jerk,
            max_control_points: 96,
            nominal_speed_mps: 1.6,
            max_reallocations: 3,
            cost_tolerance: 1e-3,
            gradient_tolerance: 1e-4,
            validation_step_s: 0.02,
        }
    }
}

/// A parameter outside its allowed range.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("planner parameter `{field}` = {value} {unit} is outside its allowed range {allowed}")]
pub struct ParamError {
    /// Field name, as in [`PlannerParams`].
    pub field: &'static str,
    /// The value given (integers converted to f64).
    pub value: f64,
    /// Its unit.
    pub unit: &'static str,
    /// The allowed range, in words.
    pub allowed: &'static str,
}

fn check(
    field: &'static str,
    value: f64,
    unit: &'static str,
    lo: f64,
    hi: f64,
    allowed: &'static str,
) -> Result<(), ParamError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(ParamError {
            field,
            value,
            unit,
            allowed,
        })
    }
}

impl PlannerParams {
    /// Checks every field.
    ///
    /// # Errors
    /// The first field outside its range, by name, unit and range.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, value) in [
            ("v_max_mps", self.v_max_mps),
            ("v_max_up_mps", self.v_max_up_mps),
            ("v_max_down_mps", self.v_max_down_mps),
        ] {
            check(field, value, "m/s", 0.05, 50.0, "[0.05, 50]")?;
        }
        check(
            "a_max_mps2",
            self.a_max_mps2,
            "m/s^2",
            0.05,
            100.0,
            "[0.05, 100]",
        )?;
        check(
            "control_point_spacing_m",
            self.control_point_spacing_m,
            "m",
            0.01,
            10.0,
            "[0.01, 10]",
        )?;
        check("horizon_m", self.horizon_m, "m", 0.1, 1000.0, "[0.1, 1000]")?;
        check("d_min_m", self.d_min_m, "m", 0.0, 10.0, "[0, 10]")?;
        check(
            "obstacle_margin_m",
            self.obstacle_margin_m,
            "m",
            0.0,
            5.0,
            "[0, 5]",
        )?;
        check(
            "clearance_tolerance_m",
            self.clearance_tolerance_m,
            "m",
            0.0,
            1.0,
            "[0, 1]",
        )?;
        check(
            "max_iterations",
            f64::from(self.max_iterations),
            "",
            1.0,
            100_000.0,
            "[1, 100000]",
        )?;
        check(
            "lbfgs_memory",
            self.lbfgs_memory as f64,
            "",
            1.0,
            64.0,
            "[1, 64]",
        )?;
        check("w_smooth", self.w_smooth, "", 0.0, 1e9, "[0, 1e9]")?;
        check("w_obstacle", self.w_obstacle, "", 0.0, 1e9, "[0, 1e9]")?;
        check(
            "w_feasibility",
            self.w_feasibility,
            "",
            0.0,
            1e9,
            "[0, 1e9]",
        )?;
        check("w_reference", self.w_reference, "", 0.0, 1e9, "[0, 1e9]")?;
        check(
            "max_control_points",
            self.max_control_points as f64,
            "",
            12.0,
            MAX_CONTROL_POINTS as f64,
            "[12, MAX_CONTROL_POINTS = 128]",
        )?;
        check(
            "nominal_speed_mps",
            self.nominal_speed_mps,
            "m/s",
            0.01,
            self.v_max_mps,
            "[0.01, v_max_mps]",
        )?;
        check(
            "max_reallocations",
            f64::from(self.max_reallocations),
            "",
            0.0,
            20.0,
            "[0, 20]",
        )?;
        check(
            "cost_tolerance",
            self.cost_tolerance,
            "",
            0.0,
            1.0,
            "[0, 1]",
        )?;
        check(
            "gradient_tolerance",
            self.gradient_tolerance,
            "",
            0.0,
            1e6,
            "[0, 1e6]",
        )?;
        check(
            "validation_step_s",
            self.validation_step_s,
            "s",
            1e-4,
            1.0,
            "[1e-4, 1]",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_matches_forest_problem() {
        let p = PlannerParams::default();
        assert!(p.validate().is_ok());
        assert_eq!(p.v_max_mps, 2.0);
        assert_eq!((p.v_max_up_mps, p.v_max_down_mps), (3.0, 1.5));
        assert_eq!(p.a_max_mps2, 3.0);
        assert_eq!(p.control_point_spacing_m, 0.4);
        assert_eq!(p.horizon_m, 7.0);
        assert_eq!(p.d_min_m, 0.5);
    }

    #[test]
    fn bad_field_is_named() {
        let p = PlannerParams {
            a_max_mps2: f64::NAN,
            ..PlannerParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "a_max_mps2");
        let p = PlannerParams {
            v_max_down_mps: 0.0,
            ..PlannerParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "v_max_down_mps");
        let p = PlannerParams {
            v_max_up_mps: f64::INFINITY,
            ..PlannerParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "v_max_up_mps");
        let p = PlannerParams {
            max_control_points: 1000,
            ..PlannerParams::default()
        };
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "max_control_points");
        assert!(e.to_string().contains("max_control_points"));
        let p = PlannerParams {
            nominal_speed_mps: 3.0,
            ..PlannerParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field, "nominal_speed_mps");
    }
}
