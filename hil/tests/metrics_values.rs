//! The metrics against hand-computed values.

use hil::metrics::*;
use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector3};

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

fn line(n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| v(i as f64 * 0.5, 0.2 * i as f64, 1.0))
        .collect()
}

#[test]
fn identical_paths_have_zero_dtw_and_ndtw_one() {
    let r = line(20);
    assert_eq!(dtw_m(&r, &r), Some(0.0));
    assert_eq!(ndtw(&r, &r, UAVFLOW_NDTW_D_TH_M), Some(1.0));
    assert_eq!(dtw_m(&r, &[]), None);
    assert_eq!(ndtw(&r, &r, 0.0), None);
}

#[test]
fn dtw_matches_the_hand_computed_alignment() {
    // R = (0,0),(1,0),(2,0); Q = (0,1),(2,1). Best alignment: R0-Q0 (1), R1-Q0 or R1-Q1 (sqrt 2),
    // R2-Q1 (1): DTW = 2 + sqrt 2.
    let r = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(2.0, 0.0, 0.0)];
    let q = [v(0.0, 1.0, 0.0), v(2.0, 1.0, 0.0)];
    let d = dtw_m(&r, &q).unwrap();
    assert!((d - (2.0 + 2f64.sqrt())).abs() < 1e-12, "{d}");
    let n = ndtw(&r, &q, 2.0).unwrap();
    assert!((n - (-(2.0 + 2f64.sqrt()) / 6.0).exp()).abs() < 1e-12);
    // A constant 0.3 m offset on equal-length sequences: DTW = 0.3 per point.
    let r = line(10);
    let q: Vec<_> = r.iter().map(|p| p + v(0.0, 0.0, 0.3)).collect();
    assert!((dtw_m(&r, &q).unwrap() - 3.0).abs() < 1e-9);
    assert!((ndtw(&r, &q, 1.0).unwrap() - (-0.3f64).exp()).abs() < 1e-9);
}

#[test]
fn tracking_rmse_is_time_aligned() {
    let reference: Vec<_> = (0..=10)
        .map(|i| (i as f64, v(i as f64, 0.0, 2.0)))
        .collect();
    // Flown at other times (interpolation), 0.5 m to the side, some samples outside the span.
    let flown: Vec<_> = (0..=40)
        .map(|i| {
            let t = -1.0 + i as f64 * 0.3;
            (t, v(t, 0.5, 2.0))
        })
        .collect();
    let e = tracking_rmse_m(&reference, &flown).unwrap();
    assert!((e - 0.5).abs() < 1e-12, "{e}");
    assert_eq!(tracking_rmse_m(&reference, &reference).unwrap(), 0.0);
    assert_eq!(
        tracking_rmse_m(&reference, &[(20.0, v(0.0, 0.0, 0.0))]),
        None
    );
}

#[test]
fn clearance_and_collisions_against_a_sphere() {
    let sphere = |p: &Vector3<f64>| p.norm() - 1.0;
    // Through the sphere once along x, then a second pass back.
    let mut path: Vec<_> = (0..=60)
        .map(|i| v(-3.0 + 0.1 * i as f64, 0.0, 0.0))
        .collect();
    let back: Vec<_> = path.iter().rev().map(|p| p + v(0.0, 0.5, 0.0)).collect();
    assert!((min_clearance_m(&path, sphere).unwrap() + 1.0).abs() < 1e-9);
    assert_eq!(collision_count(&path, sphere, 0.2), 1);
    path.extend(back);
    assert_eq!(collision_count(&path, sphere, 0.2), 2);
    let clear: Vec<_> = (0..10).map(|i| v(i as f64, 3.0, 0.0)).collect();
    assert_eq!(collision_count(&clear, sphere, 0.2), 0);
    assert!((min_clearance_m(&clear, sphere).unwrap() - 2.0).abs() < 1e-12);
    assert_eq!(min_clearance_m(&[], sphere), None);
}

#[test]
fn success_rate_per_category() {
    let s = success_by_category([
        ("Turn", true),
        ("Approach", false),
        ("Turn", false),
        ("Turn", true),
    ]);
    assert_eq!(s.len(), 2);
    assert_eq!(s[0].category, "Approach");
    assert_eq!((s[0].runs, s[0].successes, s[0].success_rate), (1, 0, 0.0));
    assert_eq!((s[1].runs, s[1].successes), (3, 2));
    assert!((s[1].success_rate - 2.0 / 3.0).abs() < 1e-12);
}

