//! Zero allocations in the steady state of the loop that flies: `realtime::fly::run` itself, on
//! its own threads (the planner thread running the tick core of `realtime::loop_core`, the link
//! thread polling and sending MAVLink), against the simulated PX4 (the real-PX4 preset,
//! `RealtimeConfig::px4_sitl`) over UDP on 127.0.0.1, with the flight log and the control socket
//! on. After take-off and the first replans, at least 10,000 ticks of the planner thread and
//! everything the link thread does meanwhile are counted by our own global allocator; the count
//! must be zero.
//!
//! Counted: the threads named `planner` and `link` (marked by `FlyOptions::thread_hook`, which
//! `fly` calls first thing on each thread it starts), only while the test's steady flag is up.
//! Not counted, by design: the test's own thread (it asks `status` over the control socket), the
//! control server thread (it builds a JSON reply per request, off the loop), the logger thread
//! (file writes; the loop only pushes into its preallocated queue, which is counted) and the
//! simulated PX4's thread.

use hil::px4sim::{spawn_realtime, RealtimeConfig, Transport};
use realtime::control::{client_request, Request};
use realtime::fly::{FlyOptions, RecordedReferences};
use realtime::reference::ReferenceFrame;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

// Boilerplate, on purpose: the same counting allocator as `realtime/tests/alloc_steady.rs` (a
// `#[global_allocator]` belongs to one test binary, and this one needs `hil`'s simulated PX4,
// which `realtime`'s tests cannot use); only the gate (marked threads, steady flag) differs.
struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
/// Allocations on the counted threads at any time (start-up included): with the probe each one
/// makes when it is marked, proves the threads were marked and the counter sees them, so that a
/// zero above is not a counter that never ran.
static ON_MARKED: AtomicU64 = AtomicU64::new(0);
/// Threads marked (planner, link).
static MARKED: AtomicU64 = AtomicU64::new(0);
static STEADY: AtomicBool = AtomicBool::new(false);

