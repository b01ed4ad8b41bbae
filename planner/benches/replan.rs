//! Replan benches on the standard forest problem (`fixtures/forest.json`, ESDF at 0.1 m built
//! once outside the timing): one full replan (initial fit, detour, L-BFGS, re-allocation,
//! validation), the same against the exact primitives, one cost + gradient evaluation, and the
//! scaling over the number of control points (10..80, same 7 m horizon, spacing 7 m / (n - 3)).
//!
//! Run: `cargo bench -p planner --features bench --bench replan` (divan: median and mean).
//! For p99.9 run the example `replan_percentiles` (see docs/planner.md).

use divan::{black_box, Bencher};
use planner::forest_bench::ForestBench;
use planner::{PlannerParams, Vec3};

fn main() {
    divan::main();
}

const FOREST_JSON: &str = include_str!("../../fixtures/forest.json");

fn bench_with(params: PlannerParams) -> ForestBench {
    ForestBench::new(FOREST_JSON, params).expect("forest.json builds")
}

/// One replan of the forest problem on the ESDF (start varied a little every call).
#[divan::bench(sample_count = 2000, sample_size = 1)]
fn replan_forest_esdf(b: Bencher) {
    let mut fb = bench_with(PlannerParams::default());
    let mut k = 0u32;
    b.bench_local(|| {
        k = k.wrapping_add(1);
        black_box(fb.replan(k))
    });
}

/// One replan against the exact primitives (43 cylinders + ground, parry3d-free closed forms).
#[divan::bench(sample_count = 300, sample_size = 1)]
fn replan_forest_exact(b: Bencher) {
    let mut fb = bench_with(PlannerParams::default());
    let mut k = 0u32;
    b.bench_local(|| {
        k = k.wrapping_add(1);
        black_box(fb.replan_exact(k))
    });
}

/// Scaling over control points: the 7 m horizon cut into n - 3 segments.
#[divan::bench(args = [10, 20, 40, 80], sample_count = 300, sample_size = 1)]
fn replan_control_points(b: Bencher, n: usize) {
    let mut fb = bench_with(PlannerParams::default());
    // Spacing is taken from the problem file; override it after construction by rebuilding
    // the planner with the wanted spacing.
    let params = PlannerParams {
        control_point_spacing_m: 7.0 / (n - 3) as f64,
        ..*fb.planner.params()
    };
    fb.planner = planner::Planner::new(params).expect("valid params");
    let mut k = 0u32;
    b.bench_local(|| {
        k = k.wrapping_add(1);
        black_box(fb.replan(k))
    });
}

/// Sanity anchor: one ESDF distance + gradient query near the first cylinder.
#[divan::bench]
fn esdf_query(b: Bencher) {
    use planner::DistanceField;
    let fb = bench_with(PlannerParams::default());
    let p = Vec3::new(-5.3, 0.4, 1.5);
    b.bench_local(|| black_box(fb.map.distance_and_gradient(black_box(&p))));
}
