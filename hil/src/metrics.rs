//! # metrics — how well a flight did
//!
//! ## Overview
//! Path similarity (DTW, nDTW), time-aligned tracking RMSE, clearance and collisions against a
//! distance function, ground contacts outside take-off and landing, success per category, and the SLAM-style pose-sequence errors ATE (after an
//! optional Umeyama/Horn alignment) and RPE (translation and rotation over a fixed delta).
//!
//! ## Definitions
//! - **DTW** (dynamic time warping) with the Euclidean point distance: the least sum of point
//!   distances over a monotone alignment of the two sequences that starts at both first points
//!   and ends at both last points.
//! - **nDTW** (Ilharco et al. 2019, the VLN/UAV-Flow path metric):
//!   `nDTW = exp(-DTW(R, Q) / (|R| * d_th))` with `|R|` the number of reference points. UAV-Flow's
//!   `metric.py` uses positions in metres with `d_th = 1` ([`UAVFLOW_NDTW_D_TH_M`]); VLN-CE uses
//!   its 3 m success distance. 1 means identical, it decays towards 0 with distance.
//! - **Tracking RMSE**: each flown sample is compared with the reference linearly interpolated at
//!   the same time; samples outside the reference's time span are not counted.
//! - **ATE**: RMSE of the position differences after the chosen [`Alignment`] of the estimate
//!   onto the ground truth (least squares over positions, Umeyama 1991).
//! - **RPE** (Sturm et al. 2012): for each `i`, `E_i = (G_i^-1 G_{i+d})^-1 (P_i^-1 P_{i+d})`;
//!   RPE-t is the RMSE of `|trans(E_i)|`, RPE-r the RMSE of `angle(E_i)`.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The nDTW distance threshold UAV-Flow's evaluation uses (positions in metres, η = 1).
pub const UAVFLOW_NDTW_D_TH_M: f64 = 1.0;

