//! Action extraction arithmetic: sliding windows, merging of overlapping estimates, smoothing of
//! low-confidence steps, and composition of relative SE(3) motions anchored at the capture pose.
//!
//! ## Conventions
//! Motion i takes frame i to frame i + 1, expressed in the body/camera FLU frame of frame i:
//! `dp` (m) is the position of frame i + 1 in frame i, `dr` the rotation vector (rad) of frame
//! i + 1 relative to frame i. So T_{i+1} = T_i * exp(dp, dr) and T_0 is the vehicle pose at
//! capture (world ENU <- body FLU).
//!
//! Overlapping windows estimate the same motion more than once; the estimates are merged by a
//! confidence-weighted mean of (dp, dr) (exact for equal estimates; for small rotations, which is
//! the case at 15 FPS, the mean of rotation vectors is a good rotation mean), with the plain mean
//! as confidence.

use nalgebra::{Isometry3, Vector3};

use crate::polyline::{Polyline, PolylineError, Pose};

/// One relative motion: [dp_x, dp_y, dp_z (m), dr_x, dr_y, dr_z (rad)], FLU of the earlier frame.
pub type Motion = [f64; 6];

/// Extraction settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtractConfig {
    /// Window start advances by this many frames (1..=window-1 gives overlap).
    pub stride: usize,
    /// Steps with merged confidence below this are replaced by interpolation of their neighbours.
    pub min_confidence: f32,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        ExtractConfig {
            stride: 2,
            min_confidence: 0.3,
        }
    }
}

/// Start frames of the windows of `window` frames over a clip of `frames` frames, advancing by
/// `stride`; the last window ends on the last frame. Empty when the clip is shorter than a
/// window or `stride`/`window` is unusable.
pub fn window_starts(frames: usize, window: usize, stride: usize) -> impl Iterator<Item = usize> {
    let ok = window >= 2 && stride >= 1 && frames >= window;
    let last = if ok { frames - window } else { 0 };
    let n = if ok { last / stride + 1 } else { 0 };
    let extra = ok && last % stride != 0;
    (0..n).map(move |k| k * stride).chain(extra.then_some(last))
}

/// Accumulates window estimates per motion; allocated once for a clip length.
#[derive(Debug, Clone)]
pub struct MotionMerger {
    sum: Vec<Motion>,
    weight: Vec<f64>,
    conf_sum: Vec<f64>,
    count: Vec<u32>,
    /// Merged motions (after [`MotionMerger::finish`]).
    pub motions: Vec<Motion>,
    /// Merged confidences.
    pub confidence: Vec<f32>,
}

impl MotionMerger {
    /// For clips of up to `max_motions` motions.
    pub fn new(max_motions: usize) -> MotionMerger {
        MotionMerger {
            sum: vec![[0.0; 6]; max_motions],
            weight: vec![0.0; max_motions],
            conf_sum: vec![0.0; max_motions],
            count: vec![0; max_motions],
            motions: Vec::with_capacity(max_motions),
            confidence: Vec::with_capacity(max_motions),
        }
    }

    /// Clears for a clip of `n` motions (n <= capacity).
    pub fn reset(&mut self, n: usize) {
        let n = n.min(self.sum.len());
        self.sum[..n].fill([0.0; 6]);
        self.weight[..n].fill(0.0);
        self.conf_sum[..n].fill(0.0);
        self.count[..n].fill(0);
        self.motions.clear();
        self.confidence.clear();
        self.motions.resize(n, [0.0; 6]);
        self.confidence.resize(n, 0.0);
    }

    /// Adds one window's estimates: `rel` holds (window - 1) * 6 values, `conf` window - 1,
    /// for motions `start ..`. Confidences are clamped to [0, 1].
    pub fn add(&mut self, start: usize, rel: &[f32], conf: &[f32]) {
        for (j, (r, &c)) in rel.chunks_exact(6).zip(conf).enumerate() {
            let i = start + j;
            if i >= self.motions.len() {
                break;
            }
            let c = f64::from(c.clamp(0.0, 1.0));
            for (s, &v) in self.sum[i].iter_mut().zip(r) {
                *s += c * f64::from(v);
            }
            // unweighted sum kept in motions until finish, for all-zero-confidence steps
            for (s, &v) in self.motions[i].iter_mut().zip(r) {
                *s += f64::from(v);
            }
            self.weight[i] += c;
            self.conf_sum[i] += c;
            self.count[i] += 1;
        }
    }

    /// Merges; returns the index of the first motion no window covered, if any.
    pub fn finish(&mut self) -> Result<(), usize> {
        for i in 0..self.motions.len() {
            let n = self.count[i];
            if n == 0 {
                return Err(i);
            }
            if self.weight[i] > 0.0 {
                for (m, s) in self.motions[i].iter_mut().zip(&self.sum[i]) {
                    *m = s / self.weight[i];
                }
            } else {
                for m in self.motions[i].iter_mut() {
                    *m /= f64::from(n);
                }
            }
            self.confidence[i] = (self.conf_sum[i] / f64::from(n)) as f32;
        }
        Ok(())
    }
}

