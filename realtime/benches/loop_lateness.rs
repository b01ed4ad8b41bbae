//! Wake-up lateness of the 100 Hz planner loop (p50/p99/p99.9) and replan latency, idle and with
//! a CPU-saturating thread on the other core standing in for inference (hdrhistogram).
//!
//! `cargo bench -p realtime --bench loop_lateness` (LOOP_BENCH_S = measured seconds per case,
//! default 20; LOOP_SPIN_GUARD_US = the loop's spin guard, default 300 as in the deployment
//! files, 0 = plain sleeps). Targets: p99.9 lateness <= 200 us; replan latency change <= 10 %
//! under load.

fn main() {
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let secs = env("LOOP_BENCH_S", 20.0);
    let guard_ns = (env("LOOP_SPIN_GUARD_US", 300.0).max(0.0) * 1000.0) as u64;
    let idle = realtime::executive::bench::bench_loop(secs, false, guard_ns);
    println!("{}", idle.table());
    let load = realtime::executive::bench::bench_loop(secs, true, guard_ns);
    println!("{}", load.table());
    for w in idle.warnings.iter().chain(&load.warnings) {
        println!("warning: {w}");
    }
    let change = |a: f64, b: f64| {
        if a > 0.0 {
            100.0 * (b - a) / a
        } else {
            f64::NAN
        }
    };
    println!(
        "replan latency change under load: p50 {:+.1} %, p99 {:+.1} %",
        change(idle.replan.median_us, load.replan.median_us),
        change(idle.replan.p99_us, load.replan.p99_us)
    );
    println!(
        "p99.9 lateness: idle {:.1} us, load {:.1} us (target <= 200 us)",
        idle.lateness.p999_us, load.lateness.p999_us
    );
}
