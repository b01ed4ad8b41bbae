//! Zero heap allocations over 1,000 consecutive replans after construction (forest problem on
//! the ESDF, start state varied each time), counted by this test binary's own global allocator.
//! Also the failure paths: bad input, an expiring deadline, failsafe trajectories.

mod common;

use planner::forest_bench::ForestBench;
use planner::{CountdownDeadline, PlanOutcome, PlannerParams, Trajectory, Vec3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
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
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn thousand_replans_allocate_nothing() {
    let mut b = ForestBench::new(&common::forest_text(), PlannerParams::default()).unwrap();
    let bad_reference = [Vec3::new(1.0, f64::NAN, 0.0), Vec3::zeros()];
    let mut ok = 0;
    let mut kept = Trajectory::hold(Vec3::zeros());
    // The counter counts: one boxed value is one allocation.
    COUNTING.store(true, Ordering::SeqCst);
    let probe = std::hint::black_box(Box::new(42u64));
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(ALLOCS.swap(0, Ordering::SeqCst), 1);
    drop(probe);
    COUNTING.store(true, Ordering::SeqCst);
    for k in 0..1000u32 {
        if b.replan(k).is_ok() {
            ok += 1;
        }
        // Keeping a copy of the last trajectory is a fixed-size clone.
        kept.clone_from(b.planner.trajectory());
    }
    // Failure paths.
    let start = b.start_for(1);
    let bad = b
        .planner
        .replan(&start, &bad_reference, &b.map, &mut planner::NoDeadline);
    let mut dl = CountdownDeadline {
        remaining_checks: 3,
    };
    let budget = b.planner.replan(&start, &b.reference, &b.map, &mut dl);
    let brake = Trajectory::brake(&start, 3.0);
    let sample = brake.sample(0.1);
    COUNTING.store(false, Ordering::SeqCst);
    let n = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(n, 0, "{n} allocations in the steady state");
    assert_eq!(ok, 1000);
    assert!(matches!(bad, PlanOutcome::BadInput(_)));
    assert!(matches!(budget, PlanOutcome::BudgetExhausted(_)));
    assert!(sample.p_enu_m.iter().all(|c| c.is_finite()));
    assert!(kept.duration_s() > 0.0);
}