/// DTW between two point sequences (m). `None` when either is empty.
pub fn dtw_m(reference: &[Vector3<f64>], query: &[Vector3<f64>]) -> Option<f64> {
    if reference.is_empty() || query.is_empty() {
        return None;
    }
    // Two rows over the query: prev[j] = D(i-1, j), cur[j] = D(i, j).
    let m = query.len();
    let mut prev = vec![f64::INFINITY; m];
    let mut cur = vec![f64::INFINITY; m];
    for (i, r) in reference.iter().enumerate() {
        for (j, q) in query.iter().enumerate() {
            let d = (r - q).norm();
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let up = prev[j];
                let left = if j > 0 { cur[j - 1] } else { f64::INFINITY };
                let diag = if j > 0 { prev[j - 1] } else { f64::INFINITY };
                up.min(left).min(diag)
            };
            cur[j] = d + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev.last().copied()
}

/// Normalised DTW, `exp(-DTW / (|R| * d_th_m))`. `None` when a sequence is empty or
/// `d_th_m` is not positive.
pub fn ndtw(reference: &[Vector3<f64>], query: &[Vector3<f64>], d_th_m: f64) -> Option<f64> {
    if d_th_m <= 0.0 || !d_th_m.is_finite() {
        return None;
    }
    let d = dtw_m(reference, query)?;
    Some((-d / (reference.len() as f64 * d_th_m)).exp())
}

/// Time-aligned tracking RMSE (m): `reference` and `flown` are `(t_s, p)` samples sorted by
/// time. `None` when no flown sample falls inside the reference's time span.
pub fn tracking_rmse_m(
    reference: &[(f64, Vector3<f64>)],
    flown: &[(f64, Vector3<f64>)],
) -> Option<f64> {
    let (first, last) = (reference.first()?, reference.last()?);
    let mut k = 0usize;
    let (mut sum, mut n) = (0.0, 0usize);
    for &(t, p) in flown {
        if t < first.0 || t > last.0 {
            continue;
        }
        while k + 1 < reference.len() && reference[k + 1].0 < t {
            k += 1;
        }
        let (t0, p0) = reference[k];
        let (t1, p1) = reference.get(k + 1).copied().unwrap_or((t0, p0));
        let r = if t1 > t0 {
            p0 + (p1 - p0) * ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            p0
        };
        sum += (p - r).norm_squared();
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// The smallest value of `distance_m` along `path` (m; negative inside an obstacle). `None` for
/// an empty path.
pub fn min_clearance_m(
    path: &[Vector3<f64>],
    distance_m: impl Fn(&Vector3<f64>) -> f64,
) -> Option<f64> {
    path.iter().map(distance_m).reduce(f64::min)
}

/// Number of collisions: entries of the path into the region where `distance_m < radius_m`
/// (the vehicle radius), each contiguous run of colliding samples counting once.
pub fn collision_count(
    path: &[Vector3<f64>],
    distance_m: impl Fn(&Vector3<f64>) -> f64,
    radius_m: f64,
) -> usize {
    let mut count = 0;
    let mut inside = false;
    for p in path {
        let now = distance_m(p) < radius_m;
        if now && !inside {
            count += 1;
        }
        inside = now;
    }
    count
}

/// Whether the ground is a collision in `phase`: only while the stack flies the mission above
/// it (`Follow`, `HoverAtEnd`). Standing on the ground before and during the take-off, the
/// landing (PX4's LAND), after it, and whatever PX4 or the pilot does once OFFBOARD is lost
/// (`Stopped`) are not counted.
pub fn ground_is_collision(phase: realtime::mission::Phase) -> bool {
    use realtime::mission::Phase;
    matches!(phase, Phase::Follow | Phase::HoverAtEnd)
}

/// Number of ground contacts: contiguous runs of samples where the vehicle touches the ground
/// (`on_ground`) in a phase where that is a collision (`counted`, see
/// [`ground_is_collision`]), each run counting once.
pub fn ground_contact_count(samples: impl IntoIterator<Item = (bool, bool)>) -> usize {
    let mut count = 0;
    let mut inside = false;
    for (on_ground, counted) in samples {
        let now = on_ground && counted;
        if now && !inside {
            count += 1;
        }
        inside = now;
    }
    count
}

/// Success statistics of one category.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CategoryStats {
    /// Category name (e.g. "Approach").
    pub category: String,
    /// Runs in this category.
    pub runs: usize,
    /// Successful runs.
    pub successes: usize,
    /// `successes / runs` (0 when there are no runs).
    pub success_rate: f64,
}

/// Groups `(category, success)` results into per-category statistics, sorted by category name.
pub fn success_by_category<'a>(
    results: impl IntoIterator<Item = (&'a str, bool)>,
) -> Vec<CategoryStats> {
    let mut map: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for (cat, ok) in results {
        let e = map.entry(cat).or_insert((0, 0));
        e.0 += 1;
        e.1 += usize::from(ok);
    }
    map.into_iter()
        .map(|(c, (runs, successes))| CategoryStats {
            category: c.to_string(),
            runs,
            successes,
            success_rate: if runs > 0 {
                successes as f64 / runs as f64
            } else {
                0.0
            },
        })
        .collect()
}

/// How an estimate is aligned onto the ground truth before ATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// Compare as given.
    None,
    /// Best translation only.
    Translation,
    /// Best rotation and translation (Horn/Umeyama without scale).
    Se3,
    /// Best rotation, translation and scale (Umeyama with scale).
    Sim3,
}

/// A similarity transform `p -> scale * rotation * p + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Rotation.
    pub rotation: Rotation3<f64>,
    /// Translation (m).
    pub translation: Vector3<f64>,
    /// Scale (1 without scale estimation).
    pub scale: f64,
}

impl Similarity {
    /// Applies the transform to a point.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }
}

