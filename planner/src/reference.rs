//! The reference polyline of one replan: fixed capacity, arc-length table, the vehicle's nearest
//! projection `s*`, the local goal at `s* + L_ahead` and the window of the polyline between them.
//!
//! ## Why a windowed projection
//! Imagined paths can loop back on themselves (a "surround" instruction ends where it began), so
//! the global nearest point may jump to the far end. When the same polyline is replanned again the
//! projection searches only from slightly behind the previous `s*` forward.

use crate::outcome::BadInputReason;
use crate::Vec3;

/// Capacity of a reference polyline, points.
pub const MAX_REFERENCE_POINTS: usize = 256;

/// Consecutive points closer than this (m) are one point.
const DUPLICATE_EPS_M: f64 = 1e-6;

/// A validated polyline with its cumulative arc length.
#[derive(Debug, Clone)]
pub struct Reference {
    pts: [Vec3; MAX_REFERENCE_POINTS],
    s_m: [f64; MAX_REFERENCE_POINTS],
    len: usize,
    raw_len: usize,
    raw_first: Vec3,
    raw_last: Vec3,
}

impl Default for Reference {
    fn default() -> Self {
        Self::new()
    }
}

impl Reference {
    /// An empty reference (not usable until [`Reference::load`] succeeds).
    pub fn new() -> Self {
        Self {
            pts: [Vec3::zeros(); MAX_REFERENCE_POINTS],
            s_m: [0.0; MAX_REFERENCE_POINTS],
            len: 0,
            raw_len: 0,
            raw_first: Vec3::zeros(),
            raw_last: Vec3::zeros(),
        }
    }

