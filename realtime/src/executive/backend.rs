//! What the executive needs from a planner, as a trait, and the planner-free backend of the
//! paper's ablation (`--no-planner`: fly straight along the reference waypoints).
//!
//! ## Why a trait
//! The executive's loop (budget, swap-on-success, counting, sampling) is the same whether the
//! trajectory comes from the B-spline optimiser or from the waypoint follower; the ablation must
//! differ from the real stack in the planner only.
//!
//! ## Contract
//! [`PlanBackend::plan`] writes into a caller-owned trajectory (preallocated with
//! [`PlanBackend::new_trajectory`]) and must not allocate. The executive plans into a scratch
//! trajectory and swaps it in only on [`PlanResult::Accepted`], so a failure or a missed budget
//! leaves the previous trajectory in force.

use super::motion::MotionSample;
use crate::reference::MAX_REFERENCE_POINTS;
use planner::profile::Trapezoid;
use planner::{Deadline, DistanceField, Vec3};

/// Where a replan starts (world ENU): the planner's own type, so that the B-spline backend
/// hands it over as it is (issue 14: one `StartState`).
pub use planner::StartState;

/// How a replan ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanResult {
    /// A new valid trajectory is in `out`.
    Accepted,
    /// The deadline expired before a valid trajectory was found.
    OverBudget,
    /// No valid trajectory (infeasible, in collision, bad input).
    Failed,
}

/// A planner as the executive drives it.
pub trait PlanBackend {
    /// The trajectory type, preallocated once and overwritten by each plan.
    type Trajectory;
    /// A trajectory buffer (start-up only: may allocate).
    fn new_trajectory(&self) -> Self::Trajectory;
    /// Plans from `start` along `reference_enu_m` in `field` within `deadline`, into `out`.
    /// Must not allocate.
    fn plan<F: DistanceField, D: Deadline>(
        &mut self,
        start: &StartState,
        reference_enu_m: &[Vec3],
        field: &F,
        deadline: &mut D,
        out: &mut Self::Trajectory,
    ) -> PlanResult;
    /// Samples `traj` at `t_s` after its start (clamped to its duration). Yaw may be left 0:
    /// the executive derives yaw from the velocity.
    fn sample(&self, traj: &Self::Trajectory, t_s: f64) -> MotionSample;
    /// Duration of `traj`, s.
    fn duration_s(&self, traj: &Self::Trajectory) -> f64;
    /// The B-spline behind `traj` for the flight log: (control points ENU m, knot span s).
    /// `None` for a backend whose trajectories are not B-splines (nothing is logged then).
    fn spline<'t>(&self, _traj: &'t Self::Trajectory) -> Option<(&'t [Vec3], f64)> {
        None
    }
}

/// The `--no-planner` ablation: straight segments through the reference waypoints (from the
/// vehicle's position via the waypoint after its nearest projection), at most `v_max_mps` with
/// `a_max_mps2` ramps, stopping at the last waypoint. No obstacle avoidance.
#[derive(Debug, Clone, Copy)]
pub struct WaypointFollower {
    /// Speed limit, m/s.
    pub v_max_mps: f64,
    /// Acceleration limit, m/s^2.
    pub a_max_mps2: f64,
}

/// A waypoint-follower trajectory: a path and a 1-D trapezoidal speed profile along it.
#[derive(Debug, Clone, Copy)]
pub struct WaypointTrajectory {
    path: [Vec3; MAX_REFERENCE_POINTS],
    len: usize,
    profile: Trapezoid,
}

impl WaypointTrajectory {
    fn empty() -> WaypointTrajectory {
        WaypointTrajectory {
            path: [Vec3::zeros(); MAX_REFERENCE_POINTS],
            len: 1,
            profile: Trapezoid::new(0.0, 0.0, 0.0, 1.0),
        }
    }

    fn duration_s(&self) -> f64 {
        self.profile.duration_s()
    }

