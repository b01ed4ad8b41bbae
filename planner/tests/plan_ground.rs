//! The ground plane of a [`LocalMap`] (issue 12, item 2): a reference that runs into the ground
//! is planned above it, with `d_min` of clearance, on the ESDF the stack uses; the ground costs
//! no allocation.

use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, NoDeadline, PlanOutcome, Planner, PlannerParams, StartState, Vec3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

// Counted on the thread that asked only: the tests of this binary run in parallel.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

fn counting_here() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting_here() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting_here() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// An empty 16 x 8 x 8 m window at 0.1 m around (4, 0, 0), with or without the ground at z = 0.
fn map(ground: bool) -> LocalMap {
    let mut m = LocalMap::new(MapConfig {
        size_m: Vec3::new(16.0, 8.0, 8.0),
        resolution_m: 0.1,
        inflation_m: 0.0,
    })
    .expect("map");
    m.recenter(&Vec3::new(4.0, 0.0, 0.0));
    m.update_esdf();
    m.set_ground_z_m(ground.then_some(0.0));
    m
}

/// Issue 12's imagined path: forward and down through the ground.
fn into_the_ground() -> Vec<Vec3> {
    let (a, b, c) = (
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::new(3.0, 0.0, -5.0),
        Vec3::new(6.0, 0.0, -10.0),
    );
    // densified to 0.25 m (the polyline the planner follows is arc-length parametrised either
    // way; the points only make the lowest-point check below meaningful)
    let mut out = Vec::new();
    for (p, q) in [(a, b), (b, c)] {
        let n = ((q - p).norm() / 0.25).ceil() as usize;
        out.extend((0..n).map(|i| p + (q - p) * (i as f64 / n as f64)));
    }
    out.push(c);
    out
}

