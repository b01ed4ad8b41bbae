//! ESDF of the rolling-window grid: exactness against brute force, the trilinear gradient
//! against finite differences, the edge policy, window shifts and insertion.

use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, Vec3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn map(size: [f64; 3], res: f64, infl: f64) -> LocalMap {
    LocalMap::new(MapConfig {
        size_m: Vec3::new(size[0], size[1], size[2]),
        resolution_m: res,
        inflation_m: infl,
    })
    .unwrap()
}

/// Brute-force squared distance (cells^2) from `c` to the nearest cell with `occupied == want`.
fn brute_sq(m: &LocalMap, c: [usize; 3], want: bool) -> u32 {
    let [nx, ny, nz] = m.dims();
    let mut best = u32::MAX;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if m.cell_is_occupied([x, y, z]) == Some(want) {
                    let d = |a: usize, b: usize| (a as i64 - b as i64).pow(2);
                    let s = (d(x, c[0]) + d(y, c[1]) + d(z, c[2])) as u32;
                    best = best.min(s);
                }
            }
        }
    }
    best
}

fn random_map(seed: u64, dims_m: [f64; 3], fill: f64) -> LocalMap {
    let mut m = map(dims_m, 0.1, 0.0);
    let mut rng = SmallRng::seed_from_u64(seed);
    let [nx, ny, nz] = m.dims();
    // Random boxes plus random single cells: both large solids (deep inside distances) and
    // isolated sites.
    for _ in 0..3 {
        let lo = [
            rng.random_range(0..nx),
            rng.random_range(0..ny),
            rng.random_range(0..nz),
        ];
        for z in lo[2]..(lo[2] + 4).min(nz) {
            for y in lo[1]..(lo[1] + 5).min(ny) {
                for x in lo[0]..(lo[0] + 6).min(nx) {
                    m.set_cell([x, y, z], true);
                }
            }
        }
    }
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if rng.random_bool(fill) {
                    m.set_cell([x, y, z], true);
                }
            }
        }
    }
    m
}

#[test]
fn esdf_equals_brute_force_on_random_maps() {
    for seed in 0..6u64 {
        let fill = [0.002, 0.01, 0.05, 0.2, 0.0, 0.6][seed as usize];
        let mut m = random_map(seed, [1.7, 1.2, 0.9], fill);
        m.update_esdf();
        assert!(!m.esdf_is_stale());
        let [nx, ny, nz] = m.dims();
        let res = m.resolution();
        let mut inside_seen = 0;
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let c = [x, y, z];
                    let (so, si) = m.cell_squared_distances(c).unwrap();
                    assert_eq!(so, brute_sq(&m, c, true), "seed {seed} outside at {c:?}");
                    assert_eq!(si, brute_sq(&m, c, false), "seed {seed} inside at {c:?}");
                    let d = m.cell_distance_m(c).unwrap();
                    let occ = m.cell_is_occupied(c).unwrap();
                    if occ {
                        inside_seen += 1;
                        let want = -((si as f32).sqrt() - 0.5) * res as f32;
                        assert_eq!(d, f64::from(want));
                        assert!(d < 0.0);
                    } else {
                        let want = ((so as f32).sqrt() - 0.5) * res as f32;
                        assert_eq!(d, f64::from(want));
                        assert!(d > 0.0);
                    }
                    // Interpolation reproduces the stored value at a cell centre.
                    let q = m.distance(&m.cell_center(c));
                    assert!((q - d).abs() < 1e-9, "{q} vs {d}");
                }
            }
        }
        assert!(inside_seen > 0, "seed {seed}: no occupied cell");
    }
}

#[test]
fn empty_and_full_windows_report_the_cap() {
    let mut m = map([1.0, 1.0, 1.0], 0.1, 0.0);
    m.update_esdf();
    let cap = m.distance_cap_m();
    assert!((cap - 3f64.sqrt()).abs() < 1e-6);
    assert!((m.distance(&Vec3::new(0.3, 0.2, 0.1)) - cap).abs() < 1e-6);
    m.set_occupied_box(&Vec3::new(-9.0, -9.0, -9.0), &Vec3::new(9.0, 9.0, 9.0));
    m.update_esdf();
    assert!((m.distance(&Vec3::new(0.3, 0.2, 0.1)) + cap).abs() < 1e-6);
}

#[test]
fn gradient_matches_finite_differences() {
    let mut m = random_map(42, [2.0, 1.6, 1.2], 0.01);
    m.update_esdf();
    let mut rng = SmallRng::seed_from_u64(7);
    let o = m.origin();
    let ext = m.extent_m();
    let h = 1e-6;
    let mut checked = 0;
    for _ in 0..2000 {
        let p = o + Vec3::new(
            rng.random_range(0.06..ext.x - 0.06),
            rng.random_range(0.06..ext.y - 0.06),
            rng.random_range(0.06..ext.z - 0.06),
        );
        // Skip points within h of a cell-centre plane, where the trilinear field has a kink.
        let r = m.resolution();
        let near_kink = (0..3).any(|a| {
            let u = (p[a] - o[a]) / r - 0.5;
            (u - u.round()).abs() * r < 1e-4
        });
        if near_kink {
            continue;
        }
        let (d, g) = m.distance_and_gradient(&p);
        assert!((d - m.distance(&p)).abs() < 1e-12);
        for a in 0..3 {
            let mut e = Vec3::zeros();
            e[a] = h;
            let fd = (m.distance(&(p + e)) - m.distance(&(p - e))) / (2.0 * h);
            assert!(
                (fd - g[a]).abs() < 1e-5,
                "axis {a} at {p:?}: fd {fd} vs {}",
                g[a]
            );
        }
        checked += 1;
    }
    assert!(checked > 1500);
}

