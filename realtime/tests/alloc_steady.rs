//! Zero allocations in the steady state of the planner loop: 10,000 lockstep ticks of the whole
//! stack (the tick core of `realtime::loop_core`, the same code `fly` runs on its threads; the
//! threaded `fly` loop itself is counted by `tests/tests/fly_alloc.rs`) (link poll and telemetry decode, OFFBOARD protocol, reference and map slots, failsafe,
//! mission, replans by the B-spline planner, setpoint sampling, MAVLink encode and send,
//! heartbeat, latency histograms, the flight-log records of each tick: vehicle state, setpoint,
//! replan timing, accepted trajectory, reference) after start-up, counted by our own global
//! allocator on the loop's thread only (the kinematic PX4 stand-in that runs beside it allocates
//! freely).

mod stack_support;

use firmware_io::Vec3;
use realtime::mission::Phase;
use realtime::stack::StackOptions;
use realtime::ulog::logger::LogSink;
use realtime::ulog::Record;
use stack_support::{sim_config, Rig};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ten_thousand_steady_ticks_allocate_nothing() {
    let mut cfg = sim_config();
    cfg.failsafe.reference_stale_s = 600.0; // the 100 s of this test must stay nominal
    cfg.failsafe.fence_radius_m = None; // the 230 m reference below is longer than sim.toml's fence
    let mut opts = StackOptions::default();
    opts.mission.land_at_end = false;
    let mut rig = Rig::new(&cfg, opts);
    // a 230 m zig-zag: more than the 10,000 ticks (100 s at <= 2 m/s) can fly
    let reference: Vec<Vec3> = (0..120)
        .map(|i| Vec3::new(2.0 * i as f64, if i % 2 == 0 { 0.0 } else { 1.0 }, 2.0))
        .collect();
    rig.stack.set_reference(&reference).expect("reference");
    // start-up: OFFBOARD, take-off, first replans
    rig.run_until(3_000, |r| {
        r.stack.status().phase == Phase::Follow && r.stack.status().counters.replans_accepted >= 5
    })
    .expect("reached Follow with accepted replans");
    let before = rig.stack.status();
    // the logger's queue, drained here each tick as the logger thread would (allocated now);
    // the tick core pushes the records itself, as in `fly`
    let sink = LogSink::detached(4096);
    rig.stack.set_log_sink(Some(sink.clone()));
    let mut allocs = 0u64;
    let mut trajectories = 0u64;
    for _ in 0..10_000 {
        rig.clock.advance_ns(rig.dt_ns);
        rig.px4.step(rig.dt_ns as f64 * 1e-9);
        let a0 = ALLOCS.load(Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        rig.stack.step();
        while let Some(rec) = sink.pop() {
            trajectories += u64::from(matches!(rec, Record::Trajectory(_)));
        }
        COUNTING.with(|c| c.set(false));
        allocs += ALLOCS.load(Ordering::Relaxed) - a0;
    }
    assert_eq!(sink.dropped(), 0);
    assert!(
        trajectories > 1_000,
        "accepted trajectories were logged: {trajectories}"
    );
    let after = rig.stack.status();
    assert_eq!(
        after.phase,
        Phase::Follow,
        "stayed in steady state: {after:#?}"
    );
    let replans = after.counters.replans - before.counters.replans;
    let accepted = after.counters.replans_accepted - before.counters.replans_accepted;
    let sent = after.setpoints_sent - before.setpoints_sent;
    println!("10,000 ticks: {replans} replans ({accepted} accepted), {sent} setpoints sent, {allocs} allocations");
    assert!(replans >= 1_900, "the planner ran: {replans}");
    assert!(accepted >= replans / 2, "{accepted} of {replans} accepted");
    assert!(sent >= 4_900, "setpoints were encoded and sent: {sent}");
    assert_eq!(allocs, 0, "allocations in 10,000 steady-state ticks");
}