    /// Validates and copies `raw`, dropping consecutive duplicates.
    ///
    /// # Errors
    /// Empty, single-point, non-finite, over capacity or all-duplicate polylines; the reference is
    /// left empty.
    pub fn load(&mut self, raw: &[Vec3]) -> Result<(), BadInputReason> {
        self.len = 0;
        self.raw_len = 0;
        match raw.len() {
            0 => return Err(BadInputReason::EmptyReference),
            1 => return Err(BadInputReason::SinglePointReference),
            n if n > MAX_REFERENCE_POINTS => {
                return Err(BadInputReason::TooManyReferencePoints {
                    len: n,
                    capacity: MAX_REFERENCE_POINTS,
                })
            }
            _ => {}
        }
        if let Some(index) = raw.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(BadInputReason::NonFiniteReference { index });
        }
        let mut len = 0;
        for p in raw {
            if len > 0 && (p - self.pts[len - 1]).norm() <= DUPLICATE_EPS_M {
                continue;
            }
            self.pts[len] = *p;
            self.s_m[len] = if len == 0 {
                0.0
            } else {
                self.s_m[len - 1] + (p - self.pts[len - 1]).norm()
            };
            len += 1;
        }
        if len < 2 {
            return Err(BadInputReason::DuplicateReferencePoints);
        }
        self.len = len;
        self.raw_len = raw.len();
        self.raw_first = raw[0];
        self.raw_last = raw[raw.len() - 1];
        Ok(())
    }

    /// `true` when `raw` is (cheaply checked to be) the polyline loaded last: same length and
    /// same end points. Used to keep the projection's progress between replans.
    pub fn is_same(&self, raw: &[Vec3]) -> bool {
        self.len >= 2
            && raw.len() == self.raw_len
            && raw.first() == Some(&self.raw_first)
            && raw.last() == Some(&self.raw_last)
    }

    /// The distinct points.
    pub fn points(&self) -> &[Vec3] {
        &self.pts[..self.len]
    }

    /// Total arc length, m.
    pub fn length_m(&self) -> f64 {
        if self.len == 0 {
            0.0
        } else {
            self.s_m[self.len - 1]
        }
    }

    /// Index of the segment containing arc length `s_m` (clamped).
    fn segment_at(&self, s_m: f64) -> usize {
        let k = self.s_m[..self.len].partition_point(|&s| s <= s_m);
        k.saturating_sub(1).min(self.len.saturating_sub(2))
    }

    /// The point at arc length `s_m` (clamped to the polyline).
    pub fn point_at(&self, s_m: f64) -> Vec3 {
        if self.len == 0 {
            return Vec3::zeros();
        }
        if self.len == 1 {
            return self.pts[0];
        }
        let s = s_m.clamp(0.0, self.length_m());
        let k = self.segment_at(s);
        let l = self.s_m[k + 1] - self.s_m[k];
        let t = if l > 0.0 { (s - self.s_m[k]) / l } else { 0.0 };
        self.pts[k] + (self.pts[k + 1] - self.pts[k]) * t.clamp(0.0, 1.0)
    }

    /// Arc length of the point of the polyline nearest to `p`, searched within
    /// `[s_from_m, s_to_m]` only.
    pub fn project(&self, p: &Vec3, s_from_m: f64, s_to_m: f64) -> f64 {
        if self.len < 2 {
            return 0.0;
        }
        let a = s_from_m.clamp(0.0, self.length_m());
        let b = s_to_m.clamp(a, self.length_m());
        let (k0, k1) = (self.segment_at(a), self.segment_at(b));
        let mut best = (f64::INFINITY, a);
        for k in k0..=k1 {
            let (sa, sb) = (self.s_m[k], self.s_m[k + 1]);
            let l = sb - sa;
            if l <= 0.0 {
                continue;
            }
            let dir = (self.pts[k + 1] - self.pts[k]) / l;
            let s = (sa + (p - self.pts[k]).dot(&dir)).clamp(sa.max(a), sb.min(b));
            let q = self.pts[k] + dir * (s - sa);
            let d2 = (p - q).norm_squared();
            if d2 < best.0 {
                best = (d2, s);
            }
        }
        best.1
    }

    /// Writes the part of the polyline between arc lengths `s0_m <= s1_m` into `out` (the two
    /// interpolated ends and the vertices between); returns the count (>= 2 if `out.len() >= 2`).
    pub fn window(&self, s0_m: f64, s1_m: f64, out: &mut [Vec3]) -> usize {
        if out.len() < 2 || self.len < 2 {
            return 0;
        }
        let (a, b) = (s0_m.min(s1_m), s1_m.max(s0_m));
        out[0] = self.point_at(a);
        let mut n = 1;
        for k in 0..self.len {
            if self.s_m[k] > a && self.s_m[k] < b && n + 1 < out.len() {
                out[n] = self.pts[k];
                n += 1;
            }
        }
        out[n] = self.point_at(b);
        n + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> Vec<Vec3> {
        (0..11).map(|i| Vec3::new(i as f64, 0.0, 1.0)).collect()
    }

    #[test]
    fn bad_polylines_are_rejected() {
        let mut r = Reference::new();
        assert_eq!(r.load(&[]), Err(BadInputReason::EmptyReference));
        assert_eq!(
            r.load(&[Vec3::zeros()]),
            Err(BadInputReason::SinglePointReference)
        );
        assert_eq!(
            r.load(&[Vec3::zeros(), Vec3::new(1.0, f64::NAN, 0.0)]),
            Err(BadInputReason::NonFiniteReference { index: 1 })
        );
        assert_eq!(
            r.load(&[Vec3::new(1.0, 2.0, 3.0); 5]),
            Err(BadInputReason::DuplicateReferencePoints)
        );
        assert!(matches!(
            r.load(&vec![Vec3::zeros(); 300]),
            Err(BadInputReason::TooManyReferencePoints { len: 300, .. })
        ));
        assert_eq!(r.points().len(), 0);
    }

    #[test]
    fn duplicates_dropped_and_arc_length() {
        let mut r = Reference::new();
        let mut p = line();
        p.insert(3, p[3]);
        p.insert(3, p[3]);
        r.load(&p).unwrap();
        assert_eq!(r.points().len(), 11);
        assert!((r.length_m() - 10.0).abs() < 1e-12);
        assert!((r.point_at(3.25) - Vec3::new(3.25, 0.0, 1.0)).norm() < 1e-12);
        assert!((r.point_at(99.0) - Vec3::new(10.0, 0.0, 1.0)).norm() < 1e-12);
        assert!(r.is_same(&p));
        assert!(!r.is_same(&line()));
    }

    #[test]
    fn projection_and_window() {
        let mut r = Reference::new();
        r.load(&line()).unwrap();
        let s = r.project(&Vec3::new(4.3, 2.0, 1.0), 0.0, 10.0);
        assert!((s - 4.3).abs() < 1e-12);
        let mut w = [Vec3::zeros(); 16];
        let n = r.window(2.5, 5.5, &mut w);
        assert_eq!(n, 5);
        assert!((w[0].x - 2.5).abs() < 1e-12 && (w[4].x - 5.5).abs() < 1e-12);
        assert!((w[1].x - 3.0).abs() < 1e-12);
    }

    #[test]
    fn projection_window_survives_a_loop() {
        // Out along x, back along x slightly offset: near the start the global nearest point is
        // on the way back once the vehicle has gone round, the windowed one follows progress.
        let mut p: Vec<Vec3> = (0..=10).map(|i| Vec3::new(i as f64, 0.0, 1.0)).collect();
        p.extend((0..=10).rev().map(|i| Vec3::new(i as f64, 0.3, 1.0)));
        let mut r = Reference::new();
        r.load(&p).unwrap();
        let v = Vec3::new(2.0, 0.25, 1.0);
        let global = r.project(&v, 0.0, r.length_m());
        assert!(
            global > 10.0,
            "global projection jumps to the return leg: {global}"
        );
        let local = r.project(&v, 1.0, 4.0);
        assert!((local - 2.0).abs() < 1e-9);
    }
}
