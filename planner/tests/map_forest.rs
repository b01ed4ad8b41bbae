//! The standard forest problem (`fixtures/forest.json`, read with the feature `bench`): its
//! parser, its exact distances against the analytic cylinders, and the forest ESDF against the
//! analytic distance.

use std::path::Path;

use planner::map::shapes::{Primitive, ShapeError, ShapeWorld};
use planner::map::LocalMap;
use planner::{DistanceField, Vec3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn forest_text() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/forest.json");
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn cylinder_distance(c: &Primitive, p: &Vec3) -> f64 {
    let Primitive::Cylinder {
        x_m,
        y_m,
        radius_m,
        z_min_m,
        z_max_m,
    } = *c
    else {
        unreachable!()
    };
    // Exact distance to a finite solid cylinder, written independently of parry.
    let radial = ((p.x - x_m).powi(2) + (p.y - y_m).powi(2)).sqrt() - radius_m;
    let axial = (z_min_m - p.z).max(p.z - z_max_m);
    if radial <= 0.0 && axial <= 0.0 {
        radial.max(axial)
    } else {
        (radial.max(0.0).powi(2) + axial.max(0.0).powi(2)).sqrt()
    }
}

#[test]
fn forest_problem_parses() {
    let (world, pb) = ShapeWorld::from_forest_json(&forest_text()).unwrap();
    assert_eq!(world.shapes().len(), 43);
    assert_eq!(world.ground_z_m(), Some(0.0));
    assert_eq!(pb.map_min_enu_m, Vec3::new(-10.0, -10.0, 0.0));
    assert_eq!(pb.map_max_enu_m, Vec3::new(10.0, 10.0, 5.0));
    assert_eq!(pb.resolution_m, 0.1);
    assert_eq!(pb.start_p_enu_m, Vec3::new(-9.0, 0.0, 1.5));
    assert_eq!(pb.reference_enu_m.len(), 37);
    assert_eq!((pb.v_max_mps, pb.a_max_mps2), (2.0, 3.0));
    assert_eq!(
        (pb.horizon_m, pb.control_point_spacing_m, pb.d_min_m),
        (7.0, 0.4, 0.5)
    );
    // The straight reference passes through four cylinders (the problem's description).
    let hit = world
        .shapes()
        .iter()
        .filter(|c| {
            pb.reference_enu_m.windows(2).any(|w| {
                (0..=50).any(|k| cylinder_distance(c, &w[0].lerp(&w[1], k as f64 / 50.0)) < 0.0)
            })
        })
        .count();
    assert_eq!(hit, 4);
    // The reference is not clear; the world agrees.
    assert!(world.sweep_check(&pb.reference_enu_m, pb.d_min_m).is_some());
}

#[test]
fn bad_forest_json_names_the_key() {
    let text = forest_text();
    assert!(matches!(
        ShapeWorld::from_forest_json("{ nope"),
        Err(ShapeError::Json { line: 1, .. })
    ));
    let no_limits = text.replace("\"limits\"", "\"limitz\"");
    match ShapeWorld::from_forest_json(&no_limits) {
        Err(ShapeError::Missing { key }) => assert_eq!(key, "limits.v_max"),
        other => panic!("{other:?}"),
    }
    let bad_r = text.replacen("\"r\": 0.357", "\"r\": -0.357", 1);
    assert!(matches!(
        ShapeWorld::from_forest_json(&bad_r),
        Err(ShapeError::BadShape { index: 0, .. })
    ));
    let bad_x = text.replacen("\"x\": -3.677", "\"x\": \"a\"", 1);
    match ShapeWorld::from_forest_json(&bad_x) {
        Err(ShapeError::BadValue { key, .. }) => assert_eq!(key, "cylinders[0].x"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn distance_matches_the_analytic_cylinders() {
    let (world, _) = ShapeWorld::from_forest_json(&forest_text()).unwrap();
    let mut rng = SmallRng::seed_from_u64(3);
    let mut mismatches = 0;
    for _ in 0..3000 {
        let p = Vec3::new(
            rng.random_range(-10.0..10.0),
            rng.random_range(-10.0..10.0),
            rng.random_range(0.0..6.0),
        );
        let mut want = p.z; // ground
        for c in world.shapes() {
            want = want.min(cylinder_distance(c, &p));
        }
        let (d, g) = world.distance_and_gradient(&p);
        assert!((d - want).abs() < 1e-9, "{p:?}: {d} vs {want}");
        // Gradient against central differences; they may differ only within h of a kink
        // (a medial surface or an edge), which random points almost never hit.
        let h = 1e-6;
        for a in 0..3 {
            let mut e = Vec3::zeros();
            e[a] = h;
            let fd = (world.distance(&(p + e)) - world.distance(&(p - e))) / (2.0 * h);
            if (fd - g[a]).abs() > 1e-4 {
                mismatches += 1;
            }
        }
        assert!((g.norm() - 1.0).abs() < 1e-9);
    }
    assert!(mismatches <= 3, "{mismatches} gradient mismatches");
}

#[test]
fn forest_esdf_matches_the_analytic_distance() {
    let (world, pb) = ShapeWorld::from_forest_json(&forest_text()).unwrap();
    // The whole map box, extended 0.5 m below the ground so the grid sees the ground too.
    let mut cfg = pb.map_config(0.0);
    cfg.size_m.z += 0.5;
    let mut map = LocalMap::new(cfg).unwrap();
    assert_eq!(map.dims(), [200, 200, 55]);
    map.recenter(&(pb.map_center_enu_m() - Vec3::new(0.0, 0.0, 0.25)));
    assert!((map.origin() - Vec3::new(-10.0, -10.0, -0.5)).norm() < 1e-9);
    assert!(world.rasterize_into(&mut map) > 0);
    map.update_esdf();
    let res = map.resolution();
    let mut rng = SmallRng::seed_from_u64(11);
    let mut worst = 0.0f64;
    let mut worst_at = (Vec3::zeros(), 0.0, 0.0);
    for _ in 0..20_000 {
        let p = Vec3::new(
            rng.random_range(-9.9..9.9),
            rng.random_range(-9.9..9.9),
            rng.random_range(0.0..4.9),
        );
        let exact = world.distance(&p);
        // Inside, the min of the primitives' signed distances is exact only away from where
        // solids meet (a cylinder's bottom face on the ground) and from the window's top face
        // (the grid knows no free space above it).
        if exact < 0.0 && !(0.6..4.4).contains(&p.z) {
            continue;
        }
        let grid = map.distance(&p);
        if (grid - exact).abs() > worst {
            worst = (grid - exact).abs();
            worst_at = (p, exact, grid);
        }
    }
    println!("forest ESDF vs analytic: worst |error| {worst:.4} m over 20,000 points");
    assert!(
        worst <= 1.0 * res + 1e-9,
        "worst error {worst} m at {worst_at:?}"
    );
    // Occupancy agrees with the shapes at cell centres.
    for _ in 0..5000 {
        let p = Vec3::new(
            rng.random_range(-9.9..9.9),
            rng.random_range(-9.9..9.9),
            rng.random_range(0.0..4.9),
        );
        let c = map.cell_of(&p).unwrap();
        let ctr = map.cell_center(c);
        assert_eq!(map.is_occupied(&ctr), world.distance(&ctr) <= 0.0);
    }
}
