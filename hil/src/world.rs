//! The scenario world: the scenario's obstacle primitives as a [`planner::map::shapes::ShapeWorld`]
//! (parry3d underneath) used for ground truth — collisions, clearance — and as what the simulated
//! sensors see.
//!
//! The shape world answers ray casts and distances through a bounding-volume hierarchy built
//! once in [`World::of`]: a LiDAR ray or a clearance query costs O(log n) in the number of
//! obstacles, bit-identical to a linear scan ([`LinearWorld`] keeps that scan for tests and
//! benches). [`field_scenario_toml`] writes the scale-test scenario (10,000 obstacles) that
//! `docs/suite.md` times against an empty world.

use crate::scenario::{ObstacleSpec, Scenario, SplitMix64};
use crate::sensors::RayCaster;
use nalgebra::Vector3;
use planner::map::shapes::{Primitive, ShapeWorld};
use std::fmt::Write as _;

/// Ground-truth world of one scenario.
#[derive(Debug, Clone)]
pub struct World {
    /// Obstacles only (the ground is not an obstacle here; see [`crate::sensors`]).
    pub shapes: ShapeWorld,
}

/// Converts the scenario's obstacles to planner primitives.
pub fn primitives(s: &Scenario) -> Vec<Primitive> {
    s.obstacles
        .iter()
        .map(|o| match o {
            ObstacleSpec::Box {
                min_enu_m,
                max_enu_m,
            } => Primitive::Box {
                min_enu_m: Vector3::from(*min_enu_m),
                max_enu_m: Vector3::from(*max_enu_m),
            },
            ObstacleSpec::Cylinder {
                x_m,
                y_m,
                radius_m,
                z_min_m,
                z_max_m,
            } => Primitive::Cylinder {
                x_m: *x_m,
                y_m: *y_m,
                radius_m: *radius_m,
                z_min_m: *z_min_m,
                z_max_m: *z_max_m,
            },
        })
        .collect()
}

impl World {
    /// The world of a scenario.
    ///
    /// # Errors
    /// The message of the planner's shape check (names the obstacle index).
    pub fn of(s: &Scenario) -> Result<World, String> {
        ShapeWorld::new(primitives(s), None)
            .map(|shapes| World { shapes })
            .map_err(|e| format!("scenario {}: {e}", s.name))
    }

    /// Distance (m) from a point to the nearest obstacle (infinite in an empty world).
    pub fn clearance_m(&self, p_enu_m: &Vector3<f64>) -> f64 {
        self.shapes.signed_distance(p_enu_m).0
    }
}

impl RayCaster for World {
    fn cast(&self, origin_enu_m: &Vector3<f64>, dir_enu: &Vector3<f64>, max_m: f64) -> Option<f64> {
        self.shapes.ray_cast(origin_enu_m, dir_enu, max_m)
    }
}

/// A [`World`] asked by linear scans over every obstacle (no BVH): the oracle of the BVH tests
/// and the baseline of the LiDAR benches. Same answers, bit for bit, O(n) a query.
#[derive(Debug, Clone, Copy)]
pub struct LinearWorld<'a>(pub &'a World);

impl RayCaster for LinearWorld<'_> {
    fn cast(&self, origin_enu_m: &Vector3<f64>, dir_enu: &Vector3<f64>, max_m: f64) -> Option<f64> {
        self.0.shapes.ray_cast_linear(origin_enu_m, dir_enu, max_m)
    }
}

impl LinearWorld<'_> {
    /// [`World::clearance_m`] by a linear scan.
    pub fn clearance_m(&self, p_enu_m: &Vector3<f64>) -> f64 {
        self.0.shapes.signed_distance_linear(p_enu_m).0
    }
}

/// The scale-test flight: 30 m east at 2 m from the origin (x in 0..30 m, y = 0).
const FIELD_FLIGHT_END_M: f64 = 30.0;

/// Whether an obstacle with these horizontal bounds (m) reaches into x in -12..42 m,
/// |y| <= 12 m: all that the 10 m LiDAR can see from the scale-test flight, with a 2 m margin.
fn near_field_flight(x0: f64, x1: f64, y0: f64, y1: f64) -> bool {
    x0 < FIELD_FLIGHT_END_M + 12.0 && x1 > -12.0 && y0 < 12.0 && y1 > -12.0
}