fn lowest_z_m(planner: &Planner) -> f64 {
    let t = planner.trajectory();
    let n = 400;
    (0..=n)
        .map(|i| t.sample(t.duration_s() * i as f64 / n as f64).p_enu_m.z)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn the_ground_is_occupied_and_the_field_reads_the_height_above_it() {
    let m = map(true);
    assert_eq!(m.ground_z_m(), Some(0.0));
    for (p, want) in [
        (Vec3::new(1.0, 0.5, 0.4), 0.4),
        (Vec3::new(1.0, 0.5, 2.5), 2.5),
        (Vec3::new(1.0, 0.5, -0.3), -0.3),
        // beyond the window: the ground goes on
        (Vec3::new(100.0, 0.0, 0.2), 0.2),
    ] {
        let (d, g) = m.distance_and_gradient(&p);
        assert!((d - want).abs() < 1e-12, "{p}: {d}");
        assert_eq!(g, Vec3::z(), "{p}");
        assert_eq!(m.distance(&p), d);
    }
    assert!(m.is_occupied(&Vec3::new(1.0, 0.5, 0.0)));
    assert!(m.is_occupied(&Vec3::new(1.0, 0.5, -2.0)));
    assert!(!m.is_occupied(&Vec3::new(1.0, 0.5, 0.05)));
    // an obstacle nearer than the ground wins
    let mut m = map(true);
    m.set_occupied_box(&Vec3::new(2.0, -1.0, 0.0), &Vec3::new(2.2, 1.0, 3.0));
    m.update_esdf();
    let d = m.distance(&Vec3::new(1.5, 0.0, 2.0));
    assert!((d - 0.5).abs() < 0.06, "{d}");
    // and none: removed
    m.set_ground_z_m(None);
    assert_eq!(m.ground_z_m(), None);
    assert!(m.distance(&Vec3::new(-3.0, 0.0, 0.2)) > 1.0);
    m.set_ground_z_m(Some(f64::NAN));
    assert_eq!(m.ground_z_m(), None);
}

#[test]
fn a_reference_through_the_ground_is_planned_above_it() {
    let reference = into_the_ground();
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 2.0));
    let params = PlannerParams::default();

    // without the ground the planner follows the imagination into it (the test has teeth)
    let mut planner = Planner::new(params).expect("planner");
    let out = planner.replan(&start, &reference, &map(false), &mut NoDeadline);
    assert!(out.is_ok(), "{out:?}");
    let low = lowest_z_m(&planner);
    assert!(
        low < -1.0,
        "without the ground it went down to {low:.2} m only"
    );

    // with it: above the ground by d_min (minus the validation tolerance)
    let ground = map(true);
    let mut planner = Planner::new(params).expect("planner");
    let out = planner.replan(&start, &reference, &ground, &mut NoDeadline);
    eprintln!("{out:?}");
    let PlanOutcome::Ok(s) = out else {
        panic!("{out:?}")
    };
    assert!(s.collision_free, "{s:?}");
    assert!(
        s.min_clearance_m >= params.d_min_m - params.clearance_tolerance_m,
        "{s:?}"
    );
    let low = lowest_z_m(&planner);
    assert!(
        low >= params.d_min_m - params.clearance_tolerance_m,
        "went down to {low:.3} m"
    );

    // receding horizon as the stack flies it: each replan starts 0.5 s along the trajectory in
    // force, which an Ok replan replaces (others are refused and the previous one stays). Every
    // trajectory the planner calls collision-free, and so everything flown, stays above the
    // ground; replans near the end of the clear part, whose local goal can only be underground,
    // come out as `Collision` and are refused. No allocation throughout.
    let mut kept = planner.trajectory().clone();
    let mut t_kept_s = 0.0;
    let (mut ok, mut refused) = (0, 0);
    let mut low_flown = f64::INFINITY;
    let mut low_ok = f64::INFINITY;
    // the counter counts: one boxed value is one allocation
    COUNTING.with(|c| c.set(true));
    let probe = std::hint::black_box(Box::new(42u64));
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCS.swap(0, Ordering::SeqCst), 1);
    drop(probe);
    COUNTING.with(|c| c.set(true));
    for _ in 0..50 {
        t_kept_s += 0.5;
        let from = StartState::from_sample(&kept.sample(t_kept_s));
        low_flown = low_flown.min(from.p_enu_m.z);
        let out = planner.replan(&from, &reference, &ground, &mut NoDeadline);
        let t = planner.trajectory();
        if out.stats().is_some_and(|s| s.collision_free) {
            for i in 0..=40 {
                low_ok = low_ok.min(t.sample(t.duration_s() * f64::from(i) / 40.0).p_enu_m.z);
            }
        }
        if out.is_ok() {
            ok += 1;
            kept.clone_from(t);
            t_kept_s = 0.0;
        } else {
            refused += 1;
        }
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "replans on the ground map allocated"
    );
    eprintln!("{ok} Ok, {refused} refused; lowest flown {low_flown:.3} m, lowest collision-free {low_ok:.3} m");
    assert!(ok >= 1, "no replan Ok");
    let floor = params.d_min_m - params.clearance_tolerance_m;
    assert!(
        low_ok >= floor,
        "a collision-free plan went down to {low_ok:.3} m"
    );
    assert!(low_flown >= floor, "flew down to {low_flown:.3} m");
}

#[test]
fn the_grounds_credit_lets_the_plan_come_closer_but_never_through() {
    let reference = into_the_ground();
    let start = StartState::at_rest(Vec3::new(0.0, 0.0, 2.0));
    let params = PlannerParams::default();
    let credit = 0.2;
    let mut ground = map(true);
    ground.set_ground_credit_m(credit);
    assert_eq!(ground.ground_credit_m(), credit);
    assert!((ground.distance(&Vec3::new(1.0, 0.0, 0.3)) - 0.5).abs() < 1e-12);
    assert!(
        ground.is_occupied(&Vec3::new(1.0, 0.0, -0.01)),
        "occupancy unchanged"
    );
    let mut planner = Planner::new(params).expect("planner");
    let out = planner.replan(&start, &reference, &ground, &mut NoDeadline);
    assert!(out.is_ok(), "{out:?}");
    let low = lowest_z_m(&planner);
    let floor = params.d_min_m - credit - params.clearance_tolerance_m;
    assert!(low >= floor, "went down to {low:.3} m");
    assert!(
        low < params.d_min_m - params.clearance_tolerance_m,
        "the credit let it no lower: {low:.3} m"
    );
    for bad in [-1.0, f64::NAN] {
        ground.set_ground_credit_m(bad);
        assert_eq!(ground.ground_credit_m(), 0.0);
    }
}
