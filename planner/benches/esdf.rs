//! ESDF benches: one update of the Fast-Planner box (5.5 x 5.5 x 4.5 m at 0.1 m), the whole
//! 20 x 20 x 5 m forest of `fixtures/forest.json`, a scaling curve over the map size, point
//! insertion and the trilinear distance + gradient query.
//!
//! Run: `cargo bench -p planner --features bench --bench esdf` (one thread; divan reports
//! median and mean).

use divan::{black_box, Bencher};
use planner::map::shapes::ShapeWorld;
use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, Vec3};

fn main() {
    divan::main();
}

const FOREST_JSON: &str = include_str!("../../fixtures/forest.json");

/// A window of the given size at 0.1 m filled from the forest's cylinders around the start.
fn forest_window(size_m: Vec3, center: Vec3) -> LocalMap {
    let (world, _problem) = ShapeWorld::from_forest_json(FOREST_JSON).expect("forest.json parses");
    let mut map = LocalMap::new(MapConfig {
        size_m,
        resolution_m: 0.1,
        inflation_m: 0.0,
    })
    .expect("valid map config");
    map.recenter(&center);
    world.rasterize_into(&mut map);
    map
}

/// One ESDF update of the 5.5 x 5.5 x 4.5 m box at 0.1 m (55 x 55 x 45 cells) in the forest.
#[divan::bench]
fn esdf_box_5_5x5_5x4_5(b: Bencher) {
    let mut map = forest_window(Vec3::new(5.5, 5.5, 4.5), Vec3::new(-1.0, 0.0, 2.25));
    b.bench_local(|| map.update_esdf());
}

/// The same box filled from a synthetic sensor-like cloud instead (500 points on a slanted
/// wall and in blobs, 0.2 m inflation, ~10 % of the cells occupied): no vertical structure for
/// the z pass to skip.
#[divan::bench]
fn esdf_box_5_5x5_5x4_5_cloud(b: Bencher) {
    let mut map = LocalMap::new(MapConfig {
        size_m: Vec3::new(5.5, 5.5, 4.5),
        resolution_m: 0.1,
        inflation_m: 0.2,
    })
    .expect("valid map config");
    map.insert_points(&cloud(500));
    b.bench_local(|| map.update_esdf());
}

/// A deterministic cloud of `n` points in the 5.5 x 5.5 x 4.5 m box around the origin.
fn cloud(n: usize) -> Vec<Vec3> {
    let mut s: u64 = 0x2545_F491_4F6C_DD1D;
    let mut u = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|i| {
            let (a, b) = (u() * 5.0 - 2.5, u() * 5.0 - 2.5);
            if i % 3 == 0 {
                // A slanted wall.
                Vec3::new(a, 0.4 * a + 1.0, b * 0.8)
            } else {
                // Blobs.
                let c = Vec3::new(
                    (i % 7) as f64 * 0.7 - 2.1,
                    (i % 5) as f64 * 0.9 - 1.8,
                    (i % 4) as f64 * 1.0 - 1.5,
                );
                c + Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 0.6
            }
        })
        .collect()
}

/// One ESDF update of the whole 20 x 20 x 5 m forest map at 0.1 m (200 x 200 x 50 cells).
#[divan::bench(sample_count = 20, sample_size = 1)]
fn esdf_forest_20x20x5(b: Bencher) {
    let mut map = forest_window(Vec3::new(20.0, 20.0, 5.0), Vec3::new(0.0, 0.0, 2.5));
    b.bench_local(|| map.update_esdf());
}

/// Scaling over the horizontal edge length (m) of a box 4.5 m tall at 0.1 m.
#[divan::bench(args = [2.5, 4.0, 5.5, 8.0, 11.0, 16.0])]
fn esdf_scaling_edge_m(b: Bencher, edge_m: f64) {
    let mut map = forest_window(Vec3::new(edge_m, edge_m, 4.5), Vec3::new(-1.0, 0.0, 2.25));
    b.bench_local(|| map.update_esdf());
}

/// Inserting a 2,000-point cloud with 0.2 m inflation (33-cell sphere per point).
#[divan::bench]
fn insert_2000_points_inflated(b: Bencher) {
    let mut map = LocalMap::new(MapConfig {
        size_m: Vec3::new(5.5, 5.5, 4.5),
        resolution_m: 0.1,
        inflation_m: 0.2,
    })
    .expect("valid map config");
    let pts: Vec<Vec3> = (0..2000)
        .map(|i| {
            let t = i as f64 * 0.618_034;
            Vec3::new(
                2.5 * (t * 1.3).sin(),
                2.5 * (t * 0.7).cos(),
                2.0 * (t * 0.31).sin(),
            )
        })
        .collect();
    b.bench_local(|| {
        map.clear();
        black_box(map.insert_points(black_box(&pts)))
    });
}

/// One trilinear distance + gradient query (1,000 points per iteration).
#[divan::bench]
fn distance_and_gradient_x1000(b: Bencher) {
    let mut map = forest_window(Vec3::new(5.5, 5.5, 4.5), Vec3::new(-1.0, 0.0, 2.25));
    map.update_esdf();
    let pts: Vec<Vec3> = (0..1000)
        .map(|i| {
            let t = i as f64 * 0.618_034;
            Vec3::new(
                -1.0 + 2.5 * (t * 1.3).sin(),
                2.5 * (t * 0.7).cos(),
                2.25 + 2.0 * (t * 0.31).sin(),
            )
        })
        .collect();
    b.bench_local(|| {
        let mut acc = 0.0;
        for p in &pts {
            let (d, g) = map.distance_and_gradient(black_box(p));
            acc += d + g.x;
        }
        black_box(acc)
    });
}
