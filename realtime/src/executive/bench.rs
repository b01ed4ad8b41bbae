//! The planner loop's latency bench: wake-up lateness of the 100 Hz loop and replan latency,
//! idle and with a CPU-saturating background thread on the other core(s) standing in for
//! inference. Called by `benches/loop_lateness.rs` and by `imagineuav bench loop`.
//!
//! ## What runs
//! The real executive and B-spline planner, on a thread under SCHED_FIFO priority 80 pinned to
//! core 0 where permitted (a warning and normal scheduling where not), sleeping to absolute
//! deadlines with `clock_nanosleep(TIMER_ABSTIME)`. The vehicle tracks its setpoints perfectly
//! and flies a 3.5-turn circle of radius 5 m through a pillar field held in a 14 x 14 x 5 m ESDF
//! at 0.1 m. Histograms start once the mission follows the reference (take-off excluded).

use super::backend::PlannerBackend;
use super::{Executive, ExecutiveParams, TickInputs, VehicleSnapshot};
use crate::clock::{Clock, MonotonicClock};
use crate::failsafe::{FailsafeConfig, FailsafeMode, OffboardState};
use crate::mission::{MissionParams, Phase};
use crate::reference::Reference;
use crate::stats::{LatencyStats, Stage, Summary};
use planner::map::{LocalMap, MapConfig};
use planner::{PlannerParams, Vec3};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// One run of the loop bench.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoopBenchReport {
    /// Whether the background load ran.
    pub with_load: bool,
    /// Measured duration, s.
    pub duration_s: f64,
    /// Ticks measured.
    pub ticks: u64,
    /// Wake-up lateness after the absolute deadline.
    pub lateness: Summary,
    /// Replan latency.
    pub replan: Summary,
    /// Whole tick (wake to done).
    pub tick: Summary,
    /// Replans that missed their 5 ms budget.
    pub replan_budget_misses: u64,
    /// SCHED_FIFO priority in force (`None`: normal scheduling).
    pub fifo_priority: Option<u8>,
    /// Core the loop was pinned to.
    pub pinned_core: Option<usize>,
    /// Load threads run.
    pub load_threads: usize,
    /// Scheduling refusals.
    pub warnings: Vec<String>,
    /// Time the hypervisor ran something else on this VM's CPUs during the run (`steal` of
    /// `/proc/stat`, all CPUs), ms; `None` where not readable. Lateness tails a guest's
    /// scheduler cannot prevent.
    pub steal_ms: Option<f64>,
    /// The loop's spin guard (`loop.spin_guard_us`), us: it sleeps until this long before each
    /// deadline and busy-waits the rest ([`crate::clock::MonotonicClock::sleep_until_spin_ns`]).
    pub spin_guard_us: f64,
}

/// Total `steal` time of all CPUs from `/proc/stat`, in clock ticks.
fn steal_ticks() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let line = text.lines().next()?;
    // cpu user nice system idle iowait irq softirq steal ...
    line.split_whitespace().nth(8)?.parse().ok()
}

fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

impl LoopBenchReport {
    /// A table row pair (lateness, replan), microseconds.
    pub fn table(&self) -> String {
        let sched = match (self.fifo_priority, self.pinned_core) {
            (Some(p), Some(c)) => format!("SCHED_FIFO {p}, core {c}"),
            (Some(p), None) => format!("SCHED_FIFO {p}, not pinned"),
            (None, Some(c)) => format!("normal scheduling, core {c}"),
            (None, None) => "normal scheduling, not pinned".to_string(),
        };
        format!(
            "loop 100 Hz, {} ({} load threads), {sched}, spin guard {:.0} us, {:.0} s, {} ticks, VM steal {}\n  lateness  p50 {:>8.1} us  p99 {:>8.1} us  p99.9 {:>8.1} us  max {:>8.1} us\n  replan    p50 {:>8.1} us  p99 {:>8.1} us  p99.9 {:>8.1} us  max {:>8.1} us  ({} replans, {} over budget)\n  tick      p50 {:>8.1} us  p99 {:>8.1} us  p99.9 {:>8.1} us  max {:>8.1} us",
            if self.with_load { "with load" } else { "idle" },
            self.load_threads,
            self.spin_guard_us,
            self.duration_s,
            self.ticks,
            self.steal_ms.map_or("n/a".to_string(), |ms| format!("{ms:.0} ms")),
            self.lateness.median_us,
            self.lateness.p99_us,
            self.lateness.p999_us,
            self.lateness.max_us,
            self.replan.median_us,
            self.replan.p99_us,
            self.replan.p999_us,
            self.replan.max_us,
            self.replan.n,
            self.replan_budget_misses,
            self.tick.median_us,
            self.tick.p99_us,
            self.tick.p999_us,
            self.tick.max_us,
        )
    }
}