/// The scale-test scenario (TOML text, the format of `scenarios/*.toml`): a straight 30 m flight
/// east at 2 m through a field of `n` obstacles (70 % vertical poles of radius 0.15-0.5 m,
/// 30 % boxes of 0.3-2 m, 2-8 m tall) spread uniformly over +-`half_size_m` around the start,
/// except a corridor of +-3 m around the flight line (x in -5..35 m) so that the flight stays
/// clear. Deterministic for a seed. `n = 0` is the same flight in an empty world.
///
/// With `near_only`, of the same `n` obstacles only those the LiDAR can reach from the flight
/// are written: the same scene as seen by the sensors, with a fraction of the obstacles (it
/// separates the cost of the obstacle count from the cost of mapping what the LiDAR sees).
///
/// `cargo run --release -p hil --example obstacle_field -- N FILE` writes it to a file.
pub fn field_scenario_toml(n: usize, half_size_m: f64, seed: u64, near_only: bool) -> String {
    let mut rng = SplitMix64(seed);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let mut t = String::with_capacity(256 + n * 110);
    let name = format!("field_{n}{}", if near_only { "_near" } else { "" });
    let _ = writeln!(
        t,
        "# scale test: hil::world::field_scenario_toml({n}, {half_size_m}, {seed}, {near_only})"
    );
    let _ = writeln!(t, "name = \"{name}\"\ncategory = \"Move\"");
    let _ = writeln!(t, "instruction = \"Fly 30 m east through the field.\"");
    let _ = writeln!(
        t,
        "description = \"scale test: {n} obstacles over +-{half_size_m} m, clear corridor\"\n"
    );
    t.push_str("[start]\np_enu_m = [0.0, 0.0, 0.0]\nyaw_deg = 0.0\ntakeoff_alt_m = 2.0\n\n");
    t.push_str("[imagination]\nsource = \"polyline\"\npoints_enu_m = [");
    for i in 0..=60 {
        let sep = if i > 0 { ", " } else { "" };
        let _ = write!(t, "{sep}[{:.3}, 0.000, 2.000]", i as f64 * 0.5);
    }
    t.push_str("]\n");
    let mut placed = 0;
    while placed < n {
        let x = u(-half_size_m, half_size_m);
        let y = u(-half_size_m, half_size_m);
        let h = u(2.0, 8.0);
        if u(0.0, 1.0) < 0.7 {
            let r = u(0.15, 0.5);
            if x > -5.0 - r && x < 35.0 + r && y.abs() < 3.0 + r {
                continue;
            }
            placed += 1;
            if near_only && !near_field_flight(x - r, x + r, y - r, y + r) {
                continue;
            }
            let _ = writeln!(
                t,
                "\n[[obstacles]]\ntype = \"cylinder\"\nx_m = {x:.3}\ny_m = {y:.3}\nradius_m = {r:.3}\nz_min_m = 0.0\nz_max_m = {h:.3}"
            );
        } else {
            let sx = u(0.3, 2.0);
            let sy = u(0.3, 2.0);
            if x < 35.0 && x + sx > -5.0 && y < 3.0 && y + sy > -3.0 {
                continue;
            }
            placed += 1;
            if near_only && !near_field_flight(x, x + sx, y, y + sy) {
                continue;
            }
            let _ = writeln!(
                t,
                "\n[[obstacles]]\ntype = \"box\"\nmin_enu_m = [{x:.3}, {y:.3}, 0.000]\nmax_enu_m = [{:.3}, {:.3}, {h:.3}]",
                x + sx,
                y + sy
            );
        }
    }
    t.push_str("\n[success]\nradius_m = 1.0\nmax_time_s = 60.0\n");
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_field_scenario_parses_and_keeps_its_corridor_clear() {
        let s = Scenario::from_toml_str(&field_scenario_toml(2000, 100.0, 3, false), "field")
            .expect("parses");
        assert_eq!(s.obstacles.len(), 2000);
        let w = World::of(&s).expect("valid world");
        for i in 0..=60 {
            let p = Vector3::new(i as f64 * 0.5, 0.0, 2.0);
            assert!(w.clearance_m(&p) > 2.5, "corridor at {p:?}");
        }
        let empty =
            Scenario::from_toml_str(&field_scenario_toml(0, 100.0, 3, false), "e").expect("parses");
        assert!(empty.obstacles.is_empty());
        assert_eq!(empty.imagination, s.imagination, "the same flight");
        let near = Scenario::from_toml_str(&field_scenario_toml(2000, 100.0, 3, true), "n")
            .expect("parses");
        assert!(!near.obstacles.is_empty() && near.obstacles.len() < 100);
        assert!(near.obstacles.iter().all(|o| s.obstacles.contains(o)));
    }
}
