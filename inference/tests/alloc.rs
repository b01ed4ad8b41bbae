//! Allocation discipline, counted by a global allocator:
//! - the pure arithmetic (noise, Euler step, frame conversion, merging, smoothing, composition,
//!   validation) allocates nothing once its buffers exist;
//! - a whole pipeline run allocates the same small, fixed amount every time (measured: 87
//!   allocations, 10 KB, all inside the `ort` wrapper's `run` — name/value vectors, output
//!   handles; ONNX Runtime's own C++ arena is not counted), so nothing grows across runs.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use inference::extract::{compose, smooth_low_confidence, MotionMerger};
use inference::frames::Frame256;
use inference::pipeline::Pipeline;
use inference::polyline::{validate, Polyline, PolylineLimits, Pose};
use inference::sampler::{euler_step, NoiseRng};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
thread_local! {
    // only the measuring thread counts (the test harness allocates on its own threads)
    static ON: Cell<bool> = const { Cell::new(false) };
}

fn count(bytes: usize) {
    if ON.with(Cell::get) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(bytes as u64, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count(l.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count(n);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
    let (a0, b0) = (ALLOCS.load(Ordering::SeqCst), BYTES.load(Ordering::SeqCst));
    ON.with(|on| on.set(true));
    let r = f();
    ON.with(|on| on.set(false));
    (
        r,
        ALLOCS.load(Ordering::SeqCst) - a0,
        BYTES.load(Ordering::SeqCst) - b0,
    )
}

// one test function, counting on its own thread only
#[test]
fn steady_state_allocations() {
    // the counter counts
    let (_v, n, b) = counted(|| vec![0u8; 10]);
    assert_eq!((n, b), (1, 10));

    // pure arithmetic: zero
    let mut x = vec![0.0f32; 4096];
    let v = vec![0.5f32; 4096];
    let frame = Frame256::black();
    let mut planar = vec![0.0f32; 3 * 16 * 16];
    let mut merger = MotionMerger::new(80);
    let rel = vec![0.01f32; 4 * 6];
    let conf = vec![0.9f32; 4];
    let mut out = Polyline::new(0, Pose::IDENTITY);
    let mut poses = Vec::with_capacity(81);
    let ((), n, _) = counted(|| {
        NoiseRng::new(3).fill_normal(&mut x);
        euler_step(&mut x, &v, -0.1);
        frame.to_planar(16, &mut planar).unwrap();
        merger.reset(80);
        for s in (0..77).step_by(2) {
            merger.add(s, &rel, &conf);
        }
        merger.add(76, &rel, &conf);
        merger.finish().unwrap();
        let m = &mut merger;
        smooth_low_confidence(&mut m.motions, &m.confidence, 0.3).unwrap();
        compose(
            &Pose::IDENTITY,
            &m.motions,
            &m.confidence,
            &mut out,
            &mut poses,
        )
        .unwrap();
        validate(&out, &PolylineLimits::default()).unwrap();
    });
    assert_eq!(n, 0, "pure arithmetic allocated {n} times");
    assert_eq!(out.points_enu_m.len(), 81);

    // whole pipeline: the same, bounded allocation every run
    let mut cfg = common::cfg();
    cfg.extract.min_confidence = 0.0;
    let mut pipe = Pipeline::load(&common::rt(), &common::paths(), cfg).unwrap();
    let mut run = |seed| {
        counted(|| {
            pipe.imagine(
                &frame,
                "fly to the tower",
                &Pose::IDENTITY,
                1,
                seed,
                &mut out,
            )
            .unwrap()
        })
    };
    run(1);
    let ((), n1, b1) = run(2);
    let ((), n2, b2) = run(3);
    let ((), n3, b3) = run(4);
    println!("per pipeline run: {n1} / {n2} / {n3} allocations, {b1} / {b2} / {b3} bytes");
    assert_eq!((n1, b1), (n2, b2), "runs allocate the same");
    assert_eq!((n2, b2), (n3, b3), "runs allocate the same");
    // 16 session runs: a few small vectors each inside ort, never a tensor-sized buffer
    assert!(b1 < 64 * 1024, "{b1} bytes per run");
}