/// Replaces every motion whose confidence is below `min_confidence` by linear interpolation of
/// the nearest confident motions before and after it (or a copy of the one side that exists).
/// Returns how many motions were replaced, or `None` when no motion is confident.
pub fn smooth_low_confidence(
    motions: &mut [Motion],
    conf: &[f32],
    min_confidence: f32,
) -> Option<usize> {
    let good = |i: usize| conf[i] >= min_confidence;
    let n = motions.len().min(conf.len());
    if !(0..n).any(good) {
        return None;
    }
    let mut replaced = 0;
    let mut i = 0;
    while i < n {
        if good(i) {
            i += 1;
            continue;
        }
        let end = (i..n).find(|&j| good(j)).unwrap_or(n);
        let before = i.checked_sub(1);
        let after = (end < n).then_some(end);
        for k in i..end {
            motions[k] = match (before, after) {
                (Some(a), Some(b)) => {
                    let w = (k - a) as f64 / (b - a) as f64;
                    let mut m = [0.0; 6];
                    for (j, v) in m.iter_mut().enumerate() {
                        *v = (1.0 - w) * motions[a][j] + w * motions[b][j];
                    }
                    m
                }
                (Some(a), None) => motions[a],
                (None, Some(b)) => motions[b],
                (None, None) => unreachable!("a confident motion exists"),
            };
            replaced += 1;
        }
        i = end;
    }
    Some(replaced)
}

/// One motion as an isometry (rotation vector through the exponential map).
pub fn motion_isometry(m: &Motion) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(m[0], m[1], m[2]),
        Vector3::new(m[3], m[4], m[5]),
    )
}

/// Composes `motions` from `anchor` into `out` (cleared first): point 0 is the anchor's
/// position with confidence 1, point i + 1 the position after motion i with `conf[i]`.
/// `poses` (cleared first) receives the full world pose of every point; give it capacity
/// `motions.len() + 1` to keep this allocation-free.
///
/// # Errors
/// [`PolylineError::TooManyPoints`] when the clip is longer than the polyline's capacity.
pub fn compose(
    anchor: &Pose,
    motions: &[Motion],
    conf: &[f32],
    out: &mut Polyline,
    poses: &mut Vec<Pose>,
) -> Result<(), PolylineError> {
    out.capture_pose = *anchor;
    out.points_enu_m.clear();
    out.confidence.clear();
    poses.clear();
    let mut t = anchor.to_isometry();
    out.push(anchor.p_enu_m, 1.0)?;
    poses.push(*anchor);
    for (m, &c) in motions.iter().zip(conf) {
        t *= motion_isometry(m);
        let p = t.translation.vector;
        out.push([p.x, p.y, p.z], c.clamp(0.0, 1.0))?;
        poses.push(Pose::from_isometry(&t));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_the_clip() {
        assert_eq!(window_starts(9, 5, 2).collect::<Vec<_>>(), vec![0, 2, 4]);
        assert_eq!(
            window_starts(10, 5, 2).collect::<Vec<_>>(),
            vec![0, 2, 4, 5]
        );
        assert_eq!(window_starts(5, 5, 3).collect::<Vec<_>>(), vec![0]);
        assert_eq!(window_starts(4, 5, 1).count(), 0);
        assert_eq!(window_starts(81, 16, 8).last(), Some(65));
    }

    #[test]
    fn merge_weights_by_confidence() {
        let mut m = MotionMerger::new(4);
        m.reset(3);
        m.add(
            0,
            &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            &[1.0, 0.25],
        );
        m.add(
            1,
            &[4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            &[0.75, 1.0],
        );
        m.finish().unwrap();
        assert_eq!(m.motions[0][0], 1.0);
        // (0.25 * 2 + 0.75 * 4) / 1.0
        assert!((m.motions[1][0] - 3.5).abs() < 1e-12);
        assert!((m.confidence[1] - 0.5).abs() < 1e-7);
        m.reset(4);
        m.add(0, &[0.0; 6], &[1.0]);
        assert_eq!(m.finish(), Err(1));
    }

    #[test]
    fn low_confidence_is_interpolated() {
        let mut ms = [[0.0; 6], [9.0; 6], [9.0; 6], [3.0; 6], [9.0; 6]];
        let conf = [1.0, 0.1, 0.0, 1.0, 0.2];
        assert_eq!(smooth_low_confidence(&mut ms, &conf, 0.5), Some(3));
        assert!((ms[1][0] - 1.0).abs() < 1e-12 && (ms[2][0] - 2.0).abs() < 1e-12);
        assert_eq!(ms[4], [3.0; 6]);
        assert_eq!(smooth_low_confidence(&mut ms, &[0.0; 5], 0.5), None);
    }

    #[test]
    fn composition_of_quarter_turns_closes_a_square() {
        let q = std::f64::consts::FRAC_PI_2;
        let ms = [[1.0, 0.0, 0.0, 0.0, 0.0, q]; 4];
        let mut out = Polyline::new(0, Pose::IDENTITY);
        let mut poses = Vec::new();
        compose(&Pose::IDENTITY, &ms, &[1.0; 4], &mut out, &mut poses).unwrap();
        assert_eq!(poses.len(), 5);
        // four quarter turns: back to the start attitude
        assert!((poses[4].q_enu_flu_wxyz[0].abs() - 1.0).abs() < 1e-12);
        let want = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]];
        for (p, w) in out.points_enu_m.iter().zip(want) {
            assert!(
                (p[0] - w[0]).abs() < 1e-12 && (p[1] - w[1]).abs() < 1e-12,
                "{p:?} vs {w:?}"
            );
        }
    }
}
