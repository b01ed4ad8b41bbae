//! What a simulated flight records and how it came out.

use nalgebra::Vector3;
use serde::Serialize;

/// Everything recorded during one flight (ground truth, world ENU).
#[derive(Debug, Clone, Default)]
pub struct FlightTrace {
    /// Sample times since the stack started, s.
    pub t_s: Vec<f64>,
    /// True position, m.
    pub p_enu_m: Vec<Vector3<f64>>,
    /// True velocity, m/s.
    pub v_enu_mps: Vec<Vector3<f64>>,
    /// True acceleration, m/s^2.
    pub a_enu_mps2: Vec<Vector3<f64>>,
    /// True yaw, rad (ENU).
    pub yaw_enu_rad: Vec<f64>,
    /// The setpoint the stack sent (planned trajectory sample), m; `None` before the first.
    pub setpoint_enu_m: Vec<Option<Vector3<f64>>>,
    /// Clearance of the true position to the nearest obstacle, m.
    pub clearance_m: Vec<f64>,
    /// The vehicle rests on (or hit) the simulated ground.
    pub on_ground: Vec<bool>,
    /// The mission phase the stack reported.
    pub phase: Vec<realtime::mission::Phase>,
    /// The reference polyline fed to the stack (world ENU), m.
    pub reference_enu_m: Vec<Vector3<f64>>,
    /// Time the vehicle entered the Follow phase, s.
    pub follow_start_s: Option<f64>,
}

/// The outcome of one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioResult {
    /// Scenario name.
    pub name: String,
    /// Category.
    pub category: String,
    /// Planner used (false: `--no-planner`).
    pub planner: bool,
    /// Success: reached the goal within its radius, in time, without a collision.
    pub success: bool,
    /// Why it failed ("" on success).
    pub failure: String,
    /// Collisions: entries into obstacles inflated by the vehicle radius, plus ground contacts.
    pub collisions: usize,
    /// Of `collisions`, the ground contacts: the vehicle touched the ground while the stack flew
    /// the mission (`Follow`, `HoverAtEnd`; not the take-off or the landing, see
    /// [`crate::metrics::ground_is_collision`]).
    pub ground_contacts: usize,
    /// Minimum clearance of the true path, m (infinite when no obstacle exists).
    pub min_clearance_m: f64,
    /// Closest approach to the goal, m.
    pub goal_error_m: f64,
    /// nDTW of the flown path to the reference (d_th = 1 m).
    pub ndtw: f64,
    /// RMS distance of the flown path to the reference polyline, m.
    pub reference_rmse_m: f64,
    /// Max true speed, m/s.
    pub max_speed_mps: f64,
    /// Max true horizontal acceleration, m/s^2 (gravity compensation excluded).
    pub max_acc_mps2: f64,
    /// Flight time from the start of Follow to the end of the reference, s.
    pub follow_time_s: f64,
    /// Simulated time of the whole run, s.
    pub sim_time_s: f64,
    /// Replans and deadline misses.
    pub replans: u64,
    /// Replans that missed their budget.
    pub deadline_misses: u64,
    /// Final mission phase.
    pub final_phase: String,
}

/// Shortest distance of `p` to the polyline, m.
pub fn distance_to_polyline(p: &Vector3<f64>, poly: &[Vector3<f64>]) -> f64 {
    let mut best = f64::INFINITY;
    for w in poly.windows(2) {
        let (a, b) = (w[0], w[1]);
        let ab = b - a;
        let t = if ab.norm_squared() > 1e-12 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((a + ab * t - p).norm());
    }
    if poly.len() == 1 {
        best = (poly[0] - p).norm();
    }
    best
}
