//! The no-planner ablation: follow the reference polyline directly at a constant speed.

use nalgebra::Vector3;

use super::{ReplanResult, ReplayPlanner, ReplaySetpoint, ReplayStart};

/// Walks the latest reference at `speed_mps` from its first point; stops at its end.
#[derive(Debug, Clone)]
pub struct ReferenceFollower {
    speed_mps: f64,
    points: Vec<Vector3<f64>>,
}

impl ReferenceFollower {
    /// A follower at `speed_mps` (m/s).
    pub fn new(speed_mps: f64) -> Self {
        Self {
            speed_mps,
            points: Vec::with_capacity(256),
        }
    }
}

impl ReplayPlanner for ReferenceFollower {
    fn name(&self) -> &'static str {
        "follower"
    }

    fn replan(&mut self, start: &ReplayStart, reference: &[Vector3<f64>]) -> ReplanResult {
        if reference.is_empty() || !reference.iter().all(|p| p.iter().all(|c| c.is_finite())) {
            return ReplanResult {
                kind: "bad_input:reference".to_string(),
                optimised: false,
                iterations: 0,
                max_speed_mps: 0.0,
            };
        }
        self.points.clear();
        self.points.push(start.p_enu_m);
        self.points.extend_from_slice(reference);
        ReplanResult {
            kind: "ok".to_string(),
            optimised: true,
            iterations: 0,
            max_speed_mps: self.speed_mps,
        }
    }

    fn setpoint(&self, t_s: f64, fallback_yaw_rad: f64) -> Option<ReplaySetpoint> {
        let first = *self.points.first()?;
        let mut left = (t_s.max(0.0) * self.speed_mps).max(0.0);
        let mut p = first;
        let mut dir = None;
        for w in self.points.windows(2) {
            let seg = w[1] - w[0];
            let len = seg.norm();
            if len <= 1e-9 {
                continue;
            }
            dir = Some(seg / len);
            if left <= len {
                p = w[0] + seg * (left / len);
                left = -1.0;
                break;
            }
            left -= len;
            p = w[1];
        }
        let moving = left < 0.0;
        let v = match (dir, moving) {
            (Some(d), true) => d * self.speed_mps,
            _ => Vector3::zeros(),
        };
        let yaw = dir
            .filter(|d| d.x.hypot(d.y) > 1e-6)
            .map_or(fallback_yaw_rad, |d| d.y.atan2(d.x));
        Some(ReplaySetpoint {
            p_enu_m: p,
            v_enu_mps: v,
            a_enu_mps2: Vector3::zeros(),
            yaw_rad: yaw,
        })
    }
}