    fn point_at(&self, s: f64) -> (Vec3, Vec3) {
        let mut left = s.max(0.0);
        for w in self.path[..self.len].windows(2) {
            let d = w[1] - w[0];
            let l = d.norm();
            if l < 1e-12 {
                continue;
            }
            if left <= l {
                return (w[0] + d * (left / l), d / l);
            }
            left -= l;
        }
        let last = self.path[self.len - 1];
        let dir = if self.len >= 2 {
            (last - self.path[self.len - 2])
                .try_normalize(1e-12)
                .unwrap_or_else(Vec3::zeros)
        } else {
            Vec3::zeros()
        };
        (last, dir)
    }
}

/// Index of the segment whose closest point is nearest to `p` and that closest point's
/// parameter, over `points` (>= 2).
fn nearest_segment(points: &[Vec3], p: &Vec3) -> usize {
    let mut best = (f64::INFINITY, 0usize);
    for (i, w) in points.windows(2).enumerate() {
        let d = w[1] - w[0];
        let l2 = d.norm_squared();
        let u = if l2 > 1e-18 {
            ((p - w[0]).dot(&d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let dist = (w[0] + d * u - p).norm();
        if dist < best.0 {
            best = (dist, i);
        }
    }
    best.1
}

impl PlanBackend for WaypointFollower {
    type Trajectory = WaypointTrajectory;

    fn new_trajectory(&self) -> WaypointTrajectory {
        WaypointTrajectory::empty()
    }

    fn plan<F: DistanceField, D: Deadline>(
        &mut self,
        start: &StartState,
        reference_enu_m: &[Vec3],
        _field: &F,
        _deadline: &mut D,
        out: &mut WaypointTrajectory,
    ) -> PlanResult {
        if reference_enu_m.is_empty() || reference_enu_m.len() > MAX_REFERENCE_POINTS - 1 {
            return PlanResult::Failed;
        }
        let first = if reference_enu_m.len() >= 2 {
            nearest_segment(reference_enu_m, &start.p_enu_m) + 1
        } else {
            0
        };
        out.path[0] = start.p_enu_m;
        let rest = &reference_enu_m[first..];
        out.path[1..1 + rest.len()].copy_from_slice(rest);
        out.len = 1 + rest.len();
        let length_m: f64 = out.path[..out.len]
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        let a = if self.a_max_mps2 > 0.0 {
            self.a_max_mps2
        } else {
            1.0
        };
        let v_max = if self.v_max_mps > 0.0 {
            self.v_max_mps
        } else {
            0.5
        };
        // the speed already along the first segment, kept so that replans do not stutter
        let dir0 = (out.path.get(1).copied().unwrap_or(start.p_enu_m) - start.p_enu_m)
            .try_normalize(1e-9)
            .unwrap_or_else(Vec3::zeros);
        let v0 = start.v_enu_mps.dot(&dir0).clamp(0.0, v_max);
        // the speed already along the path kept (replans do not stutter); braking harder than
        // a_max straight away when it cannot stop in time otherwise
        out.profile = Trapezoid::new(length_m, v0, v_max, a);
        PlanResult::Accepted
    }

    fn sample(&self, traj: &WaypointTrajectory, t_s: f64) -> MotionSample {
        let (s, v, a) = traj.profile.sample(t_s);
        let (p, dir) = traj.point_at(s);
        MotionSample {
            p_enu_m: p,
            v_enu_mps: dir * v,
            a_enu_mps2: dir * a,
            yaw_enu_rad: 0.0,
        }
    }

    fn duration_s(&self, traj: &WaypointTrajectory) -> f64 {
        traj.duration_s()
    }
}

/// The B-spline optimiser of the `planner` crate as a backend. A replan is accepted only on
/// [`planner::PlanOutcome::Ok`] (converged, feasible, collision-free); `BudgetExhausted` is a
/// missed budget, every other outcome a failure.
pub struct PlannerBackend {
    planner: planner::Planner,
    /// The outcome of the last replan (for logs and status).
    pub last_outcome: Option<planner::PlanOutcome>,
}

impl PlannerBackend {
    /// Wraps a constructed planner.
    pub fn new(planner: planner::Planner) -> PlannerBackend {
        PlannerBackend {
            planner,
            last_outcome: None,
        }
    }

    /// The planner.
    pub fn planner(&self) -> &planner::Planner {
        &self.planner
    }
}

impl PlanBackend for PlannerBackend {
    type Trajectory = planner::Trajectory;

    fn new_trajectory(&self) -> planner::Trajectory {
        planner::Trajectory::hold(Vec3::zeros())
    }

    fn plan<F: DistanceField, D: Deadline>(
        &mut self,
        start: &StartState,
        reference_enu_m: &[Vec3],
        field: &F,
        deadline: &mut D,
        out: &mut planner::Trajectory,
    ) -> PlanResult {
        let outcome = self.planner.replan(start, reference_enu_m, field, deadline);
        self.last_outcome = Some(outcome);
        match outcome {
            planner::PlanOutcome::Ok(_) => {
                // a fixed-capacity copy: no heap
                out.clone_from(self.planner.trajectory());
                PlanResult::Accepted
            }
            planner::PlanOutcome::BudgetExhausted(_) => PlanResult::OverBudget,
            _ => PlanResult::Failed,
        }
    }

    fn sample(&self, traj: &planner::Trajectory, t_s: f64) -> MotionSample {
        let s = traj.sample(t_s);
        MotionSample {
            p_enu_m: s.p_enu_m,
            v_enu_mps: s.v_enu_mps,
            a_enu_mps2: s.a_enu_mps2,
            yaw_enu_rad: 0.0,
        }
    }

    fn duration_s(&self, traj: &planner::Trajectory) -> f64 {
        traj.duration_s()
    }

    fn spline<'t>(&self, traj: &'t planner::Trajectory) -> Option<(&'t [Vec3], f64)> {
        Some((traj.control_points(), traj.dt_s()))
    }
}

/// A distance field with no obstacles (`--no-planner`, tests, or before the first map).
#[derive(Debug, Clone, Copy, Default)]
pub struct FreeSpace;

impl DistanceField for FreeSpace {
    fn distance(&self, _p_enu_m: &Vec3) -> f64 {
        f64::INFINITY
    }
    fn distance_and_gradient(&self, _p_enu_m: &Vec3) -> (f64, Vec3) {
        (f64::INFINITY, Vec3::zeros())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::NoDeadline;

    #[test]
    fn waypoint_follower_goes_through_the_waypoints_and_stops_at_the_end() {
        let mut wf = WaypointFollower {
            v_max_mps: 2.0,
            a_max_mps2: 2.0,
        };
        let mut traj = wf.new_trajectory();
        let reference = [
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(4.0, 0.0, 2.0),
            Vec3::new(4.0, 4.0, 2.0),
        ];
        let start = StartState {
            p_enu_m: Vec3::new(0.0, 0.0, 2.0),
            v_enu_mps: Vec3::zeros(),
            a_enu_mps2: Vec3::zeros(),
        };
        let r = wf.plan(&start, &reference, &FreeSpace, &mut NoDeadline, &mut traj);
        assert_eq!(r, PlanResult::Accepted);
        let d = wf.duration_s(&traj);
        assert!(d > 4.0 && d < 8.0, "{d}");
        let end = wf.sample(&traj, d + 1.0);
        assert!((end.p_enu_m - reference[2]).norm() < 1e-9);
        let mut t = 0.0;
        let mut passed_corner = false;
        while t < d {
            let s = wf.sample(&traj, t);
            assert!(s.v_enu_mps.norm() <= 2.0 + 1e-9);
            passed_corner |= (s.p_enu_m - reference[1]).norm() < 0.05;
            t += 0.01;
        }
        assert!(passed_corner);
    }
}
