//! The primitive obstacle world: ray casts, segment clearances and sweeps (the forest problem's
//! tests are in `map_forest.rs`).

use planner::map::shapes::{Primitive, ShapeWorld};
use planner::Vec3;

#[test]
fn ray_casts_hit_cylinders_and_ground() {
    let c = Primitive::Cylinder {
        x_m: 5.0,
        y_m: 0.0,
        radius_m: 0.5,
        z_min_m: 0.0,
        z_max_m: 3.0,
    };
    let b = Primitive::Box {
        min_enu_m: Vec3::new(-3.0, -1.0, 0.0),
        max_enu_m: Vec3::new(-2.0, 1.0, 2.0),
    };
    let s = Primitive::Sphere {
        center_enu_m: Vec3::new(0.0, 4.0, 1.0),
        radius_m: 1.0,
    };
    let w = ShapeWorld::new(vec![c, b, s], Some(0.0)).unwrap();
    let o = Vec3::new(0.0, 0.0, 1.0);
    let hit = |d: Vec3, r: f64| w.ray_cast(&o, &d, r);
    assert!((hit(Vec3::x(), 20.0).unwrap() - 4.5).abs() < 1e-9);
    assert!((hit(-Vec3::x() * 3.0, 20.0).unwrap() - 2.0).abs() < 1e-9);
    assert!((hit(Vec3::y(), 20.0).unwrap() - 3.0).abs() < 1e-9);
    assert!((hit(-Vec3::z(), 20.0).unwrap() - 1.0).abs() < 1e-9);
    assert!((hit(Vec3::new(0.0, -1.0, -1.0), 20.0).unwrap() - 2f64.sqrt()).abs() < 1e-9);
    assert_eq!(hit(Vec3::z(), 20.0), None);
    assert_eq!(hit(Vec3::x(), 4.0), None);
    assert_eq!(hit(Vec3::zeros(), 4.0), None);
    assert_eq!(hit(Vec3::new(f64::NAN, 0.0, 0.0), 4.0), None);
    // Over the top of the cylinder.
    assert_eq!(
        w.ray_cast(&Vec3::new(0.0, 0.0, 3.5), &Vec3::x(), 20.0),
        None
    );
}

#[test]
fn segment_clearance_and_sweep() {
    let c = Primitive::Cylinder {
        x_m: 0.0,
        y_m: 0.0,
        radius_m: 0.5,
        z_min_m: 0.0,
        z_max_m: 5.0,
    };
    let w = ShapeWorld::new(vec![c], None).unwrap();
    let a = Vec3::new(-3.0, 1.0, 2.0);
    let b = Vec3::new(3.0, 1.0, 2.0);
    assert!((w.segment_clearance(&a, &b, 0.0) - 0.5).abs() < 1e-6);
    assert!((w.segment_clearance(&a, &b, 0.2) - 0.3).abs() < 1e-6);
    let through = Vec3::new(3.0, 0.0, 2.0);
    assert!((w.segment_clearance(&Vec3::new(-3.0, 0.0, 2.0), &through, 0.1) + 0.1).abs() < 1e-9);
    // Samples far apart on both sides of the cylinder: the segment check catches it.
    let pts = [
        Vec3::new(-2.0, 0.2, 2.0),
        Vec3::new(2.0, 0.2, 2.0),
        Vec3::new(2.0, 3.0, 2.0),
    ];
    let (i, cl) = w.sweep_check(&pts, 0.3).unwrap();
    assert_eq!(i, 0);
    assert!(cl <= 0.0);
    assert!(w.sweep_check(&[a, b], 0.45).is_none());
    assert!(w.sweep_check(&[a, b], 0.55).is_some());
    assert_eq!(
        w.sweep_check(&[Vec3::new(0.0, 0.0, 2.0)], 0.1).map(|x| x.0),
        Some(0)
    );
    assert!(w
        .sweep_check(&[a, Vec3::new(f64::NAN, 0.0, 0.0)], 0.1)
        .is_some());
    assert!(ShapeWorld::new(
        vec![Primitive::Sphere {
            center_enu_m: a,
            radius_m: 0.0
        }],
        None
    )
    .is_err());
}