fn pillar_map() -> LocalMap {
    let cfg = MapConfig {
        size_m: Vec3::new(14.0, 14.0, 5.0),
        resolution_m: 0.1,
        inflation_m: 0.1,
    };
    // a valid constant configuration: cannot fail
    let mut map = match LocalMap::new(cfg) {
        Ok(m) => m,
        Err(e) => unreachable!("constant map config refused: {e}"),
    };
    map.recenter(&Vec3::new(0.0, 0.0, 2.5));
    let mut pts = Vec::new();
    for k in 0..12 {
        let a = k as f64 * std::f64::consts::TAU / 12.0;
        for r in [3.6, 6.4] {
            for iz in 0..40 {
                pts.push(Vec3::new(r * a.cos(), r * a.sin(), 0.1 * iz as f64 + 0.05));
            }
        }
    }
    map.insert_points(&pts);
    map.update_esdf();
    map
}

fn circle_reference() -> Vec<Vec3> {
    (0..127)
        .map(|i| {
            let a = i as f64 * 10f64.to_radians();
            Vec3::new(5.0 * a.cos(), 5.0 * a.sin(), 2.0)
        })
        .collect()
}

fn load_thread(stop: Arc<AtomicBool>, core: usize) {
    crate::sched::make_background(19);
    let _ = core_affinity::set_for_current(core_affinity::CoreId { id: core });
    // stream through 8 MiB (more than the L2) with floating-point work: cache and memory
    // pressure as well as CPU, as an inference runtime produces
    let mut buf = vec![1.0f64; 1 << 20];
    let mut acc = 0.0f64;
    while !stop.load(Ordering::Relaxed) {
        for x in buf.iter_mut() {
            *x = (*x * 1.000_001 + acc).sin();
            acc += *x * 1e-9;
        }
    }
    std::hint::black_box(acc);
}

/// Runs the loop bench for `duration_s` (measured, after take-off), idle or `with_load`, the
/// loop sleeping with a spin guard of `spin_guard_ns` (0: plain absolute-deadline sleeps).
pub fn bench_loop(duration_s: f64, with_load: bool, spin_guard_ns: u64) -> LoopBenchReport {
    let stop = Arc::new(AtomicBool::new(false));
    let cores = crate::sched::available_cores();
    let mut loads = Vec::new();
    if with_load {
        for c in 1..cores.max(2) {
            let s = stop.clone();
            let core = c % cores;
            loads.push(std::thread::spawn(move || load_thread(s, core)));
        }
    }
    let load_threads = loads.len();
    let duration_s = if duration_s.is_finite() {
        duration_s.clamp(0.5, 600.0)
    } else {
        10.0
    };
    let steal0 = steal_ticks();
    let h = std::thread::spawn(move || run_loop(duration_s, spin_guard_ns));
    let mut report = match h.join() {
        Ok(r) => r,
        Err(_) => LoopBenchReport {
            with_load,
            duration_s: 0.0,
            ticks: 0,
            lateness: LatencyStats::new().summary(Stage::TickLateness),
            replan: LatencyStats::new().summary(Stage::Replan),
            tick: LatencyStats::new().summary(Stage::Tick),
            replan_budget_misses: 0,
            fifo_priority: None,
            pinned_core: None,
            load_threads,
            warnings: vec!["the loop thread panicked".to_string()],
            steal_ms: None,
            spin_guard_us: 0.0,
        },
    };
    report.steal_ms = steal0
        .zip(steal_ticks())
        .map(|(a, b)| b.saturating_sub(a) as f64 * 1000.0 / ticks_per_s());
    stop.store(true, Ordering::Relaxed);
    for l in loads {
        let _ = l.join();
    }
    report.with_load = with_load;
    report.load_threads = load_threads;
    report
}

