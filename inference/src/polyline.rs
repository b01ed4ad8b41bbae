//! The world-frame reference polyline handed to the planner, the vehicle pose it is anchored at,
//! and the validation every polyline passes before it is published.
//!
//! ## Frames
//! World ENU (x east, y north, z up, metres); body/camera FLU. The camera frame of the action
//! extractor is taken to be the body frame (identity extrinsic), see `docs/models.md`.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Most points a polyline can hold (81 imagined frames + margin). Fixed so that it never grows.
pub const MAX_POINTS: usize = 128;

/// A vehicle pose in the world: ENU position and the attitude rotating body FLU into ENU.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position in ENU, m.
    pub p_enu_m: [f64; 3],
    /// Attitude quaternion (w, x, y, z), body FLU -> world ENU; unit norm.
    pub q_enu_flu_wxyz: [f64; 4],
}

impl Pose {
    /// The identity pose at the origin.
    pub const IDENTITY: Pose = Pose {
        p_enu_m: [0.0; 3],
        q_enu_flu_wxyz: [1.0, 0.0, 0.0, 0.0],
    };

    /// As an isometry world <- body (the quaternion is normalised).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.q_enu_flu_wxyz;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let [px, py, pz] = self.p_enu_m;
        Isometry3::from_parts(Translation3::new(px, py, pz), q)
    }

    /// From an isometry world <- body.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Pose {
        let q = iso.rotation.quaternion();
        let t: Vector3<f64> = iso.translation.vector;
        Pose {
            p_enu_m: [t.x, t.y, t.z],
            q_enu_flu_wxyz: [q.w, q.i, q.j, q.k],
        }
    }
}

/// A reference polyline in the world ENU frame, anchored at the pose of the capture of o_t.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    /// Capture time of the camera frame o_t, ns (clock of the frame source).
    pub stamp_ns: u64,
    /// Vehicle pose when o_t was captured (the anchor; point 0 is its position).
    pub capture_pose: Pose,
    /// Points in ENU, m; point k is the imagined position k frames after capture.
    pub points_enu_m: heapless::Vec<[f64; 3], MAX_POINTS>,
    /// Confidence in [0, 1] per point (point 0, the anchor, has 1).
    pub confidence: heapless::Vec<f32, MAX_POINTS>,
}

impl Polyline {
    /// An empty polyline (no points) anchored at `capture_pose`.
    pub fn new(stamp_ns: u64, capture_pose: Pose) -> Polyline {
        Polyline {
            stamp_ns,
            capture_pose,
            points_enu_m: heapless::Vec::new(),
            confidence: heapless::Vec::new(),
        }
    }

    /// Appends a point.
    ///
    /// # Errors
    /// [`PolylineError::TooManyPoints`] when [`MAX_POINTS`] are already held.
    pub fn push(&mut self, p_enu_m: [f64; 3], confidence: f32) -> Result<(), PolylineError> {
        self.points_enu_m
            .push(p_enu_m)
            .map_err(|_| PolylineError::TooManyPoints { max: MAX_POINTS })?;
        self.confidence
            .push(confidence)
            .map_err(|_| PolylineError::TooManyPoints { max: MAX_POINTS })
    }