fn spiral(n: usize) -> Vec<Isometry3<f64>> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.1;
            pose_xyz_yaw(v(3.0 * t.cos(), 2.0 * t.sin(), 0.3 * t), 0.4 * t)
        })
        .collect()
}

#[test]
fn ate_of_a_constant_offset_and_after_alignment() {
    let gt = spiral(50);
    let off = v(0.3, -0.4, 1.2); // |off| = 1.3
    let est: Vec<_> = gt
        .iter()
        .map(|p| Isometry3::from_parts((p.translation.vector + off).into(), p.rotation))
        .collect();
    assert!((ate_rmse_m(&gt, &est, Alignment::None).unwrap() - 1.3).abs() < 1e-12);
    assert!(ate_rmse_m(&gt, &est, Alignment::Translation).unwrap() < 1e-12);
    assert!(ate_rmse_m(&gt, &est, Alignment::Se3).unwrap() < 1e-9);
    // A rigid rotation + translation of the whole estimate: SE(3) alignment removes it.
    let t = Isometry3::from_parts(
        v(5.0, -2.0, 0.5).into(),
        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
    );
    let moved: Vec<_> = gt.iter().map(|p| t * p).collect();
    assert!(ate_rmse_m(&gt, &moved, Alignment::None).unwrap() > 1.0);
    assert!(ate_rmse_m(&gt, &moved, Alignment::Se3).unwrap() < 1e-9);
    // Scaled by 2 about the origin: only Sim(3) recovers it.
    let scaled: Vec<_> = moved
        .iter()
        .map(|p| Isometry3::from_parts((p.translation.vector * 2.0).into(), p.rotation))
        .collect();
    assert!(ate_rmse_m(&gt, &scaled, Alignment::Se3).unwrap() > 0.1);
    assert!(ate_rmse_m(&gt, &scaled, Alignment::Sim3).unwrap() < 1e-9);
    let sim = umeyama(
        &scaled
            .iter()
            .map(|p| p.translation.vector)
            .collect::<Vec<_>>(),
        &gt.iter().map(|p| p.translation.vector).collect::<Vec<_>>(),
        true,
    )
    .unwrap();
    assert!((sim.scale - 0.5).abs() < 1e-9);
    assert_eq!(ate_rmse_m(&gt, &est[..3], Alignment::None), None);
}

#[test]
fn rpe_of_identical_sequences_is_zero_and_rotation_drift_is_measured() {
    let gt = spiral(40);
    let r = rpe(&gt, &gt, 1).unwrap();
    assert_eq!(r.pairs, 39);
    assert!(r.trans_rmse_m < 1e-12 && r.rot_rmse_rad < 1e-12);
    // A yaw drift of 0.02 rad per step on top of the ground truth, applied in the body frame:
    // each relative motion carries exactly 0.02 rad (and 0.02 * delta over delta steps).
    let drift = 0.02;
    let est: Vec<_> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| {
            p * Isometry3::from_parts(
                v(0.0, 0.0, 0.0).into(),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(
                    &Vector3::z_axis(),
                    drift * i as f64,
                )),
            )
        })
        .collect();
    let r1 = rpe(&gt, &est, 1).unwrap();
    assert!(
        (r1.rot_rmse_rad - drift).abs() < 1e-9,
        "{}",
        r1.rot_rmse_rad
    );
    let r5 = rpe(&gt, &est, 5).unwrap();
    assert!((r5.rot_rmse_rad - 5.0 * drift).abs() < 1e-9);
    // A constant translation offset in the world frame does not change relative motions.
    let shifted: Vec<_> = gt
        .iter()
        .map(|p| {
            Isometry3::from_parts((p.translation.vector + v(1.0, 2.0, 3.0)).into(), p.rotation)
        })
        .collect();
    assert!(rpe(&gt, &shifted, 3).unwrap().trans_rmse_m < 1e-9);
    assert_eq!(rpe(&gt, &est, 0), None);
    assert_eq!(rpe(&gt, &est, 40), None);
}