thread_local! {
    static COUNTED_THREAD: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    if !COUNTED_THREAD.try_with(Cell::get).unwrap_or(false) {
        return false;
    }
    ON_MARKED.fetch_add(1, Ordering::Relaxed);
    STEADY.load(Ordering::Relaxed)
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

fn mark_thread(name: &'static str) {
    if matches!(name, "planner" | "link") {
        COUNTED_THREAD.with(|c| c.set(true));
        MARKED.fetch_add(1, Ordering::Relaxed);
        // the probe: one allocation the counter must see on this thread
        drop(std::hint::black_box(Box::new(0u64)));
    }
}

fn status(socket: &std::path::Path) -> Option<serde_json::Value> {
    client_request(socket, &Request::Status).ok()?.status
}

fn field_u64(s: &serde_json::Value, k: &str) -> u64 {
    s[k].as_u64().unwrap_or(0)
}

#[test]
fn the_threaded_fly_loop_allocates_nothing_in_ten_thousand_steady_ticks() {
    let dir = tempfile::tempdir().expect("temporary folder");
    let stack_port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free UDP port")
        .port();
    let cfg_path = realtime::paths::home_dir("configs")
        .expect("configs folder")
        .join("sim.toml");
    let mut cfg = realtime::config::Config::load(&cfg_path).expect("configs/sim.toml");
    cfg.link.url = format!("udpin:127.0.0.1:{stack_port}");
    // 250 Hz so that 10,000 ticks take 40 s; replans at 25 Hz
    cfg.loop_.rate_hz = 250.0;
    cfg.loop_.replan_every_ticks = 10;
    cfg.failsafe.reference_stale_s = 600.0;
    cfg.failsafe.fence_radius_m = None; // the 238 m reference is longer than sim.toml's fence
    cfg.log.dir = dir.path().join("logs");
    let socket = dir.path().join("ctl").join("ctl.sock");
    cfg.control.socket_path = socket.clone();

    let px4 = spawn_realtime(RealtimeConfig::px4_sitl(Transport::Udp {
        local: SocketAddr::from(([127, 0, 0, 1], 0)),
        remote: SocketAddr::from(([127, 0, 0, 1], stack_port)),
    }))
    .expect("simulated PX4 on 127.0.0.1");

    // a 238 m zig-zag from where the vehicle stands: more than the counted ticks can fly
    let reference: Vec<firmware_io::Vec3> = (0..120)
        .map(|i| firmware_io::Vec3::new(2.0 * i as f64, if i % 2 == 0 { 0.0 } else { 1.0 }, 2.0))
        .collect();
    let mut opts = FlyOptions {
        references: Some(Box::new(
            RecordedReferences::new(vec![(0.0, reference)]).in_frame(ReferenceFrame::MissionStart),
        )),
        max_duration_s: Some(240.0),
        thread_hook: Some(mark_thread),
        ..FlyOptions::default()
    };
    opts.mission.land_at_end = false;
    let run = std::thread::spawn(move || realtime::fly::run(&cfg, opts));

    // start-up: autopilot found, OFFBOARD, take-off, following with replans
    let t0 = Instant::now();
    let started = loop {
        std::thread::sleep(Duration::from_millis(200));
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "no steady Follow within 90 s (last status: {:?})",
            status(&socket)
        );
        assert!(!run.is_finished(), "fly ended before the steady state");
        let Some(s) = status(&socket) else { continue };
        if s["phase"] == "follow" && s["mode"] == "nominal" && field_u64(&s, "replans") >= 10 {
            break s;
        }
    };
    let ticks0 = field_u64(&started, "ticks");
    let replans0 = field_u64(&started, "replans");
    let a0 = ALLOCS.load(Ordering::Relaxed);
    STEADY.store(true, Ordering::SeqCst);
    let counted_from = field_u64(&status(&socket).expect("status"), "ticks");
    let end = loop {
        std::thread::sleep(Duration::from_millis(200));
        assert!(!run.is_finished(), "fly ended during the counted ticks");
        let s = status(&socket).expect("status while counting");
        // the status is read after the flag went up and before it goes down: every tick between
        // the two readings was counted
        if field_u64(&s, "ticks") >= counted_from + 10_000 {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(200),
            "10,000 ticks not reached (status {s})"
        );
    };
    STEADY.store(false, Ordering::SeqCst);
    let allocs = ALLOCS.load(Ordering::Relaxed) - a0;
    let ticks = field_u64(&end, "ticks") - counted_from;
    let replans = field_u64(&end, "replans") - replans0;
    println!(
        "threaded fly: {ticks} ticks ({} before), {replans} replans, {allocs} allocations \
         ({} on those threads in all, start-up included), deadline misses {} of {}",
        ticks0,
        ON_MARKED.load(Ordering::Relaxed),
        field_u64(&end, "deadline_misses"),
        field_u64(&end, "ticks")
    );

    // end the flight as an operator would: land, then fly exits after the disarm
    let land = client_request(&socket, &Request::Land).expect("land request");
    assert!(land.ok, "land refused: {:?}", land.error);
    let summary = run.join().expect("fly thread").expect("fly ran");
    px4.stop().ok();
    // the loop's own histograms (wake-up lateness, tick, replan, link round trip) of this run
    println!("{}", summary.report());

    assert_eq!(
        MARKED.load(Ordering::Relaxed),
        2,
        "fly must call the thread hook on its planner and link threads"
    );
    assert!(
        ON_MARKED.load(Ordering::Relaxed) >= 2,
        "the probe allocations of the planner/link threads were not seen: the counter is blind"
    );
    assert!(ticks >= 10_000, "{ticks} ticks counted");
    assert!(
        matches!(end["phase"].as_str(), Some("follow" | "hover_at_end")),
        "left the steady state while counting: {end}"
    );
    assert_eq!(end["mode"], "nominal", "a failsafe while counting: {end}");
    assert!(
        replans >= 500,
        "the planner ran while counting: {replans} replans"
    );
    assert_eq!(
        allocs, 0,
        "the threaded fly loop allocated {allocs} times in {ticks} steady ticks"
    );
    assert_eq!(
        summary.outcome,
        Some(realtime::summary::Outcome::Completed),
        "landed and disarmed after the count"
    );
}
