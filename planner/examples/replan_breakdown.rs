//! Where a forest replan spends its work: L-BFGS iterations and evaluations, time
//! re-allocations, and distance-field queries per replan (value only — detour guide, goal
//! back-off, validation — and value + gradient — the obstacle term), counted by a wrapper
//! around the ESDF. Usage:
//! `cargo run --release -p planner --features bench --example replan_breakdown -- [N]`
//! (default 500 replans of `fixtures/forest.json`, starts varied as in `ForestBench::start_for`).
use planner::forest_bench::ForestBench;
use planner::{DistanceField, NoDeadline, PlanOutcome, PlannerParams, Vec3};
use std::cell::Cell;

/// Counts the queries it forwards.
struct Counting<'a, D> {
    inner: &'a D,
    dist: Cell<u64>,
    grad: Cell<u64>,
}

impl<D: DistanceField> DistanceField for Counting<'_, D> {
    fn distance(&self, p: &Vec3) -> f64 {
        self.dist.set(self.dist.get() + 1);
        self.inner.distance(p)
    }
    fn distance_and_gradient(&self, p: &Vec3) -> (f64, Vec3) {
        self.grad.set(self.grad.get() + 1);
        self.inner.distance_and_gradient(p)
    }
    fn contains(&self, p: &Vec3) -> bool {
        self.inner.contains(p)
    }
}

fn main() {
    let n: u32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(500)
        .max(1);
    let text = include_str!("../../fixtures/forest.json");
    let mut b = match ForestBench::new(text, PlannerParams::default()) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    let field = Counting {
        inner: &b.map,
        dist: Cell::new(0),
        grad: Cell::new(0),
    };
    let (mut it, mut ev, mut re, mut ok) = (0u64, 0u64, 0u64, 0u32);
    for k in 0..n {
        let s = b.start_for(k);
        match b.planner.replan(&s, &b.reference, &field, &mut NoDeadline) {
            PlanOutcome::Ok(st) => {
                ok += 1;
                it += u64::from(st.iterations);
                ev += u64::from(st.evaluations);
                re += u64::from(st.reallocations);
            }
            other => println!("run {k}: {other:?}"),
        }
    }
    let f = f64::from(n);
    println!(
        "{ok}/{n} Ok; per replan: iterations {:.1}, evaluations {:.1}, re-allocations {:.2}, \
         distance() {:.1}, distance_and_gradient() {:.1}",
        it as f64 / f,
        ev as f64 / f,
        re as f64 / f,
        field.dist.get() as f64 / f,
        field.grad.get() as f64 / f
    );
}