    /// Arc length, m.
    pub fn length_m(&self) -> f64 {
        self.points_enu_m
            .windows(2)
            .map(|w| dist(&w[0], &w[1]))
            .sum()
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Bounds a polyline must respect to be published.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolylineLimits {
    /// Fewest points (>= 2).
    pub min_points: usize,
    /// Longest distance between consecutive points, m.
    pub max_step_m: f64,
    /// Longest arc length, m.
    pub max_length_m: f64,
    /// Farthest a point may be from the anchor, m.
    pub max_radius_m: f64,
}

impl Default for PolylineLimits {
    /// 2 points; 1.5 m per frame step (22 m/s at 15 FPS); 60 m long; 60 m from the anchor.
    fn default() -> Self {
        PolylineLimits {
            min_points: 2,
            max_step_m: 1.5,
            max_length_m: 60.0,
            max_radius_m: 60.0,
        }
    }
}

/// Why a polyline was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PolylineError {
    /// More points than [`MAX_POINTS`].
    #[error("more than {max} points")]
    TooManyPoints {
        /// The cap.
        max: usize,
    },
    /// Fewer points than the limit.
    #[error("{found} points, need at least {min}")]
    TooFewPoints {
        /// Points held.
        found: usize,
        /// Required.
        min: usize,
    },
    /// Points and confidences differ in count.
    #[error("{points} points but {confidences} confidences")]
    LengthMismatch {
        /// Points.
        points: usize,
        /// Confidences.
        confidences: usize,
    },
    /// A value is NaN or infinite.
    #[error("non-finite {what} at index {index}")]
    NonFinite {
        /// `point`, `confidence` or `capture_pose`.
        what: &'static str,
        /// Index.
        index: usize,
    },
    /// A confidence outside [0, 1].
    #[error("confidence {value} at index {index} outside [0, 1]")]
    ConfidenceRange {
        /// Index.
        index: usize,
        /// Value.
        value: f32,
    },
    /// The capture attitude is not a unit quaternion.
    #[error("capture_pose quaternion norm {norm} is not 1")]
    NotUnitQuaternion {
        /// Its norm.
        norm: f64,
    },
    /// Two consecutive points too far apart.
    #[error("step {index} is {step_m:.3} m, limit {max_m} m")]
    StepTooLong {
        /// Index of the later point.
        index: usize,
        /// Step length, m.
        step_m: f64,
        /// Limit, m.
        max_m: f64,
    },
    /// Arc length too long.
    #[error("length {length_m:.3} m, limit {max_m} m")]
    TooLong {
        /// Length, m.
        length_m: f64,
        /// Limit, m.
        max_m: f64,
    },
    /// A point too far from the anchor.
    #[error("point {index} is {radius_m:.3} m from the anchor, limit {max_m} m")]
    TooFar {
        /// Index.
        index: usize,
        /// Distance, m.
        radius_m: f64,
        /// Limit, m.
        max_m: f64,
    },
}

/// Checks a polyline against `limits`: finite values, unit capture quaternion, counts, confidences
/// in [0, 1], bounded step, length and radius. Allocation-free.
///
/// # Errors
/// The first [`PolylineError`] found.
pub fn validate(p: &Polyline, limits: &PolylineLimits) -> Result<(), PolylineError> {
    let n = p.points_enu_m.len();
    if p.confidence.len() != n {
        return Err(PolylineError::LengthMismatch {
            points: n,
            confidences: p.confidence.len(),
        });
    }
    if n < limits.min_points.max(2) {
        return Err(PolylineError::TooFewPoints {
            found: n,
            min: limits.min_points.max(2),
        });
    }
    let cp = &p.capture_pose;
    for (i, v) in cp
        .p_enu_m
        .iter()
        .chain(cp.q_enu_flu_wxyz.iter())
        .enumerate()
    {
        if !v.is_finite() {
            return Err(PolylineError::NonFinite {
                what: "capture_pose",
                index: i,
            });
        }
    }
    let norm = cp.q_enu_flu_wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 1e-6 {
        return Err(PolylineError::NotUnitQuaternion { norm });
    }
    let mut length_m = 0.0;
    for (i, (pt, c)) in p.points_enu_m.iter().zip(p.confidence.iter()).enumerate() {
        if !pt.iter().all(|v| v.is_finite()) {
            return Err(PolylineError::NonFinite {
                what: "point",
                index: i,
            });
        }
        if !c.is_finite() {
            return Err(PolylineError::NonFinite {
                what: "confidence",
                index: i,
            });
        }
        if !(0.0..=1.0).contains(c) {
            return Err(PolylineError::ConfidenceRange {
                index: i,
                value: *c,
            });
        }
        let radius_m = dist(pt, &cp.p_enu_m);
        if radius_m > limits.max_radius_m {
            return Err(PolylineError::TooFar {
                index: i,
                radius_m,
                max_m: limits.max_radius_m,
            });
        }
        if i > 0 {
            let step_m = dist(&p.points_enu_m[i - 1], pt);
            if step_m > limits.max_step_m {
                return Err(PolylineError::StepTooLong {
                    index: i,
                    step_m,
                    max_m: limits.max_step_m,
                });
            }
            length_m += step_m;
        }
    }
    if length_m > limits.max_length_m {
        return Err(PolylineError::TooLong {
            length_m,
            max_m: limits.max_length_m,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, step: f64) -> Polyline {
        let mut p = Polyline::new(1, Pose::IDENTITY);
        for k in 0..n {
            p.push([k as f64 * step, 0.0, 0.0], 1.0).unwrap();
        }
        p
    }

    #[test]
    fn accepts_a_sane_line_and_rejects_each_fault() {
        let lim = PolylineLimits::default();
        assert_eq!(validate(&line(10, 0.5), &lim), Ok(()));
        assert!((line(10, 0.5).length_m() - 4.5).abs() < 1e-12);
        assert!(matches!(
            validate(&line(1, 0.5), &lim),
            Err(PolylineError::TooFewPoints { .. })
        ));
        assert!(matches!(
            validate(&line(5, 2.0), &lim),
            Err(PolylineError::StepTooLong { index: 1, .. })
        ));
        assert!(matches!(
            validate(&line(100, 1.0), &lim),
            Err(PolylineError::TooFar { .. })
        ));
        let mut nan = line(4, 0.5);
        nan.points_enu_m[2][1] = f64::NAN;
        assert_eq!(
            validate(&nan, &lim),
            Err(PolylineError::NonFinite {
                what: "point",
                index: 2
            })
        );
        let mut conf = line(4, 0.5);
        conf.confidence[3] = 1.5;
        assert!(matches!(
            validate(&conf, &lim),
            Err(PolylineError::ConfidenceRange { index: 3, .. })
        ));
        let mut q = line(4, 0.5);
        q.capture_pose.q_enu_flu_wxyz = [2.0, 0.0, 0.0, 0.0];
        assert!(matches!(
            validate(&q, &lim),
            Err(PolylineError::NotUnitQuaternion { .. })
        ));
        let mut full = line(MAX_POINTS, 0.01);
        assert_eq!(
            full.push([0.0; 3], 1.0),
            Err(PolylineError::TooManyPoints { max: MAX_POINTS })
        );
    }

    #[test]
    fn pose_isometry_round_trip() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let p = Pose {
            p_enu_m: [1.0, 2.0, 3.0],
            q_enu_flu_wxyz: [h, 0.0, 0.0, h],
        };
        let back = Pose::from_isometry(&p.to_isometry());
        for i in 0..3 {
            assert!((back.p_enu_m[i] - p.p_enu_m[i]).abs() < 1e-12);
        }
        for i in 0..4 {
            assert!((back.q_enu_flu_wxyz[i] - p.q_enu_flu_wxyz[i]).abs() < 1e-12);
        }
        // body x (forward) maps to world y (north) for yaw +90 deg
        let f = p.to_isometry().rotation * Vector3::x();
        assert!((f - Vector3::y()).norm() < 1e-12);
    }
}
