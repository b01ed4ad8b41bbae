//! The simulated LiDAR and a whole flight in the scale-test field of
//! `hil::world::field_scenario_toml` (10,000 obstacles over +-200 m): one 180 x 16 scan through
//! the BVH, the same scan by a linear scan over every obstacle (the pre-BVH cost), the empty
//! world, and whole simulated flights of the field and of the same flight in an empty world.
//! Figures: `docs/suite.md`, "Large worlds".
//!
//! Run: `cargo bench -p hil --bench lidar`.

use divan::{black_box, Bencher};
use hil::scenario::Scenario;
use hil::sensors::{Lidar, RayCaster};
use hil::sim::{run_scenario, SimOptions};
use hil::world::{field_scenario_toml, LinearWorld, World};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

fn main() {
    divan::main();
}

fn scenario(n: usize) -> Scenario {
    Scenario::from_toml_str(&field_scenario_toml(n, 200.0, 1, false), "field")
        .expect("the field scenario parses")
}

fn pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(15.0, 0.0, 2.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
    )
}

/// One default scan (2,880 rays, 10 m) from mid-flight into `w`, timed.
fn bench_scan<W: RayCaster>(b: Bencher, w: &W) {
    let mut lidar = Lidar::default_sim(1);
    let mut cloud = Vec::with_capacity(2880);
    let pose = pose();
    b.bench_local(|| {
        lidar.scan(black_box(w), &pose, &mut cloud);
        cloud.len()
    });
}

/// One scan through the BVH.
#[divan::bench(args = [0, 1_000, 10_000])]
fn scan_bvh(b: Bencher, n: usize) {
    bench_scan(b, &World::of(&scenario(n)).expect("valid world"));
}

/// The same scan by a linear scan over every obstacle (what the simulator did before the BVH).
#[divan::bench(args = [1_000, 10_000], sample_count = 3, sample_size = 1)]
fn scan_linear(b: Bencher, n: usize) {
    let w = World::of(&scenario(n)).expect("valid world");
    bench_scan(b, &LinearWorld(&w));
}

/// Building the world (parse excluded): the shapes and the BVH.
#[divan::bench(args = [10_000], sample_count = 10)]
fn build_world(b: Bencher, n: usize) {
    let s = scenario(n);
    b.bench(|| World::of(black_box(&s)).map(|w| w.shapes.shapes().len()));
}

/// A whole simulated flight (take-off, 30 m, landing; ~45 s simulated) of the field with `n`
/// obstacles, parsing included; `n = 0` is the empty world.
#[divan::bench(args = [0, 10_000], sample_count = 3, sample_size = 1)]
fn fly_field(b: Bencher, n: usize) {
    let text = field_scenario_toml(n, 200.0, 1, false);
    let opts = SimOptions::default();
    b.bench(|| {
        let s = Scenario::from_toml_str(black_box(&text), "field").expect("parses");
        let (r, _trace) = run_scenario(&s, &opts).expect("the flight runs");
        r.success
    });
}
