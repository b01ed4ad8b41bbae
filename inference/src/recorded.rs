//! Recorded imagination: polylines read from a JSON file, for HIL runs and tests.
//!
//! ## Format (documented in `docs/models.md`)
//! A JSON array of objects, one per polyline:
//! ```json
//! [{"stamp_ns": 0,
//!   "capture_pose": {"p_enu_m": [0, 0, 2], "q_enu_flu_wxyz": [1, 0, 0, 0]},
//!   "points_enu_m": [[0, 0, 2], [0.5, 0, 2]],
//!   "confidence": [1.0, 0.9]}]
//! ```
//! Every polyline is validated on load (the error names the file and the polyline's index).
//! Served through [`Imaginer`], either as recorded or re-anchored at the request's capture pose
//! (the recorded path moved rigidly so that its capture pose lands on the request's).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{InferenceError, Result};
use crate::polyline::{validate, Polyline, PolylineLimits, Pose};
use crate::worker::{Imaginer, Request};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Record {
    stamp_ns: u64,
    capture_pose: Pose,
    points_enu_m: Vec<[f64; 3]>,
    confidence: Vec<f32>,
}

/// A recorded-imagination file failed to load.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct RecordedError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong (with the polyline index where it applies).
    pub message: String,
}

/// Polylines loaded from a file, served in order (cycling).
#[derive(Debug, Clone)]
pub struct RecordedImagination {
    polylines: Vec<Polyline>,
    next: usize,
    reanchor: bool,
}

impl RecordedImagination {
    /// Parses and validates JSON text; `origin` names it in errors.
    ///
    /// # Errors
    /// [`RecordedError`] naming the origin, and the line/column or polyline index.
    pub fn from_json(
        text: &str,
        origin: &Path,
        limits: &PolylineLimits,
    ) -> std::result::Result<Self, RecordedError> {
        let err = |message: String| RecordedError {
            path: origin.to_path_buf(),
            message,
        };
        let records: Vec<Record> = serde_json::from_str(text).map_err(|e| err(e.to_string()))?;
        if records.is_empty() {
            return Err(err("no polylines".into()));
        }
        let mut polylines = Vec::with_capacity(records.len());
        for (i, r) in records.into_iter().enumerate() {
            if r.points_enu_m.len() != r.confidence.len() {
                return Err(err(format!(
                    "polyline {i}: {} points but {} confidences",
                    r.points_enu_m.len(),
                    r.confidence.len()
                )));
            }
            let mut p = Polyline::new(r.stamp_ns, r.capture_pose);
            for (pt, c) in r.points_enu_m.into_iter().zip(r.confidence) {
                p.push(pt, c)
                    .map_err(|e| err(format!("polyline {i}: {e}")))?;
            }
            validate(&p, limits).map_err(|e| err(format!("polyline {i}: {e}")))?;
            polylines.push(p);
        }
        Ok(RecordedImagination {
            polylines,
            next: 0,
            reanchor: false,
        })
    }

    /// Reads and validates a file.
    ///
    /// # Errors
    /// As [`RecordedImagination::from_json`], or the read error naming the file.
    pub fn from_file(
        path: &Path,
        limits: &PolylineLimits,
    ) -> std::result::Result<Self, RecordedError> {
        let text = std::fs::read_to_string(path).map_err(|e| RecordedError {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_json(&text, path, limits)
    }

    /// Serve polylines re-anchored at each request's capture pose (default: as recorded).
    pub fn reanchored(mut self, on: bool) -> Self {
        self.reanchor = on;
        self
    }

    /// The loaded polylines.
    pub fn polylines(&self) -> &[Polyline] {
        &self.polylines
    }

    /// Polyline `i` moved rigidly so that its capture pose becomes `capture`, stamped `stamp_ns`.
    pub fn reanchor(p: &Polyline, capture: &Pose, stamp_ns: u64, out: &mut Polyline) {
        let m = capture.to_isometry() * p.capture_pose.to_isometry().inverse();
        out.stamp_ns = stamp_ns;
        out.capture_pose = *capture;
        out.points_enu_m.clear();
        out.confidence.clear();
        for (pt, &c) in p.points_enu_m.iter().zip(p.confidence.iter()) {
            let q = m * nalgebra::Point3::new(pt[0], pt[1], pt[2]);
            // same length as `p`, which fits
            let _ = out.push([q.x, q.y, q.z], c);
        }
    }
}

impl Imaginer for RecordedImagination {
    fn imagine(&mut self, req: &Request, out: &mut Polyline) -> Result<()> {
        let Some(p) = self.polylines.get(self.next) else {
            return Err(InferenceError::Extraction("no recorded polylines".into()));
        };
        if self.reanchor {
            Self::reanchor(p, &req.capture_pose, req.stamp_ns, out);
        } else {
            out.clone_from(p);
        }
        self.next = (self.next + 1) % self.polylines.len();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE: &str = r#"[{"stamp_ns": 5,
        "capture_pose": {"p_enu_m": [1, 0, 2], "q_enu_flu_wxyz": [1, 0, 0, 0]},
        "points_enu_m": [[1, 0, 2], [2, 0, 2], [3, 0, 2]],
        "confidence": [1.0, 0.9, 0.8]}]"#;

    #[test]
    fn loads_and_reanchors() {
        let lim = PolylineLimits::default();
        let mut r = RecordedImagination::from_json(ONE, Path::new("one.json"), &lim)
            .unwrap()
            .reanchored(true);
        assert_eq!(r.polylines()[0].points_enu_m.len(), 3);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let req = Request {
            frame: Box::default(),
            instruction: String::new(),
            capture_pose: Pose {
                p_enu_m: [10.0, 10.0, 5.0],
                q_enu_flu_wxyz: [h, 0.0, 0.0, h],
            },
            stamp_ns: 99,
            seed: 0,
        };
        let mut out = Polyline::new(0, Pose::IDENTITY);
        r.imagine(&req, &mut out).unwrap();
        // 2 m forward along body x, which now points north
        let p = out.points_enu_m[2];
        assert!(
            (p[0] - 10.0).abs() < 1e-12
                && (p[1] - 12.0).abs() < 1e-12
                && (p[2] - 5.0).abs() < 1e-12
        );
        assert_eq!((out.stamp_ns, out.confidence[2]), (99, 0.8));
    }

    #[test]
    fn errors_name_file_and_index() {
        let lim = PolylineLimits::default();
        let e = RecordedImagination::from_json("[{]", Path::new("bad.json"), &lim).unwrap_err();
        assert!(e.to_string().starts_with("bad.json: "), "{e}");
        let far = ONE.replace("[3, 0, 2]", "[9, 0, 2]");
        let e = RecordedImagination::from_json(&far, Path::new("far.json"), &lim).unwrap_err();
        assert!(
            e.message.contains("polyline 0") && e.message.contains("step 2"),
            "{e}"
        );
    }
}
