//! A counting global allocator around the hot-path operations of the infrastructure: publishing
//! and reading slots, the newest-wins mailbox, logging a record, recording a latency, stepping the
//! failsafe machine. Each must allocate nothing after construction.

use realtime::clock::{Clock, SimClock};
use realtime::failsafe::{Failsafe, FailsafeConfig, FailsafeInputs, FailsafeMode};
use realtime::slot::{LatestSlot, NewestWins, SlotReader};
use realtime::stats::{LatencyStats, Stage};
use realtime::ulog::logger::LogSink;
use realtime::ulog::{polyline_chunks, LogLevel, Record, SetpointRec, VehicleStateRec};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Count only on the measuring thread (the test harness allocates on its own threads).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn hot_path_operations_allocate_nothing() {
    let clock = SimClock::new(0);
    let slot = Arc::new(LatestSlot::new(VehicleStateRec::default()));
    let mut reader = SlotReader::new(slot.clone());
    let mailbox: NewestWins<[f32; 64]> = NewestWins::new();
    let sink = LogSink::detached(64);
    let mut stats = LatencyStats::new();
    let cfg = FailsafeConfig {
        link_loss_ns: 1_000_000_000,
        odometry_stale_ns: 300_000_000,
        planner_stale_ns: 500_000_000,
        reference_stale_ns: 30_000_000_000,
        inference_stall_ns: 10_000_000_000,
        inference_dead_ns: 60_000_000_000,
        recovery_ns: 1_000_000_000,
    };
    let mut fs = Failsafe::new(cfg, FailsafeMode::Nominal, 0);
    let poly = [[1.0f32, 2.0, 3.0]; 81];

    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut checksum = 0.0f64;
    for k in 0..10_000u64 {
        clock.advance_ns(10_000_000);
        let t = clock.now_ns();
        slot.publish(VehicleStateRec {
            timestamp_us: t / 1000,
            p_enu_m: [k as f32, 0.0, 1.0],
            ..VehicleStateRec::default()
        });
        if let Some(s) = reader.read() {
            checksum += s.value.p_enu_m[0] as f64;
        }
        mailbox.put([k as f32; 64]);
        if let Some(v) = mailbox.take() {
            checksum += v[0] as f64;
        }
        sink.push(Record::Setpoint(SetpointRec {
            timestamp_us: t / 1000,
            ..SetpointRec::default()
        }));
        sink.log(LogLevel::Info, t / 1000, "tick");
        for c in polyline_chunks(t / 1000, k as u32, &poly) {
            sink.push(Record::Polyline(c));
        }
        while sink.pop().is_some() {}
        stats.record_ns(Stage::Tick, 1000 + k * 37);
        stats.record_ns(Stage::Replan, u64::MAX);
        let d = fs.step(&FailsafeInputs {
            now_ns: t,
            link_last_heard_ns: Some(t),
            last_odometry_ns: Some(t),
            last_plan_ok_ns: Some(t),
            reference_received_ns: Some(t),
            inference_heartbeat_ns: Some(t),
            ..FailsafeInputs::default()
        });
        checksum += d.mode as u8 as f64;
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - before;
    COUNTING.with(|c| c.set(false));
    assert!(checksum > 0.0);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations in 10,000 steady-state iterations"
    );
    assert_eq!(stats.summary(Stage::Tick).n, 10_000);
}
