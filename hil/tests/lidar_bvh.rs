//! The simulated LiDAR and the ground truth in a 10,000-obstacle world (the scale-test field of
//! `hil::world::field_scenario_toml`): the BVH answers are bit-identical to a linear scan over
//! every obstacle (same point clouds, same clearances), and a steady-state scan allocates
//! nothing. The wall times of whole flights are in `docs/suite.md` ("Large worlds") and
//! `benches/lidar.rs`, not asserted here.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use hil::scenario::Scenario;
use hil::sensors::Lidar;
use hil::world::{field_scenario_toml, LinearWorld, World};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the measuring thread counts (the harness's threads allocate meanwhile).
    // Const-initialised, no destructor: reading it never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: every call forwards to the system allocator with the caller's arguments unchanged;
// the wrapper only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as our caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as our caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn field(n: usize, half_size_m: f64) -> World {
    let s = Scenario::from_toml_str(&field_scenario_toml(n, half_size_m, 1, false), "field")
        .expect("the field scenario parses");
    assert_eq!(s.obstacles.len(), n);
    World::of(&s).expect("a valid world")
}

/// Poses along (and around) the scale-test flight: x 0..30 m, some off the line, yawed.
fn poses() -> Vec<Isometry3<f64>> {
    (0..24)
        .map(|i| {
            let x = i as f64 * 1.3 - 1.0;
            let y = if i % 3 == 0 {
                0.0
            } else {
                2.0 * (i as f64 * 0.7).sin()
            };
            let z = 0.3 + (i % 5) as f64 * 0.9;
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_euler_angles(0.02 * i as f64, 0.0, 0.4 * i as f64),
            )
        })
        .collect()
}

#[test]
fn lidar_scans_in_a_10k_world_are_bit_identical_to_the_linear_scan() {
    // the dense field of docs/suite.md: ~20 obstacles within the LiDAR's 10 m at any point
    let w = field(10_000, 200.0);
    // a quarter of the default sensor's rays from every fourth pose: the linear scan asks all
    // 10,000 obstacles for each of 4,320 rays (~5 s)
    let mut fast = Lidar::new(90, 8, 30.0, 10.0, 0.01, 7);
    let mut slow = Lidar::new(90, 8, 30.0, 10.0, 0.01, 7);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut points = 0;
    for pose in poses().into_iter().step_by(4) {
        fast.scan(&w, &pose, &mut a);
        slow.scan(&LinearWorld(&w), &pose, &mut b);
        assert_eq!(a.len(), b.len(), "hits from {pose:?}");
        for (p, q) in a.iter().zip(&b) {
            assert_eq!(p.map(f64::to_bits), q.map(f64::to_bits), "from {pose:?}");
        }
        points += a.len();
    }
    // not vacuous: the scans hit obstacles
    assert!(points > 300, "{points} points");
}

#[test]
fn clearances_in_a_10k_world_are_bit_identical_to_the_linear_scan() {
    let w = field(10_000, 200.0);
    let mut s = hil::scenario::SplitMix64(11);
    for _ in 0..2000 {
        let p = Vector3::new(
            s.uniform() * 420.0 - 210.0,
            s.uniform() * 420.0 - 210.0,
            s.uniform() * 10.0 - 1.0,
        );
        let fast = w.clearance_m(&p);
        let slow = LinearWorld(&w).clearance_m(&p);
        assert_eq!(fast.to_bits(), slow.to_bits(), "at {p:?}: {fast} vs {slow}");
    }
}

#[test]
fn a_lidar_scan_in_a_10k_world_allocates_nothing() {
    let w = field(10_000, 200.0);
    let mut lidar = Lidar::default_sim(3);
    let mut cloud = Vec::with_capacity(lidar.horizontal_rays * lidar.vertical_beams);
    let poses = poses();
    COUNTING.with(|c| c.set(true));
    // the counter sees an allocation on this thread
    let probe_before = ALLOCS.load(Ordering::SeqCst);
    let probe = std::hint::black_box(vec![1u8; 16]);
    assert_eq!(ALLOCS.load(Ordering::SeqCst), probe_before + 1);
    drop(probe);
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut hits = 0;
    for pose in &poses {
        lidar.scan(&w, pose, &mut cloud);
        hits += cloud.len();
        hits += (w.clearance_m(&pose.translation.vector) < 1.0) as usize;
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after - before, 0, "allocations in {} scans", poses.len());
    assert!(hits > 0);
}
