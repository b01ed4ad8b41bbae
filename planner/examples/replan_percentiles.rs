//! Times N consecutive replans of the standard forest problem and prints percentiles
//! (median, p90, p99, p99.9, max). Usage:
//! `cargo run --release -p planner --features bench --example replan_percentiles --
//! [N] [path/to/forest.json]`
//! (defaults: 2000 runs, `fixtures/forest.json`). Pin it to one core with `taskset -c 0`.
//!
//! Two clocks: wall time (`Instant`) and the thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), which
//! leaves out the time the thread was preempted — on a shared, loaded machine the CPU-time
//! percentiles are the planner's own cost, the wall-time ones include the neighbours'.

use planner::forest_bench::ForestBench;
use planner::{PlanOutcome, PlannerParams};
use std::time::Instant;

/// This thread's CPU time, s.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant the kernel knows.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn print_percentiles(name: &str, us: &mut [f64]) {
    us.sort_by(f64::total_cmp);
    let n = us.len();
    let pct = |p: f64| us[((p / 100.0) * (n - 1) as f64).round() as usize];
    println!(
        "{name:9} median {:.1} us  p90 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us",
        pct(50.0),
        pct(90.0),
        pct(99.0),
        pct(99.9),
        us[n - 1]
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(2000);
    let path = args.get(2).cloned().unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/forest.json").to_string()
    });
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{path}: {e}");
            std::process::exit(2);
        }
    };
    let mut bench = match ForestBench::new(&text, PlannerParams::default()) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    // Warm-up.
    for k in 0..50 {
        bench.replan(k);
    }
    let mut us = Vec::with_capacity(n);
    let mut cpu_us = Vec::with_capacity(n);
    let mut ok = 0usize;
    let mut iters = 0u64;
    let mut last = None;
    for k in 0..n {
        let c0 = thread_cpu_s();
        let t0 = Instant::now();
        let out = bench.replan(k as u32);
        us.push(t0.elapsed().as_secs_f64() * 1e6);
        cpu_us.push((thread_cpu_s() - c0) * 1e6);
        if let PlanOutcome::Ok(s) = out {
            ok += 1;
            iters += u64::from(s.iterations);
        }
        last = Some(out);
    }
    println!(
        "forest replan, {n} runs ({ok} Ok, mean {:.1} L-BFGS iterations)",
        iters as f64 / ok.max(1) as f64
    );
    print_percentiles("wall", &mut us);
    print_percentiles("cpu", &mut cpu_us);
    if let Some(out) = last {
        println!("last outcome: {out:?}");
    }
}