#[test]
fn outside_the_window_reads_the_nearest_boundary_cell() {
    let mut m = map([2.0, 2.0, 1.0], 0.1, 0.0);
    m.recenter(&Vec3::new(0.0, 0.0, 0.5));
    m.set_occupied_box(&Vec3::new(0.8, -0.1, 0.0), &Vec3::new(0.9, 0.1, 1.0));
    m.update_esdf();
    let o = m.origin();
    let ext = m.extent_m();
    // Beyond +x: the same value as the outermost cell-centre plane, zero x gradient.
    let edge = Vec3::new(o.x + ext.x - 0.05, 0.03, 0.5);
    let far = Vec3::new(o.x + ext.x + 5.0, 0.03, 0.5);
    let (de, _) = m.distance_and_gradient(&edge);
    let (df, gf) = m.distance_and_gradient(&far);
    assert!((de - df).abs() < 1e-12);
    assert_eq!(gf.x, 0.0);
    assert!(!m.contains(&far));
    // Non-finite input: deep inside (conservative), no gradient.
    let (dn, gn) = m.distance_and_gradient(&Vec3::new(f64::NAN, 0.0, 0.0));
    assert!(dn < 0.0 && gn == Vec3::zeros());
}

#[test]
fn recenter_keeps_overlapping_cells_and_clears_new_ones() {
    let mut m = map([3.0, 2.0, 1.0], 0.1, 0.0);
    m.recenter(&Vec3::new(0.0, 0.0, 0.0));
    let pts = [
        Vec3::new(0.55, 0.25, 0.05),
        Vec3::new(-1.45, -0.95, -0.45),
        Vec3::new(1.45, 0.95, 0.45),
    ];
    assert_eq!(m.insert_points(&pts), 3);
    assert!(pts.iter().all(|p| m.is_occupied(p)));
    // Shift by +0.7 m in x and +0.3 m in y: the first point stays inside, the corner
    // (-1.45, -0.95) leaves the window, the corner (1.45, 0.95) stays.
    assert!(m.recenter(&Vec3::new(0.7, 0.3, 0.0)));
    assert!(m.is_occupied(&pts[0]));
    assert!(!m.contains(&pts[1]));
    assert!(m.is_occupied(&pts[2]));
    assert_eq!(m.occupied_count(), 2);
    // Cells that entered the window are free; coming back, the dropped cell is gone.
    assert!(m.recenter(&Vec3::new(0.0, 0.0, 0.0)));
    assert!(!m.is_occupied(&pts[1]));
    assert!(m.is_occupied(&pts[0]) && m.is_occupied(&pts[2]));
    // Same cell: no move. Non-finite: refused.
    assert!(!m.recenter(&Vec3::new(0.01, 0.0, 0.0)));
    assert!(!m.recenter(&Vec3::new(f64::NAN, 0.0, 0.0)));
    // A jump further than the window clears everything.
    assert!(m.recenter(&Vec3::new(100.0, 0.0, 0.0)));
    assert_eq!(m.occupied_count(), 0);
    // The ESDF after a shift equals the ESDF of a map built directly at the new place.
    let mut a = map([3.0, 2.0, 1.0], 0.1, 0.0);
    a.insert_points(&pts);
    a.recenter(&Vec3::new(0.4, 0.2, 0.1));
    a.update_esdf();
    let mut b = map([3.0, 2.0, 1.0], 0.1, 0.0);
    b.recenter(&Vec3::new(0.4, 0.2, 0.1));
    b.insert_points(&pts);
    b.update_esdf();
    assert_eq!(a.origin(), b.origin());
    for p in [
        Vec3::new(0.3, 0.1, 0.0),
        Vec3::new(1.0, 0.5, 0.3),
        Vec3::new(-0.7, -0.6, 0.2),
    ] {
        assert_eq!(a.distance(&p), b.distance(&p));
    }
}

#[test]
fn insertion_inflates_a_sphere_and_skips_bad_points() {
    let mut m = map([2.0, 2.0, 2.0], 0.1, 0.25);
    m.recenter(&Vec3::zeros());
    let n = m.insert_points(&[
        Vec3::new(0.05, 0.05, 0.05),
        Vec3::new(f64::NAN, 0.0, 0.0),
        Vec3::new(50.0, 0.0, 0.0),
    ]);
    assert_eq!(n, 1);
    // Radius 2.5 cells: offsets with dx^2 + dy^2 + dz^2 <= 6.25.
    let mut want = 0;
    for dz in -2i32..=2 {
        for dy in -2i32..=2 {
            for dx in -2i32..=2 {
                if dx * dx + dy * dy + dz * dz <= 6 {
                    want += 1;
                }
            }
        }
    }
    assert_eq!(m.occupied_count(), want);
    assert!(m.is_occupied(&Vec3::new(0.25, 0.05, 0.05)));
    assert!(!m.is_occupied(&Vec3::new(0.35, 0.05, 0.05)));
    m.update_esdf();
    // Centre of the stamp: the nearest free centre is (2, 2, 0) cells away (8 > 6.25).
    let d = m.distance(&Vec3::new(0.05, 0.05, 0.05));
    assert!((d + (8f64.sqrt() - 0.5) * 0.1).abs() < 1e-6, "{d}");
    m.clear();
    assert_eq!(m.occupied_count(), 0);
    assert!(m.esdf_is_stale());
}
