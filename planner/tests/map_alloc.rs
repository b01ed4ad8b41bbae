//! Zero heap allocation after `LocalMap::new`: recenter, insert, ESDF update and queries over
//! many cycles, counted by a global allocator wrapper.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, Vec3};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread is counted: the test harness's other threads may allocate
    // (output capture, result reporting) while the measured loop runs. Const-initialised, no
    // destructor: reading it never allocates.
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

#[test]
fn steady_state_map_cycles_do_not_allocate() {
    let mut map = LocalMap::new(MapConfig {
        size_m: Vec3::new(3.0, 3.0, 2.0),
        resolution_m: 0.1,
        inflation_m: 0.2,
    })
    .unwrap();
    // The point cloud buffer belongs to the caller and is reused.
    let mut cloud = vec![Vec3::zeros(); 300];
    COUNTING.with(|c| c.set(true));
    // The counter sees an allocation on this thread.
    let probe_before = ALLOCS.load(Ordering::SeqCst);
    let probe = std::hint::black_box(vec![1u8; 16]);
    assert_eq!(ALLOCS.load(Ordering::SeqCst), probe_before + 1);
    drop(probe);
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut acc = 0.0;
    for cycle in 0..200 {
        let t = cycle as f64 * 0.05;
        let center = Vec3::new(t, 0.3 * t.sin(), 1.0);
        map.recenter(&center);
        for (i, p) in cloud.iter_mut().enumerate() {
            let a = i as f64 * 0.37 + t;
            *p = center + Vec3::new(1.2 * a.cos(), 1.2 * a.sin(), 0.8 * (a * 0.3).sin());
        }
        map.insert_points(&cloud);
        map.set_occupied_box(
            &(center + Vec3::new(0.5, 0.5, -0.2)),
            &(center + Vec3::new(0.7, 0.9, 0.4)),
        );
        map.update_esdf();
        for k in 0..50 {
            let q = center + Vec3::new(0.02 * k as f64 - 0.5, 0.1, 0.0);
            let (d, g) = map.distance_and_gradient(&q);
            acc += d + g.norm() + map.distance(&q);
            acc += f64::from(u8::from(map.is_occupied(&q)));
        }
        if cycle % 50 == 49 {
            map.clear();
        }
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "{} allocations in 200 cycles",
        after - before
    );
}