fn run_loop(duration_s: f64, spin_guard_ns: u64) -> LoopBenchReport {
    let sched = crate::sched::make_realtime(80, 0);
    let clock = MonotonicClock::new();
    let period = 10_000_000u64;
    let params = ExecutiveParams {
        tick_period_ns: period,
        replan_every_ticks: 5,
        replan_budget_ns: 5_000_000,
        v_max_mps: 2.0,
        a_max_mps2: 3.0,
        track_reset_m: 1.0,
        yaw_follow_speed_mps: 0.5,
        mission: MissionParams {
            land_at_end: false,
            ..MissionParams::default()
        },
    };
    let fs = FailsafeConfig {
        link_loss_ns: 1_000_000_000,
        odometry_stale_ns: 300_000_000,
        planner_stale_ns: 500_000_000,
        reference_stale_ns: 600_000_000_000,
        inference_stall_ns: 600_000_000_000,
        inference_dead_ns: 600_000_000_000,
        recovery_ns: 200_000_000,
    };
    let planner = match planner::Planner::new(PlannerParams::default()) {
        Ok(p) => p,
        Err(e) => unreachable!("default planner parameters refused: {e}"),
    };
    let map = pillar_map();
    let t0 = clock.now_ns();
    let mut exec = Executive::new(
        params,
        fs,
        PlannerBackend::new(planner),
        Arc::new(clock),
        t0,
    );
    let reference = circle_reference();
    let mut p = Vec3::new(5.0, 0.0, 0.0);
    let mut v = Vec3::zeros();
    let mut stats = LatencyStats::new();
    let (mut measuring_since, mut ticks, mut misses) = (None::<u64>, 0u64, 0u64);
    let mut next = clock.now_ns() + period;
    let hard_end = t0 + ((duration_s + 30.0) * 1e9) as u64;
    loop {
        clock.sleep_until_spin_ns(next, spin_guard_ns);
        let wake = clock.now_ns();
        if wake > hard_end || measuring_since.is_some_and(|s| wake - s >= (duration_s * 1e9) as u64)
        {
            break;
        }
        if exec.reference().is_none() && exec.phase() == Phase::Takeoff {
            if let Ok(r) = Reference::new(&reference, wake, 1) {
                exec.offer_reference(&r, wake);
            }
        }
        let inputs = TickInputs {
            state: Some(VehicleSnapshot {
                stamp_ns: wake,
                p_enu_m: p,
                v_enu_mps: v,
                yaw_enu_rad: 0.0,
            }),
            field: &map,
            link_last_heard_ns: Some(wake),
            offboard: OffboardState::Active,
            armed: true,
            landed: false,
            inference_heartbeat_ns: Some(wake),
            land_requested: false,
        };
        let out = exec.tick(wake, &inputs);
        if let Some(s) = out.setpoint {
            p = s.p_enu_m;
            v = s.v_enu_mps;
        }
        let done = clock.now_ns();
        if measuring_since.is_none()
            && out.phase == Phase::Follow
            && out.failsafe.mode == FailsafeMode::Nominal
        {
            measuring_since = Some(wake);
        }
        if measuring_since.is_some() {
            ticks += 1;
            stats.record_ns(Stage::TickLateness, wake.saturating_sub(next));
            stats.record_ns(Stage::Tick, done - wake);
            if let Some(r) = out.replan {
                stats.record_ns(Stage::Replan, r.duration_ns);
                if r.result == super::backend::PlanResult::OverBudget {
                    misses += 1;
                }
            }
        }
        next += period;
        if done > next {
            next = done + period - (done - next) % period;
        }
    }
    LoopBenchReport {
        with_load: false,
        duration_s: measuring_since.map_or(0.0, |s| (clock.now_ns() - s) as f64 * 1e-9),
        ticks,
        lateness: stats.summary(Stage::TickLateness),
        replan: stats.summary(Stage::Replan),
        tick: stats.summary(Stage::Tick),
        replan_budget_misses: misses,
        fifo_priority: sched.fifo_priority,
        pinned_core: sched.pinned_core,
        load_threads: 0,
        warnings: sched.warnings,
        steal_ms: None,
        spin_guard_us: spin_guard_ns as f64 / 1000.0,
    }
}