/// The least-squares similarity mapping `src` onto `dst` (Umeyama 1991). `None` when the
/// sequences are empty, differ in length, or `src` has no spread (with scale).
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Option<Similarity> {
    if src.is_empty() || src.len() != dst.len() {
        return None;
    }
    let n = src.len() as f64;
    let mu_s = src.iter().sum::<Vector3<f64>>() / n;
    let mu_d = dst.iter().sum::<Vector3<f64>>() / n;
    let mut sigma = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (ds, dd) = (s - mu_s, d - mu_d);
        sigma += dd * ds.transpose();
        var_s += ds.norm_squared();
    }
    sigma /= n;
    var_s /= n;
    let svd = sigma.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = Rotation3::from_matrix_unchecked(u * s * v_t);
    let scale = if with_scale {
        if var_s <= f64::EPSILON {
            return None;
        }
        (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / var_s
    } else {
        1.0
    };
    let translation = mu_d - rotation * mu_s * scale;
    Some(Similarity {
        rotation,
        translation,
        scale,
    })
}

/// Absolute trajectory error (position RMSE, m) of `estimate` against `ground_truth` (paired
/// index by index) after `alignment`. `None` when empty, of different lengths, or the alignment
/// is degenerate.
pub fn ate_rmse_m(
    ground_truth: &[Isometry3<f64>],
    estimate: &[Isometry3<f64>],
    alignment: Alignment,
) -> Option<f64> {
    if ground_truth.is_empty() || ground_truth.len() != estimate.len() {
        return None;
    }
    let g: Vec<Vector3<f64>> = ground_truth.iter().map(|p| p.translation.vector).collect();
    let e: Vec<Vector3<f64>> = estimate.iter().map(|p| p.translation.vector).collect();
    let t = match alignment {
        Alignment::None => Similarity {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        },
        Alignment::Translation => {
            let n = g.len() as f64;
            Similarity {
                rotation: Rotation3::identity(),
                translation: (g.iter().sum::<Vector3<f64>>() - e.iter().sum::<Vector3<f64>>()) / n,
                scale: 1.0,
            }
        }
        Alignment::Se3 => umeyama(&e, &g, false)?,
        Alignment::Sim3 => umeyama(&e, &g, true)?,
    };
    let sum: f64 = g
        .iter()
        .zip(&e)
        .map(|(g, e)| (g - t.apply(e)).norm_squared())
        .sum();
    Some((sum / g.len() as f64).sqrt())
}

/// Relative pose error statistics over pairs `delta` apart.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RpeStats {
    /// Pairs compared.
    pub pairs: usize,
    /// RMSE of the relative translation error (m per `delta`).
    pub trans_rmse_m: f64,
    /// RMSE of the relative rotation error angle (rad per `delta`).
    pub rot_rmse_rad: f64,
}

/// Relative pose error of `estimate` against `ground_truth` (paired by index) over `delta` steps.
/// `None` when the sequences differ in length, `delta` is 0, or there are no pairs.
pub fn rpe(
    ground_truth: &[Isometry3<f64>],
    estimate: &[Isometry3<f64>],
    delta: usize,
) -> Option<RpeStats> {
    if delta == 0 || ground_truth.len() != estimate.len() || ground_truth.len() <= delta {
        return None;
    }
    let pairs = ground_truth.len() - delta;
    let (mut st, mut sr) = (0.0, 0.0);
    for i in 0..pairs {
        let dg = ground_truth[i].inverse() * ground_truth[i + delta];
        let de = estimate[i].inverse() * estimate[i + delta];
        let err = dg.inverse() * de;
        st += err.translation.vector.norm_squared();
        sr += err.rotation.angle().powi(2);
    }
    Some(RpeStats {
        pairs,
        trans_rmse_m: (st / pairs as f64).sqrt(),
        rot_rmse_rad: (sr / pairs as f64).sqrt(),
    })
}

/// A pose from a position and a yaw about +z (rad): a convenience for planar sequences.
pub fn pose_xyz_yaw(p: Vector3<f64>, yaw_rad: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
    )
}
